"""Report files of INTERFACES.md: estimates.csv, estimates.png, metrics.json."""

from __future__ import annotations

import json
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

from seca_ros.report.csv_format import format_rows
from seca_ros.report.metrics import (
    CSV_COLUMNS,
    EstimateSeries,
    ReportMeta,
    compute_metrics,
    contact_time,
)

PLOT_POINTS = 6000   # per line; longer runs are min/max decimated, so no spike is lost


def write_csv(path: Path, series: EstimateSeries) -> None:
    """One row per sample, 15 significant digits; empty fields where there is no truth."""
    cols = np.column_stack([series.column(c) for c in CSV_COLUMNS])
    with open(path, "wb") as fh:
        fh.write((",".join(CSV_COLUMNS) + "\n").encode())
        fh.write(format_rows(cols))


def _decimate(t: np.ndarray, y: np.ndarray, points: int = PLOT_POINTS):
    """Min/max envelope decimation: keeps the extremes of each bucket."""
    n = len(t)
    if n <= points:
        return t, y
    b = n // (points // 2)
    m = (n // b) * b
    yy = y[:m].reshape(-1, b)
    tt = t[:m].reshape(-1, b)
    lo = np.nanargmin(np.where(np.isnan(yy), np.inf, yy), axis=1)
    hi = np.nanargmax(np.where(np.isnan(yy), -np.inf, yy), axis=1)
    rows = np.arange(yy.shape[0])
    first = np.minimum(lo, hi)
    second = np.maximum(lo, hi)
    ti = np.column_stack([tt[rows, first], tt[rows, second]]).ravel()
    yi = np.column_stack([yy[rows, first], yy[rows, second]]).ravel()
    return ti, yi


def write_plot(path: Path, series: EstimateSeries, meta: ReportMeta, title: str) -> None:
    """The paper's Fig. 2 side by side (load torque, its error, clutch torque), the fused
    clutch torque beside the static map, and μ̂ against the true μ with the kiss point."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = np.asarray(series.t)
    fused = series.fused_load is not None
    fig, axes = plt.subplots(1, 4 if fused else 3, figsize=(22 if fused else 17, 4.8),
                             constrained_layout=True)
    colors = {"rise": "tab:red", "pi": "tab:blue", "fused": "tab:green", "truth": "black"}
    names = ("rise", "pi", "fused") if fused else ("rise", "pi")
    labels = {"rise": "RISE", "pi": "PI", "fused": "fused (§7)"}
    panels = (("load torque $\\tau_L$ [N m]", "load"), ("clutch torque $T_c$ [N m]", "clutch"))
    ax_load, ax_err, ax_clutch = axes[:3]
    for ax, (label, key) in zip((ax_load, ax_clutch), panels, strict=True):
        if series.has_truth:
            ax.plot(*_decimate(t, series.column(f"truth_{key}")), "--", color=colors["truth"],
                    lw=1.4, label="truth", zorder=5)
        for est in names:
            suffix = " (map 12)" if key == "clutch" and est != "fused" else ""
            ax.plot(*_decimate(t, series.column(f"{est}_{key}")), "-", color=colors[est],
                    lw=1.0, label=labels[est] + suffix)
        ax.set_ylabel(label)
    if series.has_truth:
        for est in names:
            err = series.column(f"{est}_load") - series.column("truth_load")
            ax_err.plot(*_decimate(t, err), "-", color=colors[est], lw=0.9,
                        label=f"{labels[est]} − truth")
        ax_err.axhline(0.0, color="black", lw=0.6)
    else:
        ax_err.text(0.5, 0.5, "no truth in this run", ha="center", va="center",
                    transform=ax_err.transAxes)
    ax_err.set_ylabel("load-torque error [N m]")
    if fused:
        ax_mu = axes[3]
        if series.truth_mu is not None:
            ax_mu.plot(*_decimate(t, series.column("truth_mu")), "--", color="black", lw=1.4,
                       label="true $\\mu$", zorder=5)
        ax_mu.plot(*_decimate(t, series.column("mu_hat")), "-", color=colors["fused"], lw=1.0,
                   label="$\\hat\\mu$ (fused)")
        ax_mu.set_ylabel("friction coefficient $\\mu$ [-]")
        mu = series.column("mu_hat")
        mu = mu[np.isfinite(mu)]
        if mu.size:   # the bulk, not the first samples after the gate opens
            lo, hi = np.percentile(mu, [2, 98])
            ax_mu.set_ylim(lo - 0.03, hi + 0.03)
        ax_mu.legend(loc="upper left", fontsize=8)
        ax_kiss = ax_mu.twinx()
        if series.truth_kiss is not None:
            ax_kiss.plot(t, series.column("truth_kiss") * 1e3, ":", color="0.3", lw=1.4,
                         label="true kiss point")
        ax_kiss.plot(t, series.column("kiss_hat") * 1e3, "-", color="tab:purple", lw=1.2,
                     label="learned kiss point")
        ax_kiss.set_ylabel("kiss point [mm of plate travel]")
        k = np.concatenate([series.column("kiss_hat"), series.column("truth_kiss")]) * 1e3
        k = k[np.isfinite(k)]
        if k.size:
            ax_kiss.set_ylim(k.min() - 0.05, k.max() + 0.05)
        ax_kiss.legend(loc="lower right", fontsize=8)
    tc, te = contact_time(series, meta), meta.t_engaged
    for i, ax in enumerate(axes):
        for x, name in ((tc, "contact"), (te, "engaged")):
            if x is not None:
                ax.axvline(x, color="0.5", lw=0.8, ls=":")
                ax.text(x, 1.0, f" {name}", transform=ax.get_xaxis_transform(), fontsize=8,
                        va="top", color="0.35")
        ax.set_xlabel("time [s]")
        ax.grid(True, alpha=0.3)
        if i < 3 and ax.get_legend_handles_labels()[0]:
            ax.legend(loc="best", fontsize=8)
    fig.suptitle(title)
    fig.savefig(path, dpi=110)
    plt.close(fig)


def write_report(out_dir: str | Path, series: EstimateSeries, meta: ReportMeta,
                 title: str | None = None) -> dict:
    """Write the three report files into ``out_dir``; returns the metrics."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    metrics = compute_metrics(series, meta)
    # The CSV formatter runs without the GIL: format it beside the figure.
    with ThreadPoolExecutor(max_workers=1) as pool:
        csv_done = pool.submit(write_csv, out / "estimates.csv", series)
        (out / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n")
        write_plot(out / "estimates.png", series, meta,
                   title or f"SECA load- and clutch-torque estimates ({meta.scenario or 'bag'})")
        csv_done.result()
    return metrics
