"""Fused clutch torque through a long hold (SECA_MODEL.md §8), and the cause of a drift.

Claim: on `nominal` with a long hold (``scenario.duration``), the fused T̂c stays within
the issue-18 targets: RMS over the whole hold ≤ 2 % of the final true Tc, over its last
5 s ≤ 2 %, and no drift (last 5 s no worse than the first second + 1 % of Tc). Printed per
window of the hold: T̂c error RMS, μ̂, the fused load estimate against the true τL, the
encoder ticks seen (counts that changed at standstill) and the hold flag; then the same
figures for μ / kiss-point combinations, and for μ changing during the hold (heating);
each with the mean σ(T̂c) over the hold and the coverage of its ±2σ band (§9).

    .venv/bin/python bench/bench_hold.py [--seconds 60] [--window 10] [--combos] [--heat]
        [--pack-tolerance RHO --link-tolerance RHO]
"""

from __future__ import annotations

import argparse

import numpy as np

from seca_ros.estimation.bank import EstimatorBank
from seca_ros.params import load_params
from seca_ros.scenario.rig import run_scenario
from seca_ros.scenario.scenarios import Scenario, get_scenario


def hold_figures(t: np.ndarray, tc_true: np.ndarray, tc_hat: np.ndarray,
                 t_hold: float) -> dict[str, float]:
    """Issue-18 hold targets [% of the final true Tc] over t ≥ t_hold."""
    h = t >= t_hold
    err = (tc_hat - tc_true)[h]
    th = t[h]
    final = float(tc_true[-1])

    def rms(sel: np.ndarray) -> float:
        return float(np.sqrt(np.mean(err[sel] ** 2))) / final * 100.0

    return {"hold_s": float(th[-1] - th[0]), "rms_pct": rms(np.ones(len(th), bool)),
            "first_s_pct": rms(th < th[0] + 1.0), "last_5s_pct": rms(th >= th[-1] - 5.0),
            "max_abs_pct": float(np.max(np.abs(err))) / final * 100.0}


def run(sc: Scenario) -> tuple:
    r = run_scenario(sc)
    bank = EstimatorBank(sc.nominal_params)
    est = bank.run_batch(r.stamps_ns, r.theta_m, r.omega_m, r.u_volts)
    return r, est


def table(sc: Scenario, r, est, window: float) -> None:
    t = r.t
    final = r.clutch_torque[-1]
    ticks = np.concatenate([[0], np.diff(r.encoder_count) != 0])
    hold = getattr(est, "hold", None)
    print(f"{'window [s]':>14} {'Tc err rms %':>12} {'mean %':>8} {'mu_hat':>8} {'mu':>7} "
          f"{'tauL_hat':>9} {'tauL':>8} {'ticks':>6} {'hold':>5}")
    edges = np.arange(sc.t_engaged, t[-1] + 1e-9, window)
    for a in edges:
        s = (t >= a) & (t < a + window)
        if not s.any():
            continue
        e = (est.fused_clutch - r.clutch_torque)[s]
        mu = est.mu_hat[s]
        print(f"{a:6.1f}-{a + window:6.1f} {np.sqrt(np.mean(e ** 2)) / final * 100:12.3f} "
              f"{np.mean(e) / final * 100:+8.3f} {np.nanmean(mu):8.4f} {np.mean(r.mu[s]):7.4f} "
              f"{np.mean(est.fused_load[s]):9.4f} {np.mean(r.tau_load[s]):8.4f} "
              f"{int(ticks[s].sum()):6d} {np.mean(hold[s]) if hold is not None else 0:5.2f}")


def summary(label: str, sc: Scenario, r, est) -> dict[str, float]:
    f = hold_figures(r.t, r.clutch_torque, est.fused_clutch, sc.t_engaged)
    static = hold_figures(r.t, r.clutch_torque, est.rise_clutch, sc.t_engaged)
    ok = (f["rms_pct"] <= 2.0 and f["last_5s_pct"] <= 2.0
          and f["last_5s_pct"] <= f["first_s_pct"] + 1.0)
    # σ(T̂c) over the hold (SECA_MODEL.md §9): its mean and how often ±2σ covers Tc
    h = r.t >= sc.t_engaged
    sig = est.fused_clutch_sigma[h]
    cover = float(np.mean(np.abs((est.fused_clutch - r.clutch_torque)[h]) <= 2.0 * sig))
    print(f"{label:34s} hold {f['hold_s']:7.1f} s  RMS {f['rms_pct']:5.2f} %  first 1 s "
          f"{f['first_s_pct']:5.2f} %  last 5 s {f['last_5s_pct']:5.2f} %  max "
          f"{f['max_abs_pct']:5.2f} %  (static map (12): {static['rms_pct']:5.2f} %)  "
          f"{'MET' if ok else 'NOT MET'};  sigma {100 * np.mean(sig) / r.clutch_torque[-1]:.2f} "
          f"%, +-2 sigma covers {100 * cover:.1f} %")
    return f


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=60.0, help="scenario.duration [s]")
    ap.add_argument("--window", type=float, default=10.0, help="table window [s]")
    ap.add_argument("--combos", action="store_true", help="mu / kiss-point combinations")
    ap.add_argument("--heat", action="store_true", help="mu changing during the hold")
    ap.add_argument("--pack-tolerance", type=float, default=None,
                    help="fusion.pack_tolerance (σ only; a calibrated pack: its fit's)")
    ap.add_argument("--link-tolerance", type=float, default=None,
                    help="fusion.link_tolerance (σ only; 0 after a calibration)")
    args = ap.parse_args()
    base = load_params().with_group("scenario", duration=args.seconds)
    tol = {k: v for k, v in (("pack_tolerance", args.pack_tolerance),
                             ("link_tolerance", args.link_tolerance)) if v is not None}
    if tol:
        base = base.with_group("fusion", **tol)
    sc = get_scenario("nominal", base)
    r, est = run(sc)
    print(f"nominal, {args.seconds:g} s ({len(r.t)} samples at 1 kHz), engaged at "
          f"{sc.t_engaged} s; final Tc {r.clutch_torque[-1]:.2f} N m")
    table(sc, r, est, args.window)
    summary("nominal", sc, r, est)
    x0 = base.plant.x_kiss
    if args.combos:
        for mu in (0.24, 0.30, 0.36):
            for dk in (-1.0e-4, 0.0, 1.0e-4):
                true = base.with_group("plant", mu=mu, x_kiss=x0 + dk)
                s2 = Scenario(f"mu{mu}_kiss{dk * 1e3:+.1f}", "", true, base)
                r2, e2 = run(s2)
                summary(f"mu {mu:.2f}, kiss {dk * 1e3:+.1f} mm", s2, r2, e2)
    if args.heat:
        mu0 = base.plant.mu
        for dmu in (0.005, 0.02, -0.02):
            def cond(t: float, dmu: float = dmu) -> tuple[float, float]:
                frac = min(max((t - sc.t_engaged) / (args.seconds - sc.t_engaged), 0.0), 1.0)
                return mu0 + dmu * frac, x0

            true = base.with_group("plant", mu_min=0.2, mu_max=0.4)
            s3 = Scenario(f"heat{dmu:+.3f}", "", true, base, condition=cond)
            r3, e3 = run(s3)
            print(f"\nmu {mu0:.3f} -> {mu0 + dmu:.3f} linearly over the hold:")
            table(s3, r3, e3, args.window)
            summary(f"mu {mu0:.3f} -> {mu0 + dmu:.3f} in the hold", s3, r3, e3)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
