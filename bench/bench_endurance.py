"""The `endurance` scenario (issue 18): the fused clutch torque over 30+ minutes of cycles.

Claim: over every engagement of `endurance` (190 cycles, holds 1-65 s, open 0.5-10 s, plant
μ 0.35 → 0.24 → back by heat, kiss point +0.1 mm by wear) the fused T̂c keeps each
engaged-window RMS ≤ 3 % of that engagement's peak, the median ≤ 2 %; |T̂c| ≤ 0.5 N·m RMS
while open; the learned kiss point within 20 µm of the truth at the end. Printed beside
the static map (12) of RISE in the same run, with the schedule's figures (length,
engagements, holds ≥ 60 s, μ range, largest μ change within a hold).

    .venv/bin/python bench/bench_endurance.py [--cycles N]
"""

from __future__ import annotations

import argparse
import dataclasses
import resource
import time

import numpy as np

from seca_ros.estimation.bank import EstimatorBank
from seca_ros.params import load_params
from seca_ros.report.fusion_metrics import fused_fields
from seca_ros.report.metrics import EstimateSeries, ReportMeta, compute_metrics
from seca_ros.scenario.rig import run_scenario
from seca_ros.scenario.scenarios import ENDURANCE, ENDURANCE_MU_COLD, described, get_scenario


def endurance_figures(sc, run, est) -> dict:
    """Issue-18 endurance figures from a run and its estimates (also used by the tests)."""
    series = EstimateSeries(run.t, run.theta_m, run.omega_m, run.u_volts, est.rise_load,
                            est.pi_load, est.rise_clutch, est.pi_clutch, run.tau_load,
                            run.clutch_torque, run.normal_force,
                            **fused_fields(est, sc.nominal_params, run.clutch_torque,
                                           run.normal_force, run.kiss_point))
    m = compute_metrics(series, ReportMeta(sc.name, sc.t_contact, sc.t_engaged))
    fu = m["fusion"]
    per = fu["per_engagement"]
    pct = np.array([p["fused_clutch_engaged_rms_pct"] for p in per])
    # the static map (12) of RISE over the same engaged windows
    static = []
    fn = run.normal_force
    starts = np.flatnonzero(np.diff(np.r_[0, (fn > 0).astype(int)]) == 1)
    stops = np.flatnonzero(np.diff(np.r_[(fn > 0).astype(int), 0]) == -1) + 1
    for a, b in zip(starts, stops, strict=True):
        tc = run.clutch_torque[a:b]
        eng = tc >= 0.9 * tc.max()
        e = (est.rise_clutch[a:b] - tc)[eng]
        static.append(100.0 * np.sqrt(np.mean(e ** 2)) / tc.max())
    hold = est.hold if est.hold is not None else np.zeros(len(run.t))
    return {"engagements": fu["engagements"], "truth_runs": len(per),
            "worst_pct": float(pct.max()), "median_pct": float(np.median(pct)),
            "static_worst_pct": float(np.max(static)),
            "static_median_pct": float(np.median(static)),
            "open_rms": fu["clutch_open_rms_between"],
            "before_rms": fu["clutch_open_rms_before_contact"],
            "kiss_err_um": 1e6 * (fu["kiss_point_m"] - fu["kiss_point_true_m"]),
            "mu_err_max": max(abs(p["mu_hat_mean"] - p["mu_true_mean"]) for p in per),
            "hold_fraction": float(np.mean(hold > 0)),
            # SECA_MODEL.md §9 over the engaged windows of every engagement
            "coverage_2sigma": fu["coverage_2sigma"], "sigma_mean": fu["sigma_engaged_mean"],
            "abs_err_mean": fu["clutch_abs_error_engaged_mean"],
            "tc_engaged_mean": float(np.mean(run.clutch_torque[_engaged(run)]))}


def _engaged(run) -> np.ndarray:
    """Every engagement's engaged window (true Tc ≥ 90 % of that run's peak)."""
    fn = run.normal_force
    on = np.zeros(len(fn), bool)
    starts = np.flatnonzero(np.diff(np.r_[0, (fn > 0).astype(int)]) == 1)
    stops = np.flatnonzero(np.diff(np.r_[(fn > 0).astype(int), 0]) == -1) + 1
    for a, b in zip(starts, stops, strict=True):
        tc = run.clutch_torque[a:b]
        on[a:b] = tc >= 0.9 * tc.max()
    return on


