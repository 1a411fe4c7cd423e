"""One bag, start to finish: the task function of ``seca analyze`` and of campaigns.

:func:`analyze_bag` reads a bag, re-runs the estimators, computes the metrics of
INTERFACES.md and (optionally) writes the per-bag report files; it returns a
:class:`BagResult` of plain, picklable data (the metrics, the ``campaign.csv`` row,
the ``engagements.csv`` rows, summary lines). The single-bag command, the local worker
processes and Dask workers all call it, so a bag gives the same numbers whichever ran
it. It imports neither rclpy nor matplotlib unless it writes a figure.
"""

from __future__ import annotations

import math
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from seca_ros import topics as T

OK, FAILED, INTERRUPTED = "ok", "failed", "interrupted"
ESTIMATORS = ("rise", "pi", "fused")
QUANTITIES = (("load", "load_torque"), ("clutch", "clutch_torque"))
WINDOWS = ("free", "slip", "engaged")
# campaign.csv, INTERFACES.md "Campaign", in this order.
CAMPAIGN_COLUMNS = (
    "bag", "status", "error", "start_time_ns", "samples", "duration_s", "contact_time_s",
    "engagements", "mu_hat", "kiss_hat",
    *(f"{e}_{q}_{w}_rms" for e in ESTIMATORS for q, _ in QUANTITIES for w in WINDOWS),
)
# engagements.csv: the estimate per engagement, then its truth (empty without truth).
ENGAGEMENT_COLUMNS = ("bag", "index", "t_contact_s", "kiss_hat", "mu_hat", "tc_peak",
                      "tc_peak_true", "mu_true", "kiss_true", "fused_clutch_engaged_rms")


@dataclass(frozen=True)
class BagOptions:
    """What every bag of one ``seca analyze`` shares (plain data: sent to workers)."""

    params_file: str | None = None
    topic: str = T.MOTOR_STATE
    scenario: str | None = None
    kiss_state: str | None = None
    fmt: str = "csv"
    keep_going: bool = False         # campaign: a failure becomes a failed row, not a raise


@dataclass
class BagResult:
    """The outcome of one bag: ``row`` is its ``campaign.csv`` row."""

    bag: str
    status: str
    error: str = ""
    row: dict = field(default_factory=dict)
    engagements: list[dict] = field(default_factory=list)
    metrics: dict | None = None
    lines: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    timings: dict = field(default_factory=dict)
    report_dir: str | None = None
    worker: dict = field(default_factory=dict)   # pid, host, whether rclpy was loaded


def load_kiss_state(path: str | Path) -> float:
    """The kiss point [m] of a state file the observer node wrote (``fusion.state_file``);
    :class:`~seca_ros.estimation.kiss_state.KissStateError` with one line otherwise."""
    from seca_ros.estimation.kiss_state import load_kiss_state as load

    return load(path, what="--kiss-state")


def _bag_stem(path: Path) -> str:
    return path.stem if path.suffix == ".mcap" else path.name


def report_dir_name(index: int, count: int, bag: str | Path) -> str:
    """``<n>_<stem>`` of a bag's per-bag report folder (``--per-bag``), n zero-padded."""
    return f"{index:0{len(str(max(count - 1, 0)))}d}_{_bag_stem(Path(str(bag).rstrip('/')))}"


def _num(x) -> float | None:
    if x is None:
        return None
    x = float(x)
    return x if math.isfinite(x) else None


def campaign_row(bag: str, metrics: dict, start_time_ns: int, duration_s: float) -> dict:
    """The ``campaign.csv`` row of a bag's metrics; None where a key is absent (no truth,
    no fused estimator)."""
    fusion = metrics.get("fusion") or {}
    row = {"bag": bag, "status": OK, "error": "", "start_time_ns": int(start_time_ns),
           "samples": metrics.get("samples"), "duration_s": _num(duration_s),
           "contact_time_s": _num(metrics.get("contact_time_s")),
           "engagements": fusion.get("engagements"),
           "mu_hat": _num(fusion.get("mu_hat_engaged_mean")),
           "kiss_hat": _num(fusion.get("kiss_point_m"))}
    estimators = metrics.get("estimators") or {}
    for e in ESTIMATORS:
        for q, key in QUANTITIES:
            windows = (estimators.get(e) or {}).get(key) or {}
            for w in WINDOWS:
                stats = windows.get(w)
                row[f"{e}_{q}_{w}_rms"] = _num(stats.get("rms")) if stats else None
    return row


