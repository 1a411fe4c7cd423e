"""The campaign's files (INTERFACES.md "Campaign"): ``campaign.csv`` (one row per bag,
in ``start_time_ns`` order), ``engagements.csv`` (one row per engagement of every bag)
and ``campaign.png`` (the trends across the campaign in time order)."""

from __future__ import annotations

import csv
import io
import math
from pathlib import Path

import numpy as np

from seca_ros.campaign.task import CAMPAIGN_COLUMNS, ENGAGEMENT_COLUMNS, OK, BagResult
from seca_ros.outdir import atomic_file, write_file_atomically


def ordered(results: list[BagResult]) -> list[BagResult]:
    """Rows in ``start_time_ns`` order; failed bags (no start time) last, in the order
    the bags were named; ties keep that order too."""
    keyed = list(enumerate(results))
    keyed.sort(key=lambda ir: (ir[1].row.get("start_time_ns") is None,
                               ir[1].row.get("start_time_ns") or 0, ir[0]))
    return [r for _i, r in keyed]


def _field(v) -> str:
    """CSV text of a value: empty for None/NaN, shortest round-trip repr for floats
    (so a value read back is the same double)."""
    if v is None:
        return ""
    if isinstance(v, float):
        return "" if math.isnan(v) else repr(v)
    return str(v)


def _write(path: Path, columns: tuple[str, ...], rows: list[dict]) -> None:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(columns)
    for row in rows:
        w.writerow([_field(row.get(c)) for c in columns])
    write_file_atomically(path, buf.getvalue(), fsync=False)   # whole or not at all


def write_campaign_csv(path: Path, results: list[BagResult]) -> None:
    _write(path, CAMPAIGN_COLUMNS, [r.row for r in ordered(results)])


def write_engagements_csv(path: Path, results: list[BagResult]) -> None:
    _write(path, ENGAGEMENT_COLUMNS, [e for r in ordered(results) for e in r.engagements])


def _time_axis(seconds: np.ndarray) -> tuple[np.ndarray, str]:
    span = float(np.nanmax(seconds)) if seconds.size else 0.0
    for unit, scale in (("h", 3600.0), ("min", 60.0)):
        if span >= 2 * scale:
            return seconds / scale, unit
    return seconds, "s"


def write_campaign_plot(path: Path, results: list[BagResult], title: str) -> None:
    """μ̂, the kiss point and the clutch-torque errors over the campaign's time (from the
    first bag's start): per bag, and per engagement where the fused estimator reports
    them; truth dashed where the bags have it."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    ok = [r for r in ordered(results) if r.status == OK]
    fig = Figure(figsize=(15, 4.6), constrained_layout=True)
    FigureCanvasAgg(fig)
    ax_mu, ax_kiss, ax_err = fig.subplots(1, 3)
    if ok:
        t0 = ok[0].row["start_time_ns"]
        bag_t = np.array([(r.row["start_time_ns"] - t0) * 1e-9 for r in ok])
        eng = [(r.row["start_time_ns"], e) for r in ok for e in r.engagements]
        eng_t = np.array([(s - t0) * 1e-9 + (e["t_contact_s"] or 0.0) for s, e in eng])
        scale_t = np.concatenate([bag_t, eng_t]) if eng_t.size else bag_t
        _, unit = _time_axis(scale_t)
        div = {"h": 3600.0, "min": 60.0, "s": 1.0}[unit]

        def col(rows, key):
            return np.array([np.nan if r.get(key) is None else r[key] for r in rows], float)

        rows = [r.row for r in ok]
        erows = [e for _s, e in eng]
        for ax, key, true_key, label in ((ax_mu, "mu_hat", "mu_true", "μ̂"),
                                         (ax_kiss, "kiss_hat", "kiss_true", "kiss point [m]")):
            per_bag = col(rows, key)
            per_eng = col(erows, key) if erows else np.array([])
            if not (np.isfinite(per_bag).any() or np.isfinite(per_eng).any()):
                ax.text(0.5, 0.5, "no fused estimate in these bags", ha="center",
                        va="center", transform=ax.transAxes)
            else:
                if np.isfinite(per_eng).any():
                    ax.plot(eng_t / div, per_eng, "o-", ms=3, lw=0.8, label="per engagement")
                    truth = col(erows, true_key)
                    if np.isfinite(truth).any():
                        ax.plot(eng_t / div, truth, "k--", lw=1.0, label="truth")
                ax.plot(bag_t / div, per_bag, "s", ms=6, mfc="none", label="per bag")
            ax.set_ylabel(label)
        for est, color in (("rise", "tab:red"), ("pi", "tab:blue"), ("fused", "tab:green")):
            for window, style in (("engaged", "o-"), ("free", "x:")):
                y = col(rows, f"{est}_clutch_{window}_rms")
                if np.isfinite(y).any():
                    ax_err.plot(bag_t / div, y, style, color=color, ms=4, lw=0.9,
                                label=f"{est.upper()} {window}")
        if not ax_err.get_legend_handles_labels()[0]:
            ax_err.text(0.5, 0.5, "no truth in these bags", ha="center", va="center",
                        transform=ax_err.transAxes)
        ax_err.set_ylabel("clutch-torque error RMS [N m]")
        for ax in (ax_mu, ax_kiss, ax_err):
            ax.set_xlabel(f"time since the first bag's start [{unit}]")
    else:
        for ax in (ax_mu, ax_kiss, ax_err):
            ax.text(0.5, 0.5, "no bag analyzed", ha="center", va="center",
                    transform=ax.transAxes)
    for ax in (ax_mu, ax_kiss, ax_err):
        ax.grid(True, alpha=0.3)
        if ax.get_legend_handles_labels()[0]:
            ax.legend(loc="best", fontsize=8)
    fig.suptitle(title)
    with atomic_file(path) as fh:
        fig.savefig(fh, format="png", dpi=100)


def write_campaign_files(out: Path, results: list[BagResult], title: str,
                         plot: bool = True) -> list[Path]:
    """The three files into ``out`` (``plot`` false: the two CSVs, as after Ctrl-C);
    returns their paths."""
    paths = [out / "campaign.csv", out / "engagements.csv"]
    write_campaign_csv(paths[0], results)
    write_engagements_csv(paths[1], results)
    if plot:
        paths.append(out / "campaign.png")
        write_campaign_plot(paths[2], results, title)
    return paths