def schedule_figures(sc) -> dict:
    holds = [t.hold for t in sc.timings]
    opens = [t.dwell for t in sc.timings]
    prof = sc.profile()
    dmu = []
    for i in range(sc.cycles):
        e, h = prof.segments[3 * i + 1][1], prof.segments[3 * i + 2][0]
        mus = [sc.plant_condition(x)[0] for x in np.linspace(e, h - 1e-9, 50)]
        dmu.append(max(mus) - min(mus))
    t = np.arange(0.0, sc.duration, 0.1)
    mu = np.array([sc.plant_condition(x)[0] for x in t])
    return {"duration_s": sc.duration, "samples": sc.n_samples, "cycles": sc.cycles,
            "hold_min": min(holds), "hold_max": max(holds),
            "holds_60s": sum(h >= 60.0 for h in holds), "open_min": min(opens),
            "open_max": max(opens), "mu_start": mu[0], "mu_min": mu.min(), "mu_end": mu[-1],
            "dmu_hold_max": max(dmu), "kiss_drift_um": 1e6 * (sc.plant_condition(t[-1])[1]
                                                             - sc.plant_condition(0.0)[1])}


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cycles", type=int, default=None,
                    help="a shorter run of the same generator (default: endurance itself)")
    args = ap.parse_args()
    p = load_params()
    if args.cycles is None:
        sc = get_scenario("endurance", p)
    else:
        nominal = p.with_group("scenario", **dict(ENDURANCE, cycles=args.cycles))
        sc = described("endurance_short", "", nominal.with_group("plant", mu=ENDURANCE_MU_COLD),
                       nominal)
    s = schedule_figures(sc)
    print(f"schedule: {s['duration_s']:.0f} s ({s['samples']} samples), {s['cycles']} cycles; "
          f"holds {s['hold_min']:.2f}-{s['hold_max']:.1f} s ({s['holds_60s']} of >= 60 s), "
          f"open {s['open_min']:.2f}-{s['open_max']:.2f} s; plant mu {s['mu_start']:.3f} -> "
          f"{s['mu_min']:.3f} -> {s['mu_end']:.3f}, largest change within a hold "
          f"{s['dmu_hold_max']:.4f}; kiss point {s['kiss_drift_um']:+.1f} um")
    t0 = time.perf_counter()
    run = run_scenario(sc)
    t1 = time.perf_counter()
    est = EstimatorBank(sc.nominal_params).run_batch(run.stamps_ns, run.theta_m, run.omega_m,
                                                     run.u_volts)
    t2 = time.perf_counter()
    f = endurance_figures(sc, run, est)
    ok = (f["worst_pct"] <= 3.0 and f["median_pct"] <= 2.0 and f["open_rms"] <= 0.5
          and abs(f["kiss_err_um"]) <= 20.0)
    print(f"simulation {t1 - t0:.0f} s, estimation {t2 - t1:.1f} s; peak RSS "
          f"{resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MB")
    print(f"engagements: gate {f['engagements']}, truth {f['truth_runs']}; in hold "
          f"{100 * f['hold_fraction']:.0f} % of the samples")
    print(f"engaged-window RMS, % of each engagement's peak: fused worst "
          f"{f['worst_pct']:.2f} %, median {f['median_pct']:.2f} % (static map (12): worst "
          f"{f['static_worst_pct']:.1f} %, median {f['static_median_pct']:.1f} %)")
    print(f"|Tc-hat| open between engagements {f['open_rms']:.3f} N m RMS, before the first "
          f"{f['before_rms']:.3f}; kiss point at the end {f['kiss_err_um']:+.1f} um; "
          f"worst engagement's mu-hat mean - mu {f['mu_err_max']:.4f}")
    print("targets (worst <= 3 %, median <= 2 %, open <= 0.5 N m, kiss <= 20 um):",
          "MET" if ok else "NOT MET")
    ref = f["tc_engaged_mean"]
    print(f"sigma (pack as configured): mean sigma {f['sigma_mean']:.2f} N m "
          f"({100 * f['sigma_mean'] / ref:.2f} % of the mean engaged Tc) against the mean "
          f"|error| {f['abs_err_mean']:.2f} N m ({100 * f['abs_err_mean'] / ref:.2f} %); "
          f"+-2 sigma covers {100 * f['coverage_2sigma']:.1f} % of the engaged samples")
    for label, factor in (("5 % soft", 0.95), ("5 % stiff", 1.05)):
        cfg = sc.nominal_params.with_group("plant", kp=sc.nominal_params.plant.kp / factor)
        e = EstimatorBank(cfg).run_batch(run.stamps_ns, run.theta_m, run.omega_m,
                                         run.u_volts)
        g = endurance_figures(dataclasses.replace(sc, nominal_params=cfg), run, e)
        print(f"sigma (plant pack {label}): mean sigma {100 * g['sigma_mean'] / ref:.2f} % "
              f"against the mean |error| {100 * g['abs_err_mean'] / ref:.2f} %; covers "
              f"{100 * g['coverage_2sigma']:.1f} %; worst engagement {g['worst_pct']:.2f} %")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
