"""The core of ``seca calibrate``: the pack characteristic from a measured
clutch torque (SECA_MODEL.md §9), without knowing μ.

During slip the plate balance (10) gives the normal force from the reference torque::

    Fn = (Tc_ref + Ng τ̂L − T̂fa) / β,      paired with      pen = x̂p − x̂kiss,
    x̂p = β (θm/Ng − Ng τ̂L/ka)

where τ̂L, T̂fa (= T̂c − β F̂n + Ng τ̂L of the fused estimator), x̂kiss are the fused
estimator's own, re-run over the bag with the configured parameters. A least-squares
fit of a piecewise-linear force-over-penetration table (knots every
``KNOT_STEP`` of the travel covered) gives
``fusion.pack_travel``/``pack_force``; the table's largest relative standard error above
a tenth of the peak force gives ``fusion.pack_tolerance``. The
table is over the estimator's own x̂p, so it absorbs an error of plant.ka too:
``fusion.link_tolerance`` is written as 0. "Slip" is the gate open with the motor
moving (more than one encoder count a sample): in a hold τ̂L is only known to the
motor's static band (§8).
"""

from __future__ import annotations

import math

import numpy as np

from seca_ros.errors import CommandError
from seca_ros.estimation.bank import EstimatorBank
from seca_ros.io.session import read_run

KNOT_STEP = 1.0e-4          # [m] of penetration between table points
MIN_POINTS = 200            # slip samples with the reference, fewest for a fit


class CalibrationError(CommandError):
    """A bag without the reference, too little travel, or an --out FILE refused."""


def slip_points(path: str, params, reference_topic: str) -> tuple[np.ndarray, np.ndarray]:
    """(penetration [m], normal force [N]) of one bag's slip samples, by (10)."""
    run = read_run(path, reference_topic=reference_topic)    # one pass over the bag
    ref = run.get("reference_clutch")
    if ref is None or not np.isfinite(ref).any():
        raise CalibrationError(f"bag {path} has no {reference_topic} (a measured clutch "
                               f"torque): nothing to calibrate against")
    est = EstimatorBank(params).run_batch(run.stamps_ns, run.theta_m, run.omega_m,
                                          run.u_volts)
    pl, sensor = params.plant, params.sensor
    tau = est.fused_load
    xp = pl.beta * (run.theta_m / pl.Ng - pl.Ng * tau / pl.ka)
    pen = xp - est.kiss_hat
    tfa = est.fused_clutch - pl.beta * est.fused_normal_force + pl.Ng * tau
    count = sensor.count_speed
    # slip: gate open, T̂c not clamped at 0 (T̂fa recoverable), the motor moving, and not
    # in the last three time constants 1/rise_ks of the observer before the motor stops
    # (its lag while the motion ends: τ̂L is good only where it has settled)
    moving = np.abs(run.omega_m) > 1.5 * count
    n_lag = int(math.ceil(3.0 / (params.observer.rise_ks * sensor.sample_period)))
    settled = moving.copy()
    stops = np.flatnonzero(moving[:-1] & ~moving[1:]) + 1
    for k in stops.tolist():
        settled[max(k - n_lag, 0):k] = False
    ok = ((est.gate != 0.0) & (est.fused_clutch > 0.0) & settled
          & np.isfinite(ref) & np.isfinite(tau) & (pen > 0.0))
    fn = (ref + pl.Ng * tau - tfa) / pl.beta
    return pen[ok], fn[ok]


def fit_table(pen: np.ndarray, fn: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Least squares of a piecewise-linear F(pen) with knots from 0 to the largest
    penetration, every KNOT_STEP (hat functions); forced non-negative, non-decreasing.
    Also the 1σ standard error of each knot's force: σr² diag((AᵀA)⁻¹), with σr² from
    the residual and the sample count cut to its effective value n (1 − ρ1)/(1 + ρ1)
    for the residual's lag-1 autocorrelation ρ1 (the observer's noise is not white)."""
    top = float(pen.max())
    n_seg = max(1, int(math.ceil(top / KNOT_STEP - 1e-9)))
    knots = np.linspace(0.0, top, n_seg + 1)
    h = knots[1] - knots[0]
    idx = np.minimum((pen / h).astype(np.int64), n_seg - 1)
    w = pen / h - idx
    a = np.zeros((len(pen), n_seg + 1))
    rows = np.arange(len(pen))
    a[rows, idx] = 1.0 - w
    a[rows, idx + 1] = w
    force, *_ = np.linalg.lstsq(a, fn, rcond=None)
    r = fn - a @ force
    dof = max(len(pen) - len(knots), 1)
    var_r = float(r @ r) / dof
    rho = float(np.corrcoef(r[:-1], r[1:])[0, 1]) if len(r) > 2 else 0.0
    inflate = (1.0 + rho) / (1.0 - rho) if -1.0 < rho < 1.0 else float(len(r))
    se = np.sqrt(np.maximum(np.diag(np.linalg.pinv(a.T @ a)), 0.0) * var_r * max(inflate, 1.0))
    force = np.maximum.accumulate(np.maximum(force, 0.0))
    if force[1] <= force[0]:
        force[1] = force[0] + 1e-6 * max(force[-1], 1.0)
    return knots, force, se
