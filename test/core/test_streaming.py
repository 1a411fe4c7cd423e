"""The streaming pipeline (issue 18 item 3): a run cut into many small chunks gives the
same report files, byte for byte, as the same code in one chunk, for ``seca simulate``'s
core and ``seca analyze``'s (single bag and a campaign's task); the static-map columns
are the live path's; the engagement rows spilled to disk give what memory gives; the
decimated figure keeps every extreme whatever the chunks."""

from __future__ import annotations

import json
from dataclasses import fields

import numpy as np
import pytest

from seca_ros.estimation.bank import EstimatorBank
from seca_ros.io.session import iter_run_chunks, read_run, write_run_bag
from seca_ros.pipeline.analyze import BagOptions, analyze_run
from seca_ros.pipeline.simulate import simulate_chunks, simulate_report
from seca_ros.report import windows
from seca_ros.report.envelope import Envelope
from seca_ros.report.metrics import EstimateSeries, ReportMeta
from seca_ros.report.report import ReportStream
from seca_ros.scenario.rig import iter_scenario

TINY = 997           # a prime: chunk edges fall everywhere relative to the run's events
FILES = ("estimates.csv", "metrics.json", "estimates.png")


def _files(d, names=FILES) -> dict[str, bytes]:
    return {n: (d / n).read_bytes() for n in names}


def _cut(series: EstimateSeries, size: int):
    n = len(series.t)
    for a in range(0, n, size):
        yield EstimateSeries(**{f.name: (None if getattr(series, f.name) is None
                                         else getattr(series, f.name)[a:a + size])
                                for f in fields(EstimateSeries)})


@pytest.fixture(scope="module")
def cycles(tmp_path_factory):
    """The `cycles` scenario (eight engagements) simulated once: its series and a bag of
    every topic, as `seca simulate` writes it."""
    from seca_ros.pipeline.simulate import simulate

    sc, run, est, series = simulate("cycles")
    bag = tmp_path_factory.mktemp("cycles") / "bag"
    write_run_bag(bag, run.stamps_ns + 1_700_000_000_000_000_000, run, est)
    return sc, series, bag


def test_simulate_in_tiny_chunks_writes_the_same_files(scenario_runs, tmp_path):
    sc = scenario_runs["nominal"][0]
    one = simulate_report(sc, tmp_path / "one", size=sc.n_samples)
    many = simulate_report(sc, tmp_path / "many", size=TINY)
    assert sc.n_samples > 2 * TINY
    assert _files(tmp_path / "one") == _files(tmp_path / "many")
    assert one.metrics == many.metrics and one.ramp_lag == many.ramp_lag
    # and the figures of the summary
    assert (one.peak_current, one.peak_u, one.final_clutch_torque) == \
        (many.peak_current, many.peak_u, many.final_clutch_torque)
    # the rig and the estimators in chunks are the same samples as in one run
    whole = list(iter_scenario(sc, sc.n_samples))[0]
    cut = list(iter_scenario(sc, TINY))
    np.testing.assert_array_equal(np.concatenate([c.theta_m for c in cut]), whole.theta_m)


def test_report_stream_of_many_engagements_in_tiny_chunks(cycles, tmp_path, monkeypatch):
    """Eight engagements (§7 windows), the engagement rows spilled to a temporary file
    beyond a few hundred rows: the same files as one chunk held in memory."""
    sc, series, _bag = cycles
    meta = ReportMeta(sc.name, sc.t_contact, sc.t_engaged)
    one = ReportStream(tmp_path / "one", meta, len(series.t))
    one.feed(series)
    m_one = one.close()
    monkeypatch.setattr(windows, "RUN_MEMORY_ROWS", 300)
    many = ReportStream(tmp_path / "many", meta, len(series.t))
    for part in _cut(series, TINY):
        many.feed(part)
    m_many = many.close()
    assert len(m_one["fusion"]["per_engagement"]) == 8
    assert m_one == m_many
    assert _files(tmp_path / "one") == _files(tmp_path / "many")
    assert one.metrics.engagement_peaks() == many.metrics.engagement_peaks()


def test_parquet_in_tiny_chunks_is_the_same_file(scenario_runs, tmp_path):
    pytest.importorskip("pyarrow")
    import pyarrow.parquet as pq

    sc = scenario_runs["nominal"][0]
    simulate_report(sc, tmp_path / "one", size=sc.n_samples, fmt="parquet")
    simulate_report(sc, tmp_path / "many", size=TINY, fmt="parquet")
    names = ("estimates.parquet", "metrics.json")
    assert _files(tmp_path / "one", names) == _files(tmp_path / "many", names)
    table = pq.read_table(tmp_path / "many" / "estimates.parquet")
    assert table.num_rows == sc.n_samples


def test_analyze_in_tiny_chunks_writes_the_same_files(cycles, tmp_path):
    _sc, series, bag = cycles
    opts = BagOptions()
    a = analyze_run(bag, opts, tmp_path / "one", title="t", chunk_size=1 << 22)
    b = analyze_run(bag, opts, tmp_path / "many", title="t", chunk_size=TINY)
    assert _files(tmp_path / "one") == _files(tmp_path / "many")
    assert a.metrics == b.metrics and a.tc_peaks == b.tc_peaks
    assert a.metrics["samples"] == len(series.t)
    # the re-estimates of the bag equal what simulate estimated, column by column
    body = np.genfromtxt(tmp_path / "many" / "estimates.csv", delimiter=",", names=True)
    for col in ("rise_load", "pi_load", "rise_clutch", "pi_clutch", "fused_clutch"):
        np.testing.assert_allclose(body[col], getattr(series, col), rtol=1e-14, atol=1e-12)
    # a campaign's bag (metrics only, no files) gives the same metrics
    c = analyze_run(bag, opts, None, chunk_size=TINY)
    assert json.dumps(c.metrics) == json.dumps(a.metrics)