def failed_row(bag: str, error: str) -> dict:
    row = dict.fromkeys(CAMPAIGN_COLUMNS)
    row.update(bag=bag, status=FAILED, error=error)
    return row


def interrupted_row(bag: str) -> dict:
    """The row of a bag that Ctrl-C stopped before it finished (or started)."""
    row = dict.fromkeys(CAMPAIGN_COLUMNS)
    row.update(bag=bag, status=INTERRUPTED, error="")
    return row


def engagement_rows(bag: str, metrics: dict, t: np.ndarray,
                    fused_clutch: np.ndarray | None) -> list[dict]:
    """One row per entry of ``fusion.per_engagement``. ``tc_peak`` is the peak of the
    fused T̂c from that engagement's contact to the next one's (or the end), unless the
    metrics carry it."""
    per = (metrics.get("fusion") or {}).get("per_engagement") or []
    rows = []
    starts = [_num(e.get("t_contact_s")) for e in per]
    t = np.asarray(t, float)
    ordered = bool(np.all(t[1:] >= t[:-1]))   # then a window is a slice, not an O(n) mask
    for i, e in enumerate(per):
        peak = _num(e.get("tc_peak"))
        t0 = starts[i]
        if peak is None and fused_clutch is not None and t0 is not None:
            t1 = next((s for s in starts[i + 1:] if s is not None), math.inf)
            if ordered:
                window = slice(*np.searchsorted(t, [t0, t1], side="left").tolist())
            else:
                window = (t >= t0) & (t < t1)
            vals = np.asarray(fused_clutch, float)[window]
            vals = vals[np.isfinite(vals)]
            peak = float(vals.max()) if vals.size else None
        rows.append({"bag": bag, "index": i, "t_contact_s": t0,
                     "kiss_hat": _num(e.get("kiss_hat_m")), "mu_hat": _num(e.get("mu_hat_mean")),
                     "tc_peak": peak, "tc_peak_true": _num(e.get("tc_peak_true")),
                     "mu_true": _num(e.get("mu_true_mean")),
                     "kiss_true": _num(e.get("kiss_true_m")),
                     "fused_clutch_engaged_rms": _num(e.get("fused_clutch_engaged_rms"))})
    return rows


def series_of(run, est, params):
    """The report's columns of a bag's run data and re-estimates (all three estimators)."""
    from seca_ros.report.fusion_metrics import fused_fields
    from seca_ros.report.metrics import EstimateSeries

    t_rel = (run.stamps_ns - run.stamps_ns[0]) * 1e-9
    return EstimateSeries(t_rel, run.theta_m, run.omega_m, run.u_volts, est.rise_load,
                          est.pi_load, est.rise_clutch, est.pi_clutch, run.get("truth_load"),
                          run.get("truth_clutch"), run.get("truth_normal_force"),
                          **fused_fields(est, params, run.get("truth_clutch"),
                                         run.get("truth_normal_force"), run.get("truth_kiss")))


def _summary_lines(run, est, topic: str) -> list[str]:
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


def analyze_bag(path: str | Path, options: BagOptions, report_dir: str | Path | None = None,
                title: str | None = None, label: str | None = None,
                progress=None, figure=None, run=None) -> BagResult:
    """The whole per-bag work of ``seca analyze``.

    ``label`` is the bag as the user named it (the ``bag`` column; default ``path``);
    ``report_dir``: write the per-bag report files there (None: metrics only);
    ``progress``: a callable(description) told of each stage; ``figure``: a started
    :class:`~seca_ros.report.background.BackgroundFigure` to render the figure in
    (the caller waits for it); ``run``: the bag's RunData if already read (by
    :func:`seca_ros.io.session.read_run` with ``options.topic``). With
    ``options.keep_going`` any failure becomes a ``failed`` result with the one-line
    message; otherwise it is raised, so the CLI tells bad input from a bug.
    """
    label = str(path) if label is None else label
    worker = {"pid": os.getpid(), "rclpy": "rclpy" in sys.modules}
    try:
        result = _analyze(Path(path), options, report_dir, title, label, progress, figure, run)
    except Exception as exc:  # noqa: BLE001 - campaign: the bag's row says why, the rest goes on
        if not options.keep_going:
            raise
        result = BagResult(label, FAILED, error=one_line(exc))
        result.row = failed_row(label, result.error)
    worker["rclpy"] = worker["rclpy"] or "rclpy" in sys.modules
    result.worker = worker
    return result


