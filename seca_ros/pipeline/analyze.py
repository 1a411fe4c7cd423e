"""One bag analysed chunk by chunk: read, the estimators re-run, the metrics of
INTERFACES.md, and (optionally) the per-bag report files, in bounded memory. The core
of ``seca analyze``; a campaign's task (:func:`seca_ros.campaign.task.analyze_bag`)
runs it for each bag, so a bag gives the same numbers whichever process ran it."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from seca_ros import topics as T
from seca_ros.estimation import kiss_state
from seca_ros.estimation.bank import EstimatorBank
from seca_ros.io.session import CHUNK_SAMPLES, RunDataChunks, check_usable, iter_run_chunks
from seca_ros.params import load_params
from seca_ros.report.fusion_metrics import fused_fields
from seca_ros.report.metrics import EstimateSeries, ReportMeta
from seca_ros.report.report import ReportStream
from seca_ros.scenario.scenarios import get_scenario
from seca_ros.sources.registry import is_can_log, read_run


@dataclass(frozen=True)
class BagOptions:
    """What every bag of one ``seca analyze`` shares (plain data: sent to workers)."""

    params_file: str | tuple[str, ...] | None = None      # several: layered in order
    topic: str = T.MOTOR_STATE
    scenario: str | None = None
    kiss_state: str | None = None
    fmt: str = "csv"
    dbc: str | None = None           # a CAN log's DBC (None: the shipped one)
    keep_going: bool = False         # campaign: a failure becomes a failed row, not a raise


def load_kiss_state(path: str | Path) -> float:
    """The kiss point [m] of a state file the observer node wrote (``fusion.state_file``);
    :class:`~seca_ros.estimation.kiss_state.KissStateError` with one line otherwise."""
    return kiss_state.load_kiss_state(path, what="--kiss-state")


def series_of(chunk, est, params, first_ns: int) -> EstimateSeries:
    """The report's columns of a chunk of a bag's samples (a MotorChunk: motor state and
    the aligned topics in ``extra``) and their re-estimates (all three estimators);
    ``t`` from the run's first stamp ``first_ns``."""
    t_rel = (chunk.stamps_ns - first_ns) * 1e-9
    x = chunk.extra.get
    return EstimateSeries(t_rel, chunk.theta_m, chunk.omega_m, chunk.u_volts, est.rise_load,
                          est.pi_load, est.rise_clutch, est.pi_clutch, x("truth_load"),
                          x("truth_clutch"), x("truth_normal_force"),
                          **fused_fields(est, params, x("truth_clutch"),
                                         x("truth_normal_force"), x("truth_kiss"),
                                         x("reference_clutch")))


@dataclass
class _Tally:
    """What the summary says of a run, summed over its chunks: the estimator's counts
    and, per recorded live estimate, the largest difference to the re-estimate."""

    counts: dict[str, int] = field(default_factory=lambda: dict.fromkeys(
        ("nonfinite", "out_of_order", "resets"), 0))
    samples: int = 0
    diffs: dict[str, list] = field(default_factory=dict)    # key -> [max |diff|, samples]

    def add(self, chunk, est) -> None:
        self.samples += len(chunk)
        for k in self.counts:
            self.counts[k] += est.counts[k]
        for key in ("rise_load", "pi_load"):
            rec = chunk.extra.get(key)
            if rec is None:
                continue
            mine = getattr(est, key)
            both = np.isfinite(rec) & np.isfinite(mine)
            if both.any():
                d = self.diffs.setdefault(key, [0.0, 0])
                d[0] = max(d[0], float(np.max(np.abs(rec[both] - mine[both]))))
                d[1] += int(both.sum())


def summary_lines(tally: _Tally, invalid: int, topic: str) -> list[str]:
    counts = tally.counts
    lines = [
        f"{tally.samples} samples from {topic}: {counts['nonfinite']} non-finite and "
        f"{counts['out_of_order']} out-of-order/duplicate rejected, {counts['resets']} gap "
        f"resets, {invalid} messages without a usable joint '{T.MOTOR_JOINT}'",
    ]
    for key, (diff, n) in tally.diffs.items():
        lines.append(f"recorded live {key} vs re-estimated: max |diff| {diff:.3g} over "
                     f"{n} samples")
    return lines


