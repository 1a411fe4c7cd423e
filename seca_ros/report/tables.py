"""Summary tables for the terminal (rich) and for the README (Markdown)."""

from __future__ import annotations

from rich.console import Console
from rich.table import Table

from seca_ros.report.metrics import ESTIMATORS, WINDOWS


def _fmt(x: float | None, digits: int = 4) -> str:
    return "—" if x is None else f"{x:.{digits}f}"


def summary_table(metrics: dict, title: str | None = None) -> Table:
    """Error RMS / max per window, estimator and quantity, plus the settling time."""
    table = Table(title=title or f"scenario {metrics.get('scenario') or '(bag)'}: "
                  f"{metrics['samples']} samples, contact "
                  f"{_fmt(metrics['contact_time_s'], 3)} s, engaged "
                  f"{_fmt(metrics['engaged_time_s'], 3)} s")
    table.add_column("est.", no_wrap=True)
    table.add_column("error of", no_wrap=True)
    for w in WINDOWS:
        table.add_column(f"{w} rms", justify="right", no_wrap=True)
        table.add_column(f"{w} max", justify="right", no_wrap=True)
    table.add_column("settle [s]", justify="right", no_wrap=True)
    for est in ESTIMATORS:
        if est not in metrics["estimators"]:
            continue
        e = metrics["estimators"][est]
        for q, unit in (("load_torque", "τL [N m]"), ("clutch_torque", "Tc [N m]")):
            cells = []
            digits = 4 if q == "load_torque" else 2
            for w in WINDOWS:
                s = e[q][w]
                cells += [_fmt(s and s["rms"], digits), _fmt(s and s["max"], digits)]
            settle = _fmt(e["settling_time_s"], 3) if q == "load_torque" else ""
            table.add_row(est.upper(), unit, *cells, settle)
    return table


def print_summary(metrics: dict, lines: list[str] | None = None,
                  console: Console | None = None) -> None:
    # Wide enough for the table even when stdout is a pipe or a CI log.
    console = console or Console(width=max(120, Console().width))
    console.print(summary_table(metrics))
    line = fusion_line(metrics)
    if line:
        console.print(line, markup=False, highlight=False, soft_wrap=True)
    for line in lines or []:
        console.print(line, markup=False, highlight=False, soft_wrap=True)


def fusion_line(metrics: dict) -> str | None:
    """μ̂, the learned kiss point and the engagements of the fused estimator, one line."""
    fu = metrics.get("fusion")
    if not fu:
        return None

    def pair(hat: float | None, true: float | None, scale: float, digits: int) -> str:
        h = "—" if hat is None else f"{hat * scale:.{digits}f}"
        return h if true is None else f"{h} (true {true * scale:.{digits}f})"

    line = (f"fused: {fu['engagements']} engagement(s), mu-hat engaged "
            f"{pair(fu['mu_hat_engaged_mean'], fu['mu_true'], 1.0, 4)}, kiss point "
            f"{pair(fu['kiss_point_m'], fu['kiss_point_true_m'], 1e3, 4)} mm")
    return line + trust_text(fu)


def trust_text(fu: dict) -> str:
    """The ±2σ band of T̂c over the engaged window (SECA_MODEL.md §9), and with truth the
    mean |error| it stands for and the share of samples it covers."""
    sigma = fu.get("sigma_engaged_mean")
    if sigma is None:
        return ""
    text = f"; Tc-hat band +/-2 sigma engaged {2.0 * sigma:.2f} N m"
    if fu.get("clutch_abs_error_engaged_mean") is not None:
        text += f" (mean |error| {fu['clutch_abs_error_engaged_mean']:.2f} N m"
        if fu.get("coverage_2sigma") is not None:
            text += f", covers {100.0 * fu['coverage_2sigma']:.1f} % of engaged samples"
        text += ")"
    return text


def markdown_rows(metrics: dict) -> list[str]:
    """One Markdown row per estimator: load-torque rms per window, engaged mean-free."""
    rows = []
    for est in ESTIMATORS:
        if est not in metrics["estimators"]:
            continue
        e = metrics["estimators"][est]["load_torque"]
        c = metrics["estimators"][est]["clutch_torque"]
        cells = [_fmt(e[w] and e[w]["rms"]) for w in WINDOWS]
        cells += [_fmt(c[w] and c[w]["rms"], 1) for w in WINDOWS]
        cells.append(_fmt(metrics["estimators"][est]["settling_time_s"], 3))
        rows.append(f"| {metrics['scenario']} | {est.upper()} | " + " | ".join(cells) + " |")
    return rows
