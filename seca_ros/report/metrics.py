"""Metric windows and errors of SECA_MODEL.md §6, in the layout of INTERFACES.md.

free = [0, t_contact), slip = [t_contact, t_engaged), engaged = [t_engaged, end];
t_contact is the first sample with true Fn > 0 where truth exists, else the
scenario's tc; errors are estimate minus truth [N m]. Settling time: time after
contact from which the 20 ms moving average of the load-torque error stays
within ±2 % of the final true τL until t_contact + 0.5 s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

ESTIMATORS = ("rise", "pi", "fused")
WINDOWS = ("free", "slip", "engaged")
# estimates.csv columns of INTERFACES.md "Report files", in that order.
CSV_COLUMNS = ("t", "theta_m", "omega_m", "u", "rise_load", "pi_load", "rise_clutch",
               "pi_clutch", "truth_load", "truth_clutch", "fused_load", "fused_clutch",
               "fused_normal_force", "mu_hat", "kiss_hat", "truth_normal_force", "truth_mu",
               "truth_kiss", "fused_clutch_sigma", "reference_clutch")


@dataclass
class EstimateSeries:
    """One row per sample. ``t`` in seconds from the first sample; truth arrays are
    NaN (or None) where the run has no truth."""

    t: np.ndarray
    theta_m: np.ndarray
    omega_m: np.ndarray
    u: np.ndarray
    rise_load: np.ndarray
    pi_load: np.ndarray
    rise_clutch: np.ndarray
    pi_clutch: np.ndarray
    truth_load: np.ndarray | None = None
    truth_clutch: np.ndarray | None = None
    truth_normal_force: np.ndarray | None = None
    # The fused estimator's outputs and their truth (None: empty CSV fields). mu_hat is
    # NaN where the contact gate is closed or F̂n < fusion.mu_min_force; kiss_hat and
    # truth_kiss are the kiss point held at each sample [m of plate travel].
    fused_load: np.ndarray | None = None
    fused_clutch: np.ndarray | None = None
    fused_normal_force: np.ndarray | None = None
    mu_hat: np.ndarray | None = None
    kiss_hat: np.ndarray | None = None
    truth_mu: np.ndarray | None = None
    truth_kiss: np.ndarray | None = None
    fused_gate: np.ndarray | None = None     # the fused estimator's contact gate (not in the CSV)
    # σ(T̂c) [N m] (SECA_MODEL.md §9), and a measured clutch torque (/seca/reference/clutch)
    fused_clutch_sigma: np.ndarray | None = None
    reference_clutch: np.ndarray | None = None

    def column(self, name: str) -> np.ndarray:
        v = getattr(self, name)
        return np.full(len(self.t), np.nan) if v is None else np.asarray(v, float)

    @property
    def has_truth(self) -> bool:
        return self.truth_load is not None and bool(np.any(np.isfinite(self.truth_load)))


@dataclass(frozen=True)
class ReportMeta:
    """What the run knows besides its samples (None where unknown)."""

    scenario: str | None
    t_contact: float | None      # the scenario's tc [s], used when there is no truth
    t_engaged: float | None      # the scenario's te [s]
    extra: dict = field(default_factory=dict)


def _json_num(x: float) -> float | None:
    return None if x is None or not math.isfinite(x) else float(x)


def contact_time(series: EstimateSeries, meta: ReportMeta) -> float | None:
    fn = series.truth_normal_force
    if fn is not None:
        hit = np.flatnonzero(np.nan_to_num(np.asarray(fn, float), nan=0.0) > 0.0)
        if hit.size:
            return float(series.t[hit[0]])
    return meta.t_contact


def _window_masks(t: np.ndarray, tc: float | None, te: float | None) -> dict[str, np.ndarray]:
    n = len(t)
    if tc is None or te is None:
        return {w: np.zeros(n, bool) for w in WINDOWS}
    return {"free": t < tc, "slip": (t >= tc) & (t < te), "engaged": t >= te}


def _err_stats(err: np.ndarray, mask: np.ndarray) -> dict[str, float | None] | None:
    e = err[mask]
    e = e[np.isfinite(e)]
    if e.size == 0:
        return None
    return {"rms": float(np.sqrt(np.mean(e * e))), "max": float(np.max(np.abs(e)))}


def moving_average(x: np.ndarray, n: int) -> np.ndarray:
    """Trailing mean over n samples (fewer at the start)."""
    c = np.cumsum(np.insert(np.nan_to_num(x), 0, 0.0))
    idx = np.arange(1, len(x) + 1)
    lo = np.maximum(idx - n, 0)
    return (c[idx] - c[lo]) / (idx - lo)


def settling_time(t: np.ndarray, err: np.ndarray, truth: np.ndarray, tc: float,
                  window_s: float = 0.5, band: float = 0.02,
                  average_s: float = 0.020) -> float | None:
    """§6 settling time [s after contact]; None if still outside the band at tc + 0.5 s."""
    finite_truth = truth[np.isfinite(truth)]
    dt = median_step(t)
    if finite_truth.size == 0 or dt is None:
        return None
    ma = moving_average(err, max(1, int(round(average_s / dt))))
    tol = band * abs(float(finite_truth[-1]))
    inside = (t >= tc) & (t <= tc + window_s)
    idx = np.flatnonzero(inside)
    if idx.size == 0:
        return None
    bad = idx[~(np.abs(ma[idx]) <= tol)]
    if bad.size == 0:
        return 0.0
    if bad[-1] == idx[-1]:
        return None
    return float(t[bad[-1] + 1] - tc)


def median_step(t: np.ndarray) -> float | None:
    """Median of the increasing steps of ``t`` [s]; None without one (a single sample, or
    stamps all equal): duplicated stamps must not divide by zero."""
    if len(t) < 2:
        return None
    steps = np.diff(t)
    steps = steps[np.isfinite(steps) & (steps > 0.0)]
    return float(np.median(steps)) if steps.size else None


def sample_rate(t: np.ndarray) -> float | None:
    """1 / :func:`median_step` [Hz], or None."""
    dt = median_step(t)
    return None if dt is None else 1.0 / dt


def compute_metrics(series: EstimateSeries, meta: ReportMeta) -> dict:
    """metrics.json content, exactly the keys of INTERFACES.md."""
    from seca_ros.report.fusion_metrics import engagement_windows, fusion_block

    t = np.asarray(series.t, float)
    rate = sample_rate(t)
    tc = contact_time(series, meta)
    te = meta.t_engaged
    masks = _window_masks(t, tc, te)
    runs = engagement_windows(series)
    if len(runs.runs) > 1 or (runs.runs and (tc is None or te is None)):
        # Several engagements, or no times from truth or a scenario: the windows of
        # SECA_MODEL.md §7 (runs of true Fn > 0, else of the fused estimator's gate).
        masks = runs.masks
        tc = runs.runs[0].t_contact if tc is None else tc
        te = runs.runs[0].t_engaged
    has_truth = series.has_truth
    estimators = {}
    for name in ESTIMATORS:
        if name == "fused" and series.fused_load is None:
            continue
        entry: dict = {}
        for quantity, est_col, truth_col in (("load_torque", f"{name}_load", "truth_load"),
                                             ("clutch_torque", f"{name}_clutch", "truth_clutch")):
            if has_truth:
                err = series.column(est_col) - series.column(truth_col)
                entry[quantity] = {w: _err_stats(err, masks[w]) for w in WINDOWS}
            else:
                entry[quantity] = {w: None for w in WINDOWS}
        if has_truth and tc is not None:
            err = series.column(f"{name}_load") - series.column("truth_load")
            entry["settling_time_s"] = settling_time(t, err, series.column("truth_load"), tc)
        else:
            entry["settling_time_s"] = None
        estimators[name] = entry
    out = {
        "scenario": meta.scenario,
        "samples": int(len(t)),
        "rate_hz": round(rate, 6) if rate is not None else None,
        "contact_time_s": _json_num(tc) if tc is not None else None,
        "engaged_time_s": _json_num(te) if te is not None else None,
        "estimators": estimators,
    }
    if series.fused_load is not None:
        out["fusion"] = fusion_block(series, runs, masks)
    return out


def ramp_lag(series: EstimateSeries, tc: float, start: float = 0.05,
             stop: float = 0.5) -> dict[str, float | None]:
    """Mean load-torque error of each estimator over [tc + start, tc + stop]:
    the PI's lag while the load ramps shows as a negative mean."""
    if not series.has_truth:
        return {n: None for n in ESTIMATORS}
    t = np.asarray(series.t)
    m = (t >= tc + start) & (t <= tc + stop)
    out = {}
    for n in ESTIMATORS:
        e = (series.column(f"{n}_load") - series.column("truth_load"))[m]
        e = e[np.isfinite(e)]
        out[n] = float(e.mean()) if e.size else None
    return out
