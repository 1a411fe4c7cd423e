"""``seca calibrate BAG [BAG ...] --out FILE``: the pack characteristic from a measured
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

import argparse
import math

import numpy as np

from seca_ros import topics as T
from seca_ros.errors import CommandError
from seca_ros.report import outdir

HELP = "fit the pack characteristic from bags with a measured clutch torque (SECA_MODEL §9)"
KNOT_STEP = 1.0e-4          # [m] of penetration between table points
MIN_POINTS = 200            # slip samples with the reference, fewest for a fit


class CalibrationError(CommandError):
    """A bag without the reference, too little travel, or an --out FILE refused."""


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("bag", nargs="+", metavar="BAG", help="bags holding the reference torque")
    p.add_argument("--out", required=True, metavar="FILE",
                   help="the ROS 2 parameter file fragment to write")
    p.add_argument("--reference-topic", default=T.REFERENCE_CLUTCH, metavar="T",
                   help="measured clutch torque, WrenchStamped torque.z (%(default)s)")
    p.add_argument("--params", action="append", default=None, metavar="FILE",
                   help="parameter file (default: the shipped one); repeatable: later files "
                        "override earlier ones key by key")
    outdir.add_overwrite_argument(p)


def slip_points(path: str, params, reference_topic: str) -> tuple[np.ndarray, np.ndarray]:
    """(penetration [m], normal force [N]) of one bag's slip samples, by (10)."""
    from seca_ros.estimation.bank import EstimatorBank
    from seca_ros.io.session import read_run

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


def run(args: argparse.Namespace) -> int:
    import yaml

    from seca_ros.estimation.fusion import pack_force
    from seca_ros.params import load_params, params_from_dict

    params = load_params(args.params)
    # a link or a folder at --out is refused, an existing file unless --overwrite
    out = outdir.check_output_file(args.out, args.overwrite)
    pens, fns = [], []
    for bag in args.bag:
        p, f = slip_points(bag, params, args.reference_topic)
        pens.append(p)
        fns.append(f)
    pen, fn = np.concatenate(pens), np.concatenate(fns)
    need = params.fusion.fit_travel
    if len(pen) < MIN_POINTS or float(pen.max()) < need:
        raise CalibrationError(f"too little pack travel covered in slip: "
                               f"{1e3 * float(pen.max(initial=0.0)):.3f} mm over {len(pen)} "
                               f"samples (need {1e3 * need:.3f} mm, {MIN_POINTS} samples)")
    travel, force, se = fit_table(pen, fn)
    fit = np.array([pack_force(x, travel, force) for x in pen])
    residual_n = float(np.sqrt(np.mean((fn - fit) ** 2)))
    # the table's own 1σ, relative, at the knots above a tenth of the peak force: the
    # per-sample scatter is the load estimate's noise, which σ(T̂c) carries apart
    big = force >= 0.1 * float(force[-1])
    tol = float(np.max(se[big] / force[big]))
    kp_implied = float(np.sum(pen * fn) / np.sum(pen * pen))    # F = k pen, least squares
    fusion = {"pack_model": "table",
              "pack_travel": [float(f"{x:.9g}") for x in travel],
              "pack_force": [float(f"{x:.9g}") for x in force],
              "pack_tolerance": float(f"{tol:.6g}"),
              "link_tolerance": 0.0}
    # the fragment on top of these parameters must validate (one line if not)
    merged = {g: dict(v) for g, v in _as_dict(params).items()}
    merged["fusion"].update(fusion)
    params_from_dict(merged)
    text = ("# seca calibrate: the pack over the estimator's own plate travel (SECA_MODEL.md "
            "§9)\n# from " + ", ".join(str(b) for b in args.bag) + "\n"
            + yaml.safe_dump({"/**": {"ros__parameters": {"fusion": fusion}}},
                             sort_keys=False, default_flow_style=None))
    out.parent.mkdir(parents=True, exist_ok=True)
    outdir.write_file_atomically(out, text, overwrite=args.overwrite)
    kp_conf = params.plant.kp
    print(f"pack fit: {len(pen)} slip samples from {len(args.bag)} bag(s), penetration "
          f"0-{1e3 * float(pen.max()):.3f} mm, {len(travel)} table points")
    print(f"residual {residual_n:.1f} N rms; pack_tolerance {tol:.4f} (the table's largest "
          f"relative 1 sigma above 10 % of the peak force)")
    print(f"implied kp {kp_implied:.4g} N/m against the configured {kp_conf:.4g} N/m "
          f"({100.0 * (kp_implied / kp_conf - 1.0):+.2f} %)")
    print(f"wrote {out}")
    return 0


def _as_dict(params) -> dict:
    from dataclasses import asdict

    from seca_ros.params import GROUPS

    return {g: asdict(getattr(params, g)) for g in GROUPS}