def one_line(exc: BaseException) -> str:
    """A failed bag's ``error`` cell: bad input (a SecaError, or an OSError reading the
    bag) as the CLI prints it; anything else is marked a bug, with its class."""
    from seca_ros.errors import SecaError
    from seca_ros.errors import one_line as line

    if isinstance(exc, (SecaError, OSError)):
        return line(exc)
    return f"internal error ({type(exc).__name__}): {line(exc)}"


def _analyze(path: Path, options: BagOptions, report_dir, title, label, progress,
             figure, run) -> BagResult:
    from seca_ros.estimation.bank import EstimatorBank
    from seca_ros.io.session import check_usable, read_run
    from seca_ros.params import load_params
    from seca_ros.report.metrics import ReportMeta, compute_metrics

    tell = progress or (lambda _what: None)
    timings: dict[str, float] = {}
    params = load_params(options.params_file)
    # The fused estimator starts from this state (None: from the configured x_kiss).
    kiss = load_kiss_state(options.kiss_state) if options.kiss_state else None
    t0 = time.perf_counter()
    tell("reading bag")
    if run is None:
        run = read_run(path, options.topic)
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
        from seca_ros.scenario.scenarios import get_scenario

        sc = get_scenario(options.scenario, params)
        name, t_c, t_e = sc.name, sc.t_contact, sc.t_engaged
    elif series.has_truth:
        # a bag with truth but no scenario named: the shipped timing
        t_c, t_e = params.scenario.t_contact, params.scenario.t_engaged
    meta = ReportMeta(name, t_c, t_e)
    t2 = time.perf_counter()
    if report_dir is not None:   # the metrics computed there, while the CSV is written
        from seca_ros.report.report import write_report

        tell("writing report")
        metrics = write_report(report_dir, series, meta,
                               title=title or f"seca analyze {path.name}", fmt=options.fmt,
                               figure=figure)
    else:
        metrics = compute_metrics(series, meta)
    timings["report_s"] = time.perf_counter() - t2
    start = int(run.stamps_ns[0])
    duration = (int(run.stamps_ns[-1]) - start) * 1e-9
    return BagResult(
        bag=label, status=OK, row=campaign_row(label, metrics, start, duration),
        engagements=engagement_rows(label, metrics, series.t, series.fused_clutch),
        metrics=metrics, lines=_summary_lines(run, est, options.topic),
        warnings=[*run.warnings, *([skipped] if skipped else [])], timings=timings,
        report_dir=None if report_dir is None else str(report_dir))


def find_bags(paths: list[str | Path]) -> list[str]:
    """The bags named by ``paths`` (INTERFACES.md "What is one bag"), as given, in order.

    A path that is a file is a bag (a non-MCAP file fails when read, with its reason); a
    directory is one bag by :func:`seca_ros.io.bag.layout.is_bag_dir` (``metadata.yaml``,
    or ``.mcap`` files of one stem ``<stem>_<n>.mcap``, a recorder that died); any other
    directory is searched for bags (sorted by name, hidden entries skipped). A path that
    does not exist, or a directory holding no bag, stays in the list as itself so its
    row says why (where :func:`seca_ros.io.bag.find_bags` would refuse the whole list).
    """
    found: list[str] = []
    for given in paths:
        p = Path(given)
        if not p.is_dir() or _is_one_bag(p):
            found.append(str(given))
            continue
        inside = _search(p, str(given))
        found.extend(inside if inside else [str(given)])
    seen: set[str] = set()
    unique = []
    for b in found:       # the same bag reached twice is analyzed once, as first named
        key = _bag_key(b)
        if key not in seen:
            seen.add(key)
            unique.append(b)
    return unique


def _bag_key(bag: str) -> str:
    """What makes two spellings one bag: the resolved path (``./x`` and ``x``, a link),
    and a bag directory's own ``.mcap`` files are that directory."""
    real = Path(os.path.realpath(bag))
    if real.suffix == ".mcap" and real.is_file() and _is_one_bag(real.parent):
        return str(real.parent)
    return str(real)


def _is_one_bag(d: Path) -> bool:
    """The one rule of INTERFACES.md "What is one bag", the bag package's."""
    from seca_ros.io.bag.layout import is_bag_dir

    return is_bag_dir(d)


def _search(d: Path, shown: str) -> list[str]:
    out: list[str] = []
    for child in sorted(d.iterdir(), key=lambda c: c.name):
        if child.name.startswith("."):
            continue
        name = os.path.join(shown, child.name)
        if child.is_dir():
            if _is_one_bag(child):
                out.append(name)
            else:
                out.extend(_search(child, name))
        elif child.suffix == ".mcap" and child.is_file():
            out.append(name)
    return out
