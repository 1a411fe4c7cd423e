"""One bag analysed: read, the estimators re-run, the metrics of INTERFACES.md, and
(optionally) the per-bag report files. The core of ``seca analyze``; a campaign's task
(:func:`seca_ros.campaign.task.analyze_bag`) runs it for each bag, so a bag gives the
same numbers whichever process ran it."""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from seca_ros import topics as T
from seca_ros.estimation import kiss_state
from seca_ros.estimation.bank import EstimatorBank
from seca_ros.io.session import check_usable
from seca_ros.params import load_params
from seca_ros.report.fusion_metrics import fused_fields
from seca_ros.report.metrics import EstimateSeries, ReportMeta, compute_metrics
from seca_ros.report.report import write_report
from seca_ros.scenario.scenarios import get_scenario
from seca_ros.sources.registry import read_run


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


def series_of(run, est, params):
    """The report's columns of a bag's run data and re-estimates (all three estimators)."""
    t_rel = (run.stamps_ns - run.stamps_ns[0]) * 1e-9
    return EstimateSeries(t_rel, run.theta_m, run.omega_m, run.u_volts, est.rise_load,
                          est.pi_load, est.rise_clutch, est.pi_clutch, run.get("truth_load"),
                          run.get("truth_clutch"), run.get("truth_normal_force"),
                          **fused_fields(est, params, run.get("truth_clutch"),
                                         run.get("truth_normal_force"), run.get("truth_kiss"),
                                         run.get("reference_clutch")))


def summary_lines(run, est, topic: str) -> list[str]:
    counts = est.counts
    lines = [
        f"{len(run.stamps_ns)} samples from {topic}: {counts['nonfinite']} non-finite and "
        f"{counts['out_of_order']} out-of-order/duplicate rejected, {counts['resets']} gap "
        f"resets, {run.invalid} messages without a usable joint '{T.MOTOR_JOINT}'",
    ]
    for key in ("rise_load", "pi_load"):
        rec = run.get(key)
        if rec is None:
            continue
        mine = getattr(est, key)
        both = np.isfinite(rec) & np.isfinite(mine)
        if both.any():
            lines.append(f"recorded live {key} vs re-estimated: max |diff| "
                         f"{np.max(np.abs(rec[both] - mine[both])):.3g} over "
                         f"{int(both.sum())} samples")
    return lines


@dataclass
class Analysis:
    """One bag analysed: its metrics (``metrics.json``), the report's columns, the
    summary lines and warnings, and the time each stage took."""

    metrics: dict
    series: EstimateSeries
    start_ns: int
    duration_s: float
    lines: list[str]
    warnings: list[str]
    timings: dict[str, float]


def analyze_run(path: Path, options: BagOptions, report_dir=None, title: str | None = None,
                label: str | None = None, progress=None, figure=None, run=None) -> Analysis:
    """Read a bag (unless ``run`` is its RunData already), re-run the estimators, compute
    the metrics and, with ``report_dir``, write the report files there (the figure in
    ``figure``, a started :class:`~seca_ros.report.background.BackgroundFigure`, if
    given). ``progress``: a callable(description) told of each stage."""
    label = str(path) if label is None else label
    tell = progress or (lambda _what: None)
    timings: dict[str, float] = {}
    params = load_params(options.params_file)
    # The fused estimator starts from this state (None: from the configured x_kiss).
    kiss = load_kiss_state(options.kiss_state) if options.kiss_state else None
    t0 = time.perf_counter()
    tell("reading bag")
    if run is None:
        run = read_run(path, options.topic, sensor=params.sensor, dbc=options.dbc)
    timings["read_decode_s"] = time.perf_counter() - t0
    n = len(run.stamps_ns)
    tell(f"estimating {n} samples")
    t1 = time.perf_counter()
    est = EstimatorBank(params, kiss=kiss).run_batch(run.stamps_ns, run.theta_m, run.omega_m,
                                                     run.u_volts)
    timings["estimate_s"] = time.perf_counter() - t1
    skipped = check_usable(run, est.counts, options.topic, label)   # nothing usable: raises
    series = series_of(run, est, params)
    t_c = t_e = name = None
    if options.scenario:
        sc = get_scenario(options.scenario, params)
        name, t_c, t_e = sc.name, sc.t_contact, sc.t_engaged
    elif series.has_truth:
        # a bag with truth but no scenario named: the shipped timing
        t_c, t_e = params.scenario.t_contact, params.scenario.t_engaged
    meta = ReportMeta(name, t_c, t_e)
    t2 = time.perf_counter()
    if report_dir is not None:   # the metrics computed there, while the CSV is written
        tell("writing report")
        metrics = write_report(report_dir, series, meta,
                               title=title or f"seca analyze {path.name}", fmt=options.fmt,
                               figure=figure)
    else:
        metrics = compute_metrics(series, meta)
    timings["report_s"] = time.perf_counter() - t2
    start = int(run.stamps_ns[0])
    return Analysis(metrics=metrics, series=series, start_ns=start,
                    duration_s=(int(run.stamps_ns[-1]) - start) * 1e-9,
                    lines=summary_lines(run, est, options.topic),
                    warnings=[*run.warnings, *([skipped] if skipped else [])],
                    timings=timings)
