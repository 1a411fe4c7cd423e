"""`seca analyze BAG [BAG ...]` as a campaign: what one bag is, campaign.csv and
engagements.csv against the single-bag analyze of each bag, a failed bag's row, local
worker processes against a real Dask scheduler with two workers on 127.0.0.1, and the
report's robustness to duplicated stamps."""

from __future__ import annotations

import csv
import json
import math
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from campaign_sigint import interrupt_after_first_bag

from seca_ros.campaign import runner
from seca_ros.campaign.task import CAMPAIGN_COLUMNS, ENGAGEMENT_COLUMNS, BagOptions, find_bags
from seca_ros.io.session import write_run_bag
from seca_ros.pipeline.simulate import simulate
from seca_ros.report.metrics import CSV_COLUMNS, EstimateSeries, ReportMeta, compute_metrics

REPO = Path(__file__).resolve().parents[2]
# (folder under the campaign root, scenario, start of the bag's stamps [s]): the start
# order (zz, aa, mm) is neither the name order nor the discovery order.
BAGS = (("aa_mu_low", "mu_low", 1_700_000_100), ("sub/mm_kiss_late", "kiss_late", 1_700_000_200),
        ("zz_nominal", "nominal", 1_700_000_000))
BROKEN = "broken.mcap"
WINDOWS = ("free", "slip", "engaged")


def seca(*args: str, timeout: float = 240, env: dict | None = None):
    return subprocess.run([sys.executable, "-m", "seca_ros.cli", *args], capture_output=True,
                          text=True, timeout=timeout, env=env)


def _rows(path: Path) -> list[dict]:
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def _f(x: str) -> float | None:
    return None if x == "" else float(x)


