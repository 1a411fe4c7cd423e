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
from dataclasses import dataclass, field
from pathlib import Path

from seca_ros.errors import SecaError
from seca_ros.errors import one_line as line
from seca_ros.io.bag.layout import is_bag_dir
from seca_ros.pipeline.analyze import Analysis, BagOptions, analyze_run
from seca_ros.sources.registry import is_can_log

OK, FAILED, INTERRUPTED = "ok", "failed", "interrupted"
ESTIMATORS = ("rise", "pi", "fused")
QUANTITIES = (("load", "load_torque"), ("clutch", "clutch_torque"))
WINDOWS = ("free", "slip", "engaged")
# campaign.csv, INTERFACES.md "Campaign", in this order.
CAMPAIGN_COLUMNS = (
    "bag", "status", "error", "start_time_ns", "samples", "duration_s", "contact_time_s",
    "engagements", "mu_hat", "kiss_hat",
    *(f"{e}_{q}_{w}_rms" for e in ESTIMATORS for q, _ in QUANTITIES for w in WINDOWS),
    "fused_clutch_sigma_engaged_mean", "coverage_2sigma",
)
# engagements.csv: the estimate per engagement, then its truth (empty without truth).
ENGAGEMENT_COLUMNS = ("bag", "index", "t_contact_s", "kiss_hat", "mu_hat", "tc_peak",
                      "tc_peak_true", "mu_true", "kiss_true", "fused_clutch_engaged_rms")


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


def _bag_stem(path: Path) -> str:
    return path.stem if path.suffix == ".mcap" or is_can_log(path) else path.name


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
    row["fused_clutch_sigma_engaged_mean"] = _num(fusion.get("sigma_engaged_mean"))
    row["coverage_2sigma"] = _num(fusion.get("coverage_2sigma"))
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


def engagement_rows(bag: str, metrics: dict, tc_peaks: list[float | None]) -> list[dict]:
    """One row per entry of ``fusion.per_engagement``; ``tc_peaks``: the peak of the fused
    T̂c from each engagement's contact to the next one's (or the end)."""
    per = (metrics.get("fusion") or {}).get("per_engagement") or []
    rows = []
    for i, e in enumerate(per):
        rows.append({"bag": bag, "index": i, "t_contact_s": _num(e.get("t_contact_s")),
                     "kiss_hat": _num(e.get("kiss_hat_m")), "mu_hat": _num(e.get("mu_hat_mean")),
                     "tc_peak": _num(tc_peaks[i]) if i < len(tc_peaks) else None,
                     "tc_peak_true": _num(e.get("tc_peak_true")),
                     "mu_true": _num(e.get("mu_true_mean")),
                     "kiss_true": _num(e.get("kiss_true_m")),
                     "fused_clutch_engaged_rms": _num(e.get("fused_clutch_engaged_rms"))})
    return rows


def analyze_bag(path: str | Path, options: BagOptions, report_dir: str | Path | None = None,
                title: str | None = None, label: str | None = None,
                progress=None, figure=None) -> BagResult:
    """The whole per-bag work of ``seca analyze``.

    ``label`` is the bag as the user named it (the ``bag`` column; default ``path``);
    ``report_dir``: write the per-bag report files there (None: metrics only);
    ``progress``: a callable(description) told of each stage; ``figure``: a started
    :class:`~seca_ros.report.background.BackgroundFigure` to render the figure in
    (the caller waits for it). With
    ``options.keep_going`` any failure becomes a ``failed`` result with the one-line
    message; otherwise it is raised, so the CLI tells bad input from a bug.
    """
    label = str(path) if label is None else label
    worker = {"pid": os.getpid(), "rclpy": "rclpy" in sys.modules}
    try:
        result = _result(label, analyze_run(Path(path), options, report_dir, title, label,
                                            progress, figure), report_dir)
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
    if isinstance(exc, (SecaError, OSError)):
        return line(exc)
    return f"internal error ({type(exc).__name__}): {line(exc)}"


def _result(label: str, a: Analysis, report_dir) -> BagResult:
    return BagResult(
        bag=label, status=OK, row=campaign_row(label, a.metrics, a.start_ns, a.duration_s),
        engagements=engagement_rows(label, a.metrics, a.tc_peaks),
        metrics=a.metrics, lines=a.lines, warnings=a.warnings, timings=a.timings,
        report_dir=None if report_dir is None else str(report_dir))


def find_bags(paths: list[str | Path]) -> list[str]:
    """The bags named by ``paths`` (INTERFACES.md "What is one bag"), as given, in order.

    A path that is a file is a bag (a non-MCAP file fails when read, with its reason); a
    directory is one bag by :func:`seca_ros.io.bag.layout.is_bag_dir` (``metadata.yaml``,
    or ``.mcap`` files of one stem ``<stem>_<n>.mcap``, a recorder that died); any other
    directory is searched for bags and CAN logs (sorted by name, hidden entries skipped).
    A path that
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
        elif (child.suffix == ".mcap" or is_can_log(child)) and child.is_file():
            out.append(name)
    return out
