"""Report files of INTERFACES.md: estimates.csv (or estimates.parquet), estimates.png,
metrics.json."""

from __future__ import annotations

import importlib.util
import json
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np

from seca_ros.errors import SecaError
from seca_ros.outdir import atomic_file, write_file_atomically
from seca_ros.report.metrics import (
    CSV_COLUMNS,
    EstimateSeries,
    ReportMeta,
    compute_metrics,
    contact_time,
)

PNG_DPI = 110
# Points per line; longer runs are min/max decimated, so no spike is lost: a panel is
# about 475 px wide at PNG_DPI, so this is two min/max buckets per pixel column. More
# points draw the same picture, slower (a dense 10-minute run: 3x the rasterizing).
PLOT_POINTS = 2000
FORMATS = ("csv", "parquet")
ESTIMATE_FILES = {"csv": "estimates.csv", "parquet": "estimates.parquet"}
PYARROW_HINT = ("--format parquet needs pyarrow, which is not installed "
                "(pip install -c constraints.txt pyarrow)")


class ReportFormatError(SecaError):
    """An output format seca cannot write here (unknown, or pyarrow missing)."""


def check_format(fmt: str) -> None:
    """:class:`ReportFormatError` (one line) unless ``fmt`` can be written here."""
    if fmt not in FORMATS:
        raise ReportFormatError(f"--format {fmt!r} is not one of {', '.join(FORMATS)}")
    if fmt == "parquet":
        if importlib.util.find_spec("pyarrow") is None:
            raise ReportFormatError(PYARROW_HINT)


def write_csv(path: Path, series: EstimateSeries) -> None:
    """One row per sample, 15 significant digits; empty fields where there is no truth."""
    # numba's compiled formatter: not imported by the figure's child, which imports this
    # module only to draw (numba's import is 0.3-0.5 s of CPU there)
    from seca_ros.report.csv_format import write_columns

    # one contiguous row per column (a row-major stack would be written with strides)
    cols = np.empty((len(CSV_COLUMNS), len(series.t)))
    for i, c in enumerate(CSV_COLUMNS):
        cols[i] = series.column(c)
    write_columns(path, ",".join(CSV_COLUMNS) + "\n", cols)


def write_parquet(path: Path, series: EstimateSeries) -> None:
    """The CSV's columns as float64 Parquet columns (NaN where the CSV field is empty),
    zstd-compressed: what pandas.read_parquet / polars.read_parquet load directly."""
    try:  # pyarrow: an optional dependency (requirements-dev), only for --format parquet
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:
        raise ReportFormatError(PYARROW_HINT) from None
    table = pa.table({c: pa.array(series.column(c), pa.float64()) for c in CSV_COLUMNS})
    with atomic_file(path) as fh:
        pq.write_table(table, fh, compression="zstd")