@pytest.fixture(scope="module")
def campaign_root(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp("campaign") / "runs"
    for folder, scenario, t0_s in BAGS:
        _sc, sim, est, _series = simulate(scenario)
        write_run_bag(root / folder, sim.stamps_ns + t0_s * 10**9, sim, est)
    (root / BROKEN).write_text("not a bag\n")
    (root / "notes.txt").write_text("a user's notes\n")
    return root


@pytest.fixture(scope="module")
def singles(campaign_root, tmp_path_factory) -> dict[str, dict]:
    """metrics.json of the single-bag `seca analyze` of each bag, by folder."""
    out = {}
    base = tmp_path_factory.mktemp("singles")
    for folder, _scenario, _t0 in BAGS:
        rep = base / folder.replace("/", "_")
        r = seca("analyze", str(campaign_root / folder), "--out", str(rep))
        assert r.returncode == 0, r.stderr
        out[folder] = {"metrics": json.loads((rep / "metrics.json").read_text()),
                       "csv": (rep / "estimates.csv").read_bytes()}
    return out


@pytest.fixture(scope="module")
def local_run(campaign_root, tmp_path_factory) -> tuple[Path, subprocess.CompletedProcess]:
    out = tmp_path_factory.mktemp("local") / "out"
    r = seca("analyze", str(campaign_root), "--out", str(out), "--per-bag", "--workers", "2")
    return out, r


def test_find_bags_follows_what_one_bag_is(tmp_path):
    (tmp_path / "meta").mkdir()
    (tmp_path / "meta" / "metadata.yaml").write_text("x\n")
    (tmp_path / "meta" / "meta_0.mcap").write_bytes(b"")
    (tmp_path / "died").mkdir()                                  # one stem: one bag
    for i in range(3):
        (tmp_path / "died" / f"died_{i}.mcap").write_bytes(b"")
    (tmp_path / "mixed").mkdir()                                 # two stems: two bags
    (tmp_path / "mixed" / "a_0.mcap").write_bytes(b"")
    (tmp_path / "mixed" / "b_0.mcap").write_bytes(b"")
    (tmp_path / "deep" / "er").mkdir(parents=True)
    (tmp_path / "deep" / "er" / "x.mcap").write_bytes(b"")     # a lone file: the file
    (tmp_path / "deep" / "own").mkdir()
    (tmp_path / "deep" / "own" / "own.mcap").write_bytes(b"")  # not split: the file
    (tmp_path / "deep" / "readme.txt").write_text("not a bag")
    (tmp_path / "empty").mkdir()
    root = str(tmp_path)
    found = find_bags([root, str(tmp_path / "died"), str(tmp_path / "nope")])
    assert found == [os.path.join(root, "deep", "er", "x.mcap"),
                     os.path.join(root, "deep", "own", "own.mcap"), os.path.join(root, "died"),
                     os.path.join(root, "meta"), os.path.join(root, "mixed", "a_0.mcap"),
                     os.path.join(root, "mixed", "b_0.mcap"), str(tmp_path / "nope")]
    # a folder with no bag stays itself (its row, or the single-bag error, says why)
    assert find_bags([str(tmp_path / "empty")]) == [str(tmp_path / "empty")]
    assert find_bags([str(tmp_path / "deep" / "readme.txt")]) == [
        str(tmp_path / "deep" / "readme.txt")]


def test_campaign_rows_equal_single_bag_analyze(campaign_root, singles, local_run):
    out, r = local_run
    assert r.returncode == 2, r.stderr                      # one bag failed
    assert f"seca: error: {campaign_root / BROKEN}:" in r.stderr
    rows = _rows(out / "campaign.csv")
    with open(out / "campaign.csv") as fh:
        assert fh.readline().strip().split(",") == list(CAMPAIGN_COLUMNS)
    assert len(rows) == len(BAGS) + 1
    ok = [row for row in rows if row["status"] == "ok"]
    # start_time_ns order: zz (t0 ...000), aa (...100), mm (...200); the failed bag last
    assert [row["bag"] for row in ok] == [str(campaign_root / f) for f in
                                          ("zz_nominal", "aa_mu_low", "sub/mm_kiss_late")]
    starts = [int(row["start_time_ns"]) for row in ok]
    assert starts == sorted(starts) and starts[0] == 1_700_000_000 * 10**9
    failed = rows[-1]
    assert failed["bag"] == str(campaign_root / BROKEN) and failed["status"] == "failed"
    assert failed["error"] and failed["samples"] == "" and "\n" not in failed["error"]
    for row in ok:
        folder = str(Path(row["bag"]).relative_to(campaign_root))
        m = singles[folder]["metrics"]
        assert int(row["samples"]) == m["samples"] == 2500
        assert float(row["duration_s"]) == pytest.approx(2.499, abs=1e-9)
        assert _f(row["contact_time_s"]) == m["contact_time_s"]
        for est in ("rise", "pi"):
            for q, key in (("load", "load_torque"), ("clutch", "clutch_torque")):
                for w in WINDOWS:
                    assert _f(row[f"{est}_{q}_{w}_rms"]) == m["estimators"][est][key][w]["rms"]
        fusion = m.get("fusion") or {}
        assert _f(row["mu_hat"]) == fusion.get("mu_hat_engaged_mean")
        assert _f(row["kiss_hat"]) == fusion.get("kiss_point_m")
    # the errors differ between scenarios, so rows are not copies of one another
    assert len({row["rise_clutch_engaged_rms"] for row in ok}) == 3


def test_campaign_per_bag_reports_equal_single_reports(campaign_root, singles, local_run):
    out, _r = local_run
    dirs = sorted(p.name for p in (out / "bags").iterdir())
    # <n>_<stem>, n in the order the bags were found (aa, broken, sub/mm, zz)
    assert dirs == ["0_aa_mu_low", "2_mm_kiss_late", "3_zz_nominal"]
    for name, folder in (("0_aa_mu_low", "aa_mu_low"), ("2_mm_kiss_late", "sub/mm_kiss_late"),
                         ("3_zz_nominal", "zz_nominal")):
        d = out / "bags" / name
        assert json.loads((d / "metrics.json").read_text()) == singles[folder]["metrics"]
        assert (d / "estimates.csv").read_bytes() == singles[folder]["csv"]
        assert (d / "estimates.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_engagements_csv_has_every_engagement(singles, local_run):
    out, _r = local_run
    with open(out / "engagements.csv") as fh:
        assert fh.readline().strip().split(",") == list(ENGAGEMENT_COLUMNS)
    rows = _rows(out / "engagements.csv")
    expected = sum(len((s["metrics"].get("fusion") or {}).get("per_engagement") or [])
                   for s in singles.values())
    assert len(rows) == expected
    png = (out / "campaign.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 20_000


@pytest.fixture(scope="module")
def dask_cluster(tmp_path_factory):
    """A real `dask scheduler` and two `dask worker` processes on 127.0.0.1, no dashboard
    (`--no-dashboard` alone leaves their HTTP servers on all interfaces: the address too)."""
    base = tmp_path_factory.mktemp("dask")
    sched_file = base / "scheduler.json"
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(REPO), env.get("PYTHONPATH", "")])
    bin_dir = Path(sys.executable).parent
    procs = [subprocess.Popen([str(bin_dir / "dask"), "scheduler", "--host", "127.0.0.1",
                               "--port", "0", "--no-dashboard", "--dashboard-address",
                               "127.0.0.1:0", "--scheduler-file",
                               str(sched_file)], env=env, cwd=base, stdout=subprocess.DEVNULL,
                              stderr=open(base / "scheduler.log", "w"))]  # noqa: SIM115
    try:
        deadline = time.monotonic() + 60
        while not sched_file.exists() or not sched_file.read_text().strip():
            assert procs[0].poll() is None, (base / "scheduler.log").read_text()
            assert time.monotonic() < deadline, "dask scheduler did not start"
            time.sleep(0.2)
        address = json.loads(sched_file.read_text())["address"]
        assert address.startswith("tcp://127.0.0.1:")
        for i in range(2):
            procs.append(subprocess.Popen(
                [str(bin_dir / "dask"), "worker", address, "--host", "127.0.0.1",
                 "--no-dashboard", "--dashboard-address", "127.0.0.1:0", "--nthreads", "1",
                 "--nworkers", "1", "--name", f"w{i}",
                 "--local-directory", str(base / f"w{i}"), "--death-timeout", "60"],
                env=env, cwd=base, stdout=subprocess.DEVNULL,
                stderr=open(base / f"worker{i}.log", "w")))  # noqa: SIM115
        from distributed import Client

        with Client(address, timeout=30) as client:
            client.wait_for_workers(2, timeout=90)
        # every socket they listen on (scheduler, nannies, workers, HTTP servers) is loopback
        import psutil

        listening = [c.laddr for p in procs
                     for q in (psutil.Process(p.pid), *psutil.Process(p.pid).children(True))
                     for c in q.net_connections(kind="inet") if c.status == psutil.CONN_LISTEN]
        assert len(listening) >= 6 and {a.ip for a in listening} == {"127.0.0.1"}, listening
        yield address
    finally:
        for p in reversed(procs):
            p.terminate()
        for p in reversed(procs):
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(timeout=10)


def test_dask_gives_the_rows_of_the_local_run(campaign_root, local_run, dask_cluster,
                                              tmp_path):
    local_out, _r = local_run
    out = tmp_path / "dask_out"
    r = seca("analyze", str(campaign_root), "--out", str(out), "--scheduler", dask_cluster,
             "--scheduler-timeout", "60")
    assert r.returncode == 2, r.stderr                       # the broken bag, again
    assert "Dask scheduler" in r.stdout
    for name in ("campaign.csv", "engagements.csv"):
        assert (out / name).read_bytes() == (local_out / name).read_bytes(), name
    assert not (out / "bags").exists()                       # no --per-bag


def test_workers_never_import_rclpy(campaign_root, dask_cluster, tmp_path):
    bags = find_bags([str(campaign_root)])
    jobs = runner.make_jobs(bags, tmp_path, per_bag=False)
    opts = BagOptions(keep_going=True)
    local = runner.run_local(jobs, opts, 2, lambda _r: None)
    remote = runner.run_dask(jobs, opts, dask_cluster, lambda _r: None)
    for res in (*local, *remote):
        assert res.worker["rclpy"] is False and res.worker["pid"] != os.getpid()
    assert [r.row for r in local] == [r.row for r in remote]
    assert len({r.worker["pid"] for r in local}) == 2          # both local workers ran bags


def test_unreachable_scheduler_is_one_line(campaign_root, tmp_path):
    r = seca("analyze", str(campaign_root), "--out", str(tmp_path / "o"),
             "--scheduler", "tcp://127.0.0.1:9")
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert lines[-1].startswith("seca: error: cannot reach the Dask scheduler"), r.stderr
    assert "Traceback" not in r.stderr


@pytest.mark.parametrize("content, fragment", [
    (None, "cannot read"), ("a: [1, 2\n", "not YAML/JSON"), ("- 1\n- 2\n", "mapping")])
def test_kiss_state_file_errors_are_one_line(campaign_root, tmp_path, content, fragment):
    path = tmp_path / "state.yaml"
    if content is not None:
        path.write_text(content)
    r = seca("analyze", str(campaign_root / "zz_nominal"), "--out", str(tmp_path / "o"),
             "--kiss-state", str(path))
    assert r.returncode == 2
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("seca: error: --kiss-state"), r.stderr
    assert fragment in lines[0]


def test_kiss_state_file_accepted(campaign_root, tmp_path):
    path = tmp_path / "state.json"
    path.write_text('{"kiss_point_m": 0.0015}\n')
    r = seca("analyze", str(campaign_root / "zz_nominal"), "--out", str(tmp_path / "o"),
             "--kiss-state", str(path))
    assert r.returncode == 0, r.stderr
    assert json.loads((tmp_path / "o" / "metrics.json").read_text())["samples"] == 2500


def _series(t: np.ndarray) -> EstimateSeries:
    n = len(t)
    z = np.zeros(n)
    return EstimateSeries(t, z, z, z, z + 0.1, z + 0.2, z + 1.0, z + 2.0, z, z, np.ones(n))


@pytest.mark.parametrize("t", [np.zeros(50), np.repeat(np.arange(25) * 1e-3, 2), np.zeros(1)])
def test_equal_or_duplicated_stamps_give_numbers_not_a_crash(t):
    m = compute_metrics(_series(t), ReportMeta("x", 0.0, 0.0))
    steps = np.diff(t)
    if (steps > 0).any():
        assert m["rate_hz"] == pytest.approx(1000.0)
    else:
        assert m["rate_hz"] is None
    assert m["samples"] == len(t)
    assert m["estimators"]["rise"]["load_torque"]["engaged"]["rms"] == pytest.approx(0.1)


def test_analyze_bag_with_all_equal_stamps(tmp_path):
    """Header stamps that never increase: nothing usable (INTERFACES.md), one line."""
    _sc, sim, est, _series = simulate("nominal")
    stamps = np.full(len(sim.stamps_ns), 1_700_000_000 * 10**9, dtype=np.int64)
    write_run_bag(tmp_path / "same", stamps, sim, est)
    r = seca("analyze", str(tmp_path / "same"), "--out", str(tmp_path / "o"))
    assert r.returncode == 2, r.stderr
    assert "nothing usable" in r.stderr and "2,499 with a header stamp not after" in r.stderr
    assert not (tmp_path / "o" / "metrics.json").exists()


def test_parquet_holds_the_csv_values(campaign_root, singles, tmp_path):
    pq = pytest.importorskip("pyarrow.parquet", reason="pyarrow is the optional Parquet writer")
    r = seca("analyze", str(campaign_root / "zz_nominal"), "--out", str(tmp_path / "o"),
             "--format", "parquet")
    assert r.returncode == 0, r.stderr
    assert not (tmp_path / "o" / "estimates.csv").exists()
    table = pq.read_table(tmp_path / "o" / "estimates.parquet")
    assert table.column_names == list(CSV_COLUMNS)
    lines = singles["zz_nominal"]["csv"].decode().splitlines()[1:]
    csv_vals = np.array([[math.nan if x == "" else float(x) for x in ln.split(",")]
                         for ln in lines])
    pq_vals = np.column_stack([table.column(c).to_numpy() for c in CSV_COLUMNS])
    assert pq_vals.shape == csv_vals.shape == (2500, len(CSV_COLUMNS))
    # the CSV has 15 significant digits; Parquet the doubles themselves
    both = np.isfinite(csv_vals)
    assert np.array_equal(both, np.isfinite(pq_vals))
    assert np.allclose(pq_vals[both], csv_vals[both], rtol=1e-14, atol=1e-300)


def test_sigint_on_dask_keeps_the_finished_rows(campaign_root, dask_cluster, tmp_path):
    """Ctrl-C to a campaign on Dask: the bags not started are cancelled, the finished rows
    kept, exit 130 at once; a per-bag folder under its final name is always whole."""
    import shutil

    root = tmp_path / "runs"
    for i in range(12):
        shutil.copytree(campaign_root / "zz_nominal", root / f"r{i:02d}")
    out = tmp_path / "out"
    res = interrupt_after_first_bag([sys.executable, "-m", "seca_ros.cli", "analyze", str(root),
                                     "--out", str(out), "--per-bag", "--scheduler",
                                     dask_cluster])
    rest = res.rest
    assert res.returncode == 130, res.seen + rest
    assert res.seconds < 5.0, res.seconds
    assert "Traceback" not in rest, rest
    rows = _rows(out / "campaign.csv")
    status = [r["status"] for r in rows]
    assert len(rows) == 12 and set(status) <= {"ok", "interrupted"}, status
    assert status.count("ok") >= 1 and status.count("interrupted") >= 1, status
    ok = {Path(r["bag"]).name for r in rows if r["status"] == "ok"}
    named = [d for d in (out / "bags").iterdir() if not d.name.startswith(".")]
    assert {d.name.split("_", 1)[1] for d in named} == ok
    for d in named:
        assert sorted(f.name for f in d.iterdir()) == [
            "estimates.csv", "estimates.png", "metrics.json"]
