"""Report files of INTERFACES.md: estimates.csv (or estimates.parquet), estimates.png,
metrics.json."""

from __future__ import annotations

import importlib.util
import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from seca_ros.errors import SecaError
from seca_ros.outdir import abandon, atomic_file, write_file_atomically
from seca_ros.report.envelope import Envelope
from seca_ros.report.metrics import CSV_COLUMNS, EstimateSeries, ReportMeta, contact_time
from seca_ros.report.running import RunningMetrics

PNG_DPI = 110
# Points per line; longer runs are min/max decimated, so no spike is lost: a panel is
# about 475 px wide at PNG_DPI, so this is two min/max buckets per pixel column. More
# points draw the same picture, slower (a dense 10-minute run: 3x the rasterizing).
PLOT_POINTS = 2000
PARQUET_ROW_GROUP = 65_536     # rows per Parquet row group (10 MB of columns)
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


# The figure's lines, decimated together (one Envelope row each); absent ones are NaN.
PLOT_LINES = ("truth_load", "rise_load", "pi_load", "fused_load", "truth_clutch",
              "rise_clutch", "pi_clutch", "fused_clutch", "err_rise", "err_pi", "err_fused",
              "band_lo", "band_hi", "truth_mu", "mu_hat", "truth_kiss", "kiss_hat")
_L = {name: i for i, name in enumerate(PLOT_LINES)}


def plot_rows(series: EstimateSeries) -> np.ndarray:
    """The PLOT_LINES of a chunk of a series, one row each (kiss points in mm)."""
    y = np.full((len(PLOT_LINES), len(series.t)), np.nan)
    for name in ("truth_load", "rise_load", "pi_load", "fused_load", "truth_clutch",
                 "rise_clutch", "pi_clutch", "fused_clutch", "truth_mu", "mu_hat"):
        if getattr(series, name) is not None:
            y[_L[name]] = series.column(name)
    if series.truth_load is not None:
        for est in ("rise", "pi", "fused"):
            y[_L[f"err_{est}"]] = series.column(f"{est}_load") - y[_L["truth_load"]]
    if series.fused_load is not None and series.fused_clutch_sigma is not None:
        # SECA_MODEL.md §9: T̂c ± 2σ(T̂c), drawn where the clutch is closed
        tc, two = series.column("fused_clutch"), 2.0 * series.column("fused_clutch_sigma")
        closed = two > 0.0
        y[_L["band_lo"]] = np.where(closed, tc - two, np.nan)
        y[_L["band_hi"]] = np.where(closed, tc + two, np.nan)
    for name in ("truth_kiss", "kiss_hat"):
        if getattr(series, name) is not None:
            y[_L[name]] = series.column(name) * 1e3
    return y


@dataclass(frozen=True)
class PlotContent:
    """Which of the figure's lines a run has (known from its first chunk, but the truth:
    whether any of it is finite, at the end)."""

    truth: bool
    fused: bool
    band: bool
    truth_mu: bool
    kiss: tuple[bool, bool]          # true kiss point, learned kiss point

    @classmethod
    def of(cls, series: EstimateSeries, truth: bool) -> PlotContent:
        fused = series.fused_load is not None
        return cls(truth, fused, fused and series.fused_clutch_sigma is not None,
                   series.truth_mu is not None,
                   (series.truth_kiss is not None, series.kiss_hat is not None))


def _decimate(t: np.ndarray, y: np.ndarray, points: int = PLOT_POINTS):
    """Min/max envelope decimation of one line: keeps the extremes of each bucket."""
    env = Envelope(1, points, len(t))
    env.feed(t, np.asarray(y, float)[None])
    return env.line(0)


def plot_data(series: EstimateSeries, meta: ReportMeta, title: str) -> dict:
    """:func:`figure_data` of a whole series."""
    env = Envelope(len(PLOT_LINES), PLOT_POINTS, len(series.t))
    env.feed(series.t, plot_rows(series))
    return figure_data(env, PlotContent.of(series, series.has_truth),
                       [contact_time(series, meta), meta.t_engaged], title)