@dataclass
class Analysis:
    """One bag analysed: its metrics (``metrics.json``), each engagement's fused T̂c peak,
    the summary lines and warnings, and the time each stage took."""

    metrics: dict
    tc_peaks: list[float | None]
    start_ns: int
    duration_s: float
    lines: list[str]
    warnings: list[str]
    timings: dict[str, float]


def analyze_run(path: Path, options: BagOptions, report_dir=None, title: str | None = None,
                label: str | None = None, progress=None, figure=None,
                chunk_size: int = CHUNK_SAMPLES) -> Analysis:
    """Read a bag chunk by chunk (:func:`~seca_ros.io.session.iter_run_chunks`), re-run
    the estimators (their state carried across chunks), and sum the metrics as it goes;
    with ``report_dir``, write the report files there as it goes (the figure in
    ``figure``, a started :class:`~seca_ros.report.background.BackgroundFigure`, if
    given). Memory does not grow with the bag's length. ``progress``: a
    callable(description) told of each stage."""
    label = str(path) if label is None else label
    tell = progress or (lambda _what: None)
    timings = {"read_decode_s": 0.0, "estimate_s": 0.0, "report_s": 0.0}
    params = load_params(options.params_file)
    # The fused estimator starts from this state (None: from the configured x_kiss).
    kiss = load_kiss_state(options.kiss_state) if options.kiss_state else None
    tell("reading bag")
    if is_can_log(path):     # decoded whole (a CAN log holds the motor state only)
        chunks = RunDataChunks(read_run(path, options.topic, sensor=params.sensor,
                                        dbc=options.dbc), chunk_size)
    else:
        chunks = iter_run_chunks(path, options.topic, chunk_size)
    t_c = t_e = name = None
    if options.scenario:
        sc = get_scenario(options.scenario, params)
        name, t_c, t_e = sc.name, sc.t_contact, sc.t_engaged
    elif "truth_load" in chunks.keys:
        # a bag with truth but no scenario named: the shipped timing
        t_c, t_e = params.scenario.t_contact, params.scenario.t_engaged
    meta = ReportMeta(name, t_c, t_e)
    stream = ReportStream(report_dir, meta, chunks.expected,
                          title=title or f"seca analyze {path.name}", fmt=options.fmt,
                          figure=figure)
    bank = EstimatorBank(params, kiss=kiss)
    tally = _Tally()
    first = last = None
    try:
        it = iter(chunks)
        tell(f"estimating {chunks.expected} samples")
        while True:
            t1 = time.perf_counter()
            chunk = next(it, None)
            t2 = time.perf_counter()
            timings["read_decode_s"] += t2 - t1
            if chunk is None:
                break
            if first is None:
                first = int(chunk.stamps_ns[0])
            last = int(chunk.stamps_ns[-1])
            est = bank.run_batch(chunk.stamps_ns, chunk.theta_m, chunk.omega_m, chunk.u_volts)
            t3 = time.perf_counter()
            timings["estimate_s"] += t3 - t2
            tally.add(chunk, est)
            stream.feed(series_of(chunk, est, params, first))
            timings["report_s"] += time.perf_counter() - t3
        # nothing usable: raises (and no report file is left)
        skipped = check_usable(tally.samples, chunks.invalid, chunks.skipped, tally.counts,
                               options.topic, label)
        tell("writing report")
        t4 = time.perf_counter()
        metrics = stream.close()
        timings["report_s"] += time.perf_counter() - t4
    except BaseException:
        stream.abort()
        raise
    return Analysis(metrics=metrics, tc_peaks=stream.metrics.engagement_peaks(),
                    start_ns=first, duration_s=(last - first) * 1e-9,
                    lines=summary_lines(tally, chunks.invalid, options.topic),
                    warnings=[*chunks.warnings, *([skipped] if skipped else [])],
                    timings=timings)
