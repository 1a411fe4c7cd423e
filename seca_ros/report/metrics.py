"""Metric windows and errors of SECA_MODEL.md §6, in the layout of INTERFACES.md.

free = [0, t_contact), slip = [t_contact, t_engaged), engaged = [t_engaged, end];
t_contact is the first sample with true Fn > 0 where truth exists, else the
scenario's tc; errors are estimate minus truth [N m]. Settling time: time after
contact from which the 20 ms moving average of the load-torque error stays
within ±2 % of the final true τL until t_contact + 0.5 s. The sums are kept by
:mod:`seca_ros.report.running`, chunk by chunk.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from seca_ros.report.running import RunningMetrics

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


def compute_metrics(series: EstimateSeries, meta: ReportMeta) -> dict:
    """metrics.json content of a whole series, exactly the keys of INTERFACES.md
    (:class:`~seca_ros.report.running.RunningMetrics` fed one chunk)."""
    acc = RunningMetrics(meta)
    acc.feed(series)
    return acc.result()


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