def figure_data(env: Envelope, what: PlotContent, marks: list[float | None],
                title: str) -> dict:
    """What the figure draws, min/max decimated to what a screen shows: every line has at
    most PLOT_POINTS points, whatever the run's length (plain arrays: cheap to send to
    the process that renders it). With the fused estimator: its lines beside the static
    map's, and μ̂ against the true μ with the kiss points (a fourth panel). ``marks``:
    the contact and engagement instants (None: not marked)."""
    names = ("rise", "pi", "fused") if what.fused else ("rise", "pi")
    label = {"rise": "RISE", "pi": "PI", "fused": "fused (§7)"}
    lines: dict[str, list] = {"load": [], "error": [], "clutch": [], "mu": [], "kiss": []}
    for key in ("load", "clutch"):
        if what.truth:
            lines[key].append(("truth", "truth", *env.line(_L[f"truth_{key}"])))
        for est in names:
            suffix = " (map 12)" if key == "clutch" and est != "fused" else ""
            lines[key].append((est, label[est] + suffix, *env.line(_L[f"{est}_{key}"])))
    if what.truth:
        for est in names:
            lines["error"].append((est, f"{label[est]} − truth", *env.line(_L[f"err_{est}"])))
    limits: dict[str, tuple[float, float]] = {}
    band = env.band(_L["band_lo"], _L["band_hi"]) if what.band else None
    if what.fused:
        if what.truth_mu:
            lines["mu"].append(("truth", "true $\\mu$", *env.line(_L["truth_mu"])))
        mu_line = env.line(_L["mu_hat"])
        lines["mu"].append(("fused", "$\\hat\\mu$ (fused)", *mu_line))
        mu = mu_line[1][np.isfinite(mu_line[1])]
        if mu.size:   # the bulk of the drawn extremes, not the first samples after the gate
            lo, hi = np.percentile(mu, [2, 98])
            limits["mu"] = (float(lo) - 0.03, float(hi) + 0.03)
        k = []
        for has, who, name, row in ((what.kiss[0], "truth", "true kiss point", "truth_kiss"),
                                    (what.kiss[1], "fused", "learned kiss point",
                                     "kiss_hat")):
            if has:
                x, y = env.line(_L[row])
                lines["kiss"].append((who, name, x, y))
                k.append(y[np.isfinite(y)])
        k = np.concatenate(k) if k else np.empty(0)
        if k.size:     # the envelope keeps every extreme: these are the run's
            limits["kiss"] = (float(k.min()) - 0.05, float(k.max()) + 0.05)
    return {"title": title, "truth": what.truth, "fused": what.fused, "lines": lines,
            "limits": limits, "band": band,
            "marks": [(x, name) for x, name in zip(marks, ("contact", "engaged"), strict=True)
                      if x is not None]}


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


class _ParquetColumns:
    """estimates.parquet written as it goes: float64 columns (NaN where the CSV field is
    empty), zstd, in row groups of PARQUET_ROW_GROUP rows whatever the appends were
    (so the bytes do not depend on them); in place only when :meth:`close` succeeds."""

    def __init__(self, path: Path) -> None:
        try:  # pyarrow: an optional dependency (requirements-dev), only for --format parquet
            import pyarrow as pa
            import pyarrow.parquet as pq
        except ImportError:
            raise ReportFormatError(PYARROW_HINT) from None
        self.pa = pa
        self.schema = pa.schema([(c, pa.float64()) for c in CSV_COLUMNS])
        self._ctx = atomic_file(path)
        self._fh = self._ctx.__enter__()
        self._writer = pq.ParquetWriter(self._fh, self.schema, compression="zstd")
        self._held: list[np.ndarray] = []
        self._rows = 0

    def append(self, cols: np.ndarray) -> None:
        self._held.append(cols)
        self._rows += cols.shape[1]
        if self._rows >= PARQUET_ROW_GROUP:
            self._flush(final=False)

    def _flush(self, final: bool) -> None:
        cols = np.concatenate(self._held, axis=1) if len(self._held) > 1 else self._held[0]
        n = cols.shape[1]
        stop = n if final else n - n % PARQUET_ROW_GROUP
        for r0 in range(0, stop, PARQUET_ROW_GROUP):
            part = cols[:, r0:min(stop, r0 + PARQUET_ROW_GROUP)]
            self._writer.write_table(self.pa.table(
                {c: self.pa.array(part[i], self.pa.float64()) for i, c in
                 enumerate(CSV_COLUMNS)}, schema=self.schema))
        self._held = [cols[:, stop:]] if stop < n else []
        self._rows = n - stop

    def close(self) -> None:
        try:
            if self._rows or not self._held:
                if not self._held:
                    self._held = [np.zeros((len(CSV_COLUMNS), 0))]
                self._flush(final=True)
            writer, self._writer = self._writer, None
            writer.close()
        except BaseException:
            self.abort()
            raise
        self._ctx.__exit__(None, None, None)

    def abort(self) -> None:
        """Leave no file (the run failed); Arrow's writer is closed first, on the
        temporary file that is then removed."""
        writer, self._writer = self._writer, None
        try:
            if writer is not None:
                writer.close()
        finally:
            abandon(self._ctx)