def test_static_map_columns_are_the_live_path(cycles):
    """RISE and PI of the chunked analysis equal the live node's per-sample update."""
    sc, _series, bag = cycles
    bank = EstimatorBank(sc.nominal_params)
    chunks = list(iter_run_chunks(bag, size=TINY))
    st = np.concatenate([c.stamps_ns for c in chunks])
    th = np.concatenate([c.theta_m for c in chunks])
    om = np.concatenate([c.omega_m for c in chunks])
    u = np.concatenate([c.u_volts for c in chunks])
    offline = EstimatorBank(sc.nominal_params)
    got = [offline.run_batch(c.stamps_ns, c.theta_m, c.omega_m, c.u_volts) for c in chunks]
    rise = np.concatenate([g.rise_load for g in got])
    pi = np.concatenate([g.pi_clutch for g in got])
    checked = 0
    for k in range(len(st)):                 # live, one sample at a time
        e = bank.update(int(st[k]), float(th[k]), float(om[k]), float(u[k]))
        if k % 37 == 0:
            assert e.rise_load == rise[k] and e.pi_clutch == pi[k]
            checked += 1
    assert checked > 700
    # and the bag read whole is the chunks joined
    run = read_run(bag)
    np.testing.assert_array_equal(run.stamps_ns, st)
    np.testing.assert_array_equal(run.aligned["truth_clutch"],
                                  np.concatenate([c.extra["truth_clutch"] for c in chunks]))


def test_envelope_keeps_every_extreme_in_any_chunking():
    rng = np.random.default_rng(3)
    n = 250_001
    t = np.arange(n) * 1e-3
    y = np.vstack([rng.standard_normal(n), np.cumsum(rng.standard_normal(n))])
    y[0, 1234] = 50.0
    y[1, 200_000:201_000] = np.nan
    one = Envelope(2, 2000, n)
    one.feed(t, y)
    # the run announced too short: the buckets double as the samples come
    for expected in (n, 1000):
        env = Envelope(2, 2000, expected)
        for a in range(0, n, TINY):
            env.feed(t[a:a + TINY], y[:, a:a + TINY])
        for i in range(2):
            tt, yy = env.line(i)
            assert len(tt) <= 2000 and np.all(np.diff(tt) >= 0)
            assert np.nanmax(yy) == np.nanmax(y[i]) and np.nanmin(yy) == np.nanmin(y[i])
            assert tt[-1] == t[-1] or tt[-1] >= t[-1] - env.size * 1e-3
            if expected == n:        # the same buckets as in one chunk
                np.testing.assert_array_equal(tt, one.line(i)[0])
                np.testing.assert_array_equal(yy, one.line(i)[1])


def test_simulated_chunks_carry_the_estimator_state(scenario_runs):
    """run_batch resumes: chunks of TINY samples give the whole run's estimates."""
    sc = scenario_runs["nominal"][0]
    whole = list(simulate_chunks(sc, sc.n_samples))[0][1]
    parts = [est for _run, est, _s in simulate_chunks(sc, TINY)]
    for name in ("rise_load", "pi_load", "fused_clutch", "fused_clutch_sigma", "kiss_hat"):
        np.testing.assert_array_equal(np.concatenate([getattr(p, name) for p in parts]),
                                      getattr(whole, name), err_msg=name)


def test_a_stalled_publisher_recorded_late_still_aligns(cycles, tmp_path):
    """The observer stalls 300 ms and then catches up: its estimates are logged up to
    300 ms after the motor samples they belong to, while the recorder closes several
    short chunks without any of them (as a starved observer beside a live view did).
    Every estimate still meets its sample: the same run as the bag without the stall."""
    from mcap.reader import make_reader

    from seca_ros.io.bag import BagReader, BagWriter

    _sc, _series, bag = cycles
    reader = BagReader(bag)
    observer_topics = {t for t in reader.topics if t.split("/")[2] in ("rise", "pi", "fused")}
    t_first = min(log for _c, log, _d, _p in reader.messages(["/seca/motor/state"]))
    stall_from, stall_to = t_first + 5_000_000_000, t_first + 5_300_000_000
    late = []
    for conn, log, data, pub in reader.messages():
        if conn.topic in observer_topics and stall_from <= log < stall_to:
            log = stall_to + (log - stall_from) // 100     # the burst after the stall
        late.append((log, conn, data, pub))
    late.sort(key=lambda m: m[0])                          # stable: file order in ties
    stalled = tmp_path / "stalled"
    with BagWriter(stalled, chunk_size=32_768) as w:      # chunks of ~40 ms of this rig
        conns = {t: w.add_topic(t, c.msgtype, c.qos) for t, c in reader.topics.items()}
        for log, conn, data, pub in late:
            w.write(conns[conn.topic], log, data, pub)
    # the stall spans whole chunks that hold no observer message: what the test is about
    with open(next(stalled.glob("*.mcap")), "rb") as f:
        chunks = make_reader(f).get_summary().chunk_indexes
    inside = [c for c in chunks if stall_from <= c.message_start_time
              and c.message_end_time < stall_to]
    assert len(inside) >= 2, len(inside)

    want, got = read_run(bag), read_run(stalled)
    np.testing.assert_array_equal(got.stamps_ns, want.stamps_ns)
    assert set(got.aligned) == set(want.aligned)
    for key, col in want.aligned.items():
        np.testing.assert_array_equal(got.aligned[key], col, err_msg=key)
    assert np.isfinite(got.get("rise_load")).all() and np.isfinite(got.get("fused_clutch")).all()