def _decimate(t: np.ndarray, y: np.ndarray, points: int = PLOT_POINTS):
    """Min/max envelope decimation: keeps the extremes of each bucket."""
    n = len(t)
    if n <= points:
        return t, y
    b = -(-n // (points // 2))         # bucket length: at most points // 2 buckets
    m = (n // b) * b
    ti, yi = _envelope(t[:m].reshape(-1, b), y[:m].reshape(-1, b))
    if m < n:                          # the last, shorter bucket: the run's end is drawn
        tl, yl = _envelope(t[m:].reshape(1, -1), y[m:].reshape(1, -1))
        ti, yi = np.concatenate([ti, tl]), np.concatenate([yi, yl])
    return ti, yi


def _envelope(tt: np.ndarray, yy: np.ndarray):
    """Each row's minimum and maximum (NaN ignored), in time order."""
    # NaN replaced first, so plain argmin/argmax (nanargmin would scan for NaN again)
    lo = np.argmin(np.where(np.isnan(yy), np.inf, yy), axis=1)
    hi = np.argmax(np.where(np.isnan(yy), -np.inf, yy), axis=1)
    rows = np.arange(yy.shape[0])
    first = np.minimum(lo, hi)
    second = np.maximum(lo, hi)
    ti = np.column_stack([tt[rows, first], tt[rows, second]]).ravel()
    yi = np.column_stack([yy[rows, first], yy[rows, second]]).ravel()
    return ti, yi


def _band(t: np.ndarray, lo: np.ndarray, hi: np.ndarray, points: int = PLOT_POINTS):
    """A band decimated to at most ``points`` x values: per bucket the lowest ``lo`` and
    the highest ``hi`` (the band only widens), at the bucket's first and last time."""
    n = len(t)
    if n <= points:
        return t, lo, hi
    b = -(-n // (points // 2))
    nb = -(-n // b)
    pad = nb * b - n
    lo_p = np.concatenate([lo, np.full(pad, np.nan)]).reshape(nb, b)
    hi_p = np.concatenate([hi, np.full(pad, np.nan)]).reshape(nb, b)
    starts = np.arange(nb) * b
    ends = np.minimum(starts + b, n) - 1
    with np.errstate(all="ignore"):      # a bucket all NaN (clutch open) stays NaN
        blo = np.where(np.isnan(lo_p).all(axis=1), np.nan,
                       np.nanmin(np.where(np.isnan(lo_p), np.inf, lo_p), axis=1))
        bhi = np.where(np.isnan(hi_p).all(axis=1), np.nan,
                       np.nanmax(np.where(np.isnan(hi_p), -np.inf, hi_p), axis=1))
    tt = np.column_stack([t[starts], t[ends]]).ravel()
    return tt, np.repeat(blo, 2), np.repeat(bhi, 2)


def plot_data(series: EstimateSeries, meta: ReportMeta, title: str) -> dict:
    """What the figure draws, min/max decimated to what a screen shows: every line has at
    most PLOT_POINTS points, whatever the run's length (plain arrays: cheap to send to
    the process that renders it). With the fused estimator: its lines beside the static
    map's, and μ̂ against the true μ with the kiss points (a fourth panel)."""
    t = np.asarray(series.t)
    truth = series.has_truth
    fused = series.fused_load is not None
    names = ("rise", "pi", "fused") if fused else ("rise", "pi")
    label = {"rise": "RISE", "pi": "PI", "fused": "fused (§7)"}
    lines: dict[str, list] = {"load": [], "error": [], "clutch": [], "mu": [], "kiss": []}
    for key in ("load", "clutch"):
        if truth:
            lines[key].append(("truth", "truth", *_decimate(t, series.column(f"truth_{key}"))))
        for est in names:
            suffix = " (map 12)" if key == "clutch" and est != "fused" else ""
            lines[key].append((est, label[est] + suffix,
                               *_decimate(t, series.column(f"{est}_{key}"))))
    if truth:
        for est in names:
            err = series.column(f"{est}_load") - series.column("truth_load")
            lines["error"].append((est, f"{label[est]} − truth", *_decimate(t, err)))
    limits: dict[str, tuple[float, float]] = {}
    band = None
    if fused and series.fused_clutch_sigma is not None:
        # SECA_MODEL.md §9: T̂c ± 2σ(T̂c), drawn where the clutch is closed
        tc, two = series.column("fused_clutch"), 2.0 * series.column("fused_clutch_sigma")
        closed = two > 0.0
        band = _band(t, np.where(closed, tc - two, np.nan), np.where(closed, tc + two, np.nan))
    if fused:
        if series.truth_mu is not None:
            lines["mu"].append(("truth", "true $\\mu$",
                                *_decimate(t, series.column("truth_mu"))))
        mu = series.column("mu_hat")
        lines["mu"].append(("fused", "$\\hat\\mu$ (fused)", *_decimate(t, mu)))
        mu = mu[np.isfinite(mu)]
        if mu.size:   # the bulk, not the first samples after the gate opens
            lo, hi = np.percentile(mu, [2, 98])
            limits["mu"] = (float(lo) - 0.03, float(hi) + 0.03)
        k = []
        for who, name, col in (("truth", "true kiss point", "truth_kiss"),
                               ("fused", "learned kiss point", "kiss_hat")):
            if getattr(series, col) is not None:
                y = series.column(col) * 1e3
                lines["kiss"].append((who, name, *_decimate(t, y)))
                k.append(y[np.isfinite(y)])
        k = np.concatenate(k) if k else np.empty(0)
        if k.size:
            limits["kiss"] = (float(k.min()) - 0.05, float(k.max()) + 0.05)
    return {"title": title, "truth": truth, "fused": fused, "lines": lines, "limits": limits,
            "band": band,
            "marks": [(x, name) for x, name in ((contact_time(series, meta), "contact"),
                                                (meta.t_engaged, "engaged")) if x is not None]}


def empty_figure(fused: bool):
    """The figure of :func:`render_plot` before any data: its axes with their labels and
    grids, as ``(fused, fig, axes, ax_kiss)`` (``ax_kiss`` None without the fused
    panel). The figure's child builds and draws one while it waits for the data, so that
    matplotlib's first-draw work (ticks, fonts, mathtext) is done by then."""
    # Figure + Agg canvas, not pyplot: no figure manager, no backend switch, less to import.
    # matplotlib (0.3-0.6 s to import) only in the process that draws: the figure's child.
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    # at the PNG's resolution: a draw before the data then measures the texts as saved
    fig = Figure(figsize=(22, 4.8) if fused else (17, 4.8), dpi=PNG_DPI)
    FigureCanvasAgg(fig)
    # Fixed margins: constrained layout measured every text twice (a third of the time).
    if fused:
        fig.subplots_adjust(left=0.035, right=0.965, bottom=0.11, top=0.88, wspace=0.25)
    else:
        fig.subplots_adjust(left=0.045, right=0.99, bottom=0.11, top=0.88, wspace=0.2)
    axes = fig.subplots(1, 4 if fused else 3)
    for ax, label in zip(axes, ("load torque $\\tau_L$ [N m]", "load-torque error [N m]",
                                "clutch torque $T_c$ [N m]",
                                "friction coefficient $\\mu$ [-]"), strict=False):
        ax.set_ylabel(label)
        ax.set_xlabel("time [s]")
        ax.grid(True, alpha=0.3)
    ax_kiss = None
    if fused:
        ax_kiss = axes[3].twinx()
        ax_kiss.set_ylabel("kiss point [mm of plate travel]")
    return fused, fig, axes, ax_kiss


def warm_up(empty, stop=lambda: False) -> None:
    """Draw the axes of an :func:`empty_figure` one by one (matplotlib's first-draw work:
    ticks, fonts, mathtext, about 0.02 s each) until ``stop()`` says the data is there.
    The PNG drawn afterwards is the same, byte for byte."""
    fig = empty[1]
    renderer = fig.canvas.get_renderer()
    for ax in fig.axes:
        if stop():
            return
        ax.draw(renderer)


def render_plot(path: Path, data: dict, empty=None) -> None:
    """The paper's Fig. 2 side by side: load torque, its error, clutch torque (and μ̂
    with the kiss points). ``empty``: an unused :func:`empty_figure` to draw into, if
    it has the panels ``data`` needs."""
    fused = data.get("fused", False)
    if empty is None or empty[0] != fused:
        empty = empty_figure(fused)
    _fused, fig, axes, ax_kiss = empty
    colors = {"rise": "tab:red", "pi": "tab:blue", "fused": "tab:green", "truth": "black"}
    ax_load, ax_err, ax_clutch = axes[:3]
    for ax, key in ((ax_load, "load"), (ax_clutch, "clutch")):
        for who, name, x, y in data["lines"][key]:
            if who == "truth":   # on top: the estimates that match it must not hide it
                ax.plot(x, y, "--", color=colors["truth"], lw=1.4, label=name, zorder=5)
            else:
                ax.plot(x, y, "-", color=colors[who], lw=1.0, label=name)
    if data.get("band") is not None:
        x, lo, hi = data["band"]
        ax_clutch.fill_between(x, lo, hi, color=colors["fused"], alpha=0.2, lw=0,
                               label="fused ±2σ (§9)")
    if data["truth"]:
        for who, name, x, y in data["lines"]["error"]:
            ax_err.plot(x, y, "-", color=colors[who], lw=0.9, label=name)
        ax_err.axhline(0.0, color="black", lw=0.6)
    else:
        ax_err.text(0.5, 0.5, "no truth in this run", ha="center", va="center",
                    transform=ax_err.transAxes)
    if fused:
        ax_mu = axes[3]
        for who, name, x, y in data["lines"]["mu"]:
            if who == "truth":
                ax_mu.plot(x, y, "--", color="black", lw=1.4, label=name, zorder=5)
            else:
                ax_mu.plot(x, y, "-", color=colors["fused"], lw=1.0, label=name)
        if "mu" in data["limits"]:
            ax_mu.set_ylim(*data["limits"]["mu"])
        ax_mu.legend(loc="upper left", fontsize=8)
        for who, name, x, y in data["lines"]["kiss"]:
            if who == "truth":
                ax_kiss.plot(x, y, ":", color="0.3", lw=1.4, label=name)
            else:
                ax_kiss.plot(x, y, "-", color="tab:purple", lw=1.2, label=name)
        if "kiss" in data["limits"]:
            ax_kiss.set_ylim(*data["limits"]["kiss"])
        ax_kiss.legend(loc="lower right", fontsize=8)
    for i, ax in enumerate(axes):
        for x, name in data["marks"]:
            ax.axvline(x, color="0.5", lw=0.8, ls=":")
            ax.text(x, 1.0, f" {name}", transform=ax.get_xaxis_transform(), fontsize=8,
                    va="top", color="0.35")
        if i < 3 and ax.get_legend_handles_labels()[0]:
            ax.legend(loc="best", fontsize=8)
    fig.suptitle(data["title"])
    # zlib level 1: the plot's flat colours compress almost as well, in a third of the time
    with atomic_file(path) as fh:
        fig.savefig(fh, format="png", dpi=PNG_DPI, pil_kwargs={"compress_level": 1})


def write_plot(path: Path, series: EstimateSeries, meta: ReportMeta, title: str) -> None:
    """estimates.png, rendered here."""
    render_plot(path, plot_data(series, meta, title))


def write_report(out_dir: str | Path, series: EstimateSeries, meta: ReportMeta,
                 title: str | None = None, fmt: str = "csv", metrics: dict | None = None,
                 figure=None) -> dict:
    """Write the three report files into ``out_dir`` (estimates in ``fmt``: csv or
    parquet); returns the metrics (``metrics`` if given, else computed here, while the
    estimates file is written).

    ``figure``: a started :class:`seca_ros.report.background.BackgroundFigure`: the
    figure is rendered there, and the caller calls its ``wait()``; else here."""
    check_format(fmt)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    writer = write_csv if fmt == "csv" else write_parquet
    # The figure's lines first, before the CSV's threads take the cores: the figure's
    # process renders them meanwhile. The CSV formatter (and Arrow's writer) runs without
    # the GIL, beside the metrics and (without a figure process) the figure itself.
    data = plot_data(series, meta, title or f"SECA load- and clutch-torque estimates "
                                            f"({meta.scenario or 'bag'})")
    here = figure is None or not figure.render(out / "estimates.png", data)
    with ThreadPoolExecutor(max_workers=1) as pool:
        estimates = pool.submit(writer, out / ESTIMATE_FILES[fmt], series)
        if metrics is None:
            metrics = compute_metrics(series, meta)
        if here:
            render_plot(out / "estimates.png", data)
        write_file_atomically(out / "metrics.json", json.dumps(metrics, indent=2) + "\n",
                              fsync=False)
        estimates.result()
    return metrics