def _estimates_writer(path: Path, fmt: str):
    if fmt == "parquet":
        return _ParquetColumns(path)
    # numba's compiled formatter: not imported by the figure's child, which imports this
    # module only to draw (numba's import is 0.3-0.5 s of CPU there)
    from seca_ros.report.csv_format import ColumnsWriter

    return ColumnsWriter(path, ",".join(CSV_COLUMNS) + "\n")


class ReportStream:
    """The report of a run fed chunk by chunk (:meth:`feed` EstimateSeries chunks, ``t``
    from the run's first sample), in memory that does not grow with the run:
    estimates.csv (or .parquet) appended as it goes, the metrics as running sums
    (:class:`~seca_ros.report.running.RunningMetrics`), the figure's lines min/max
    decimated (:class:`~seca_ros.report.envelope.Envelope`; ``expected``: the samples
    the run announces). :meth:`close` writes estimates.png and metrics.json and puts
    the estimates file in place; :meth:`abort` (any failure) leaves none of them.
    ``out_dir`` None: the metrics only (a campaign's bag without ``--per-bag``).

    ``figure``: a started :class:`seca_ros.report.background.BackgroundFigure`: the
    figure is rendered there, and the caller calls its ``wait()``; else here."""

    def __init__(self, out_dir: str | Path | None, meta: ReportMeta, expected: int,
                 title: str | None = None, fmt: str = "csv", figure=None) -> None:
        check_format(fmt)
        self.meta, self.fmt, self.figure = meta, fmt, figure
        self.title = title or f"SECA load- and clutch-torque estimates ({meta.scenario or 'bag'})"
        self.metrics = RunningMetrics(meta)
        self.out = None if out_dir is None else Path(out_dir)
        self._writer = None
        self._env = None
        self._content: EstimateSeries | None = None
        self._expected = expected
        if self.out is not None:
            self.out.mkdir(parents=True, exist_ok=True)
            self._writer = _estimates_writer(self.out / ESTIMATE_FILES[fmt], fmt)
            self._env = Envelope(len(PLOT_LINES), PLOT_POINTS, expected)

    def feed(self, series: EstimateSeries) -> None:
        if self._content is None:
            self._content = series
        try:
            if self._writer is not None:
                # one contiguous row per column (a row-major stack would be written with
                # strides); the formatter runs without the GIL beside the sums below
                cols = np.empty((len(CSV_COLUMNS), len(series.t)))
                for i, c in enumerate(CSV_COLUMNS):
                    cols[i] = series.column(c)
                self._writer.append(cols)
                self._env.feed(series.t, plot_rows(series))
            self.metrics.feed(series)
        except BaseException:
            self.abort()
            raise

    def close(self) -> dict:
        """Finish the files; returns the metrics (metrics.json's content)."""
        try:
            metrics = self.metrics.result()
            if self.out is None:
                return metrics
            data = figure_data(self._env, PlotContent.of(self._content, self.metrics.has_truth),
                               [self.metrics.t_hit if self.metrics.t_hit is not None
                                else self.meta.t_contact, self.meta.t_engaged], self.title)
            here = self.figure is None or not self.figure.render(self.out / "estimates.png",
                                                                 data)
            if here:
                render_plot(self.out / "estimates.png", data)
            write_file_atomically(self.out / "metrics.json",
                                  json.dumps(metrics, indent=2) + "\n", fsync=False)
            writer, self._writer = self._writer, None
            writer.close()
            return metrics
        except BaseException:
            self.abort()
            raise

    def abort(self) -> None:
        """The run failed: no estimates file is left (the figure is not rendered)."""
        writer, self._writer = self._writer, None
        if writer is not None:
            writer.abort()


def write_report(out_dir: str | Path, series: EstimateSeries, meta: ReportMeta,
                 title: str | None = None, fmt: str = "csv", figure=None) -> dict:
    """Write the three report files of a whole series into ``out_dir`` (estimates in
    ``fmt``: csv or parquet), a :class:`ReportStream` of one chunk; returns the metrics."""
    stream = ReportStream(out_dir, meta, len(series.t), title, fmt, figure)
    stream.feed(series)
    return stream.close()
