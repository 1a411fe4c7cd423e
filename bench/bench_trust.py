"""σ(T̂c) of the fused estimator against its actual error (SECA_MODEL.md §9, issue 19).

Every named scenario with the configured pack equal to the plant's, and with the plant's
pack 5 % softer / stiffer than configured (configured kp = plant kp / 0.95, / 1.05):
engaged RMS of T̂c, the mean σ over the engaged window against the mean |error|, and the
coverage of the ±2σ band (target ≥ 90 % everywhere). One run, printed as a table.

    .venv/bin/python bench/bench_trust.py [SCENARIO ...]
"""

from __future__ import annotations

import sys

from seca_ros.estimation.bank import EstimatorBank
from seca_ros.params import load_params
from seca_ros.report.fusion_metrics import fused_fields
from seca_ros.report.metrics import EstimateSeries, ReportMeta, compute_metrics
from seca_ros.scenario.rig import run_scenario
from seca_ros.scenario.scenarios import SHORT_NAMES, get_scenario

PACKS = (("as configured", 1.0), ("plant 5 % soft", 0.95), ("plant 5 % stiff", 1.05))


def main(names: list[str]) -> int:
    params = load_params()
    print("| scenario | pack | engaged RMS [% Tc] | mean σ [% Tc] | mean abs error [% Tc] "
          "| coverage ±2σ |")
    print("|---|---|---|---|---|---|")
    worst = 1.0
    for name in names or SHORT_NAMES:
        sc = get_scenario(name, params)
        run = run_scenario(sc)
        for label, f in PACKS:
            cfg = sc.nominal_params.with_group("plant", kp=sc.nominal_params.plant.kp / f)
            est = EstimatorBank(cfg).run_batch(run.stamps_ns, run.theta_m, run.omega_m,
                                               run.u_volts)
            series = EstimateSeries(run.t, run.theta_m, run.omega_m, run.u_volts,
                                    est.rise_load, est.pi_load, est.rise_clutch, est.pi_clutch,
                                    run.tau_load, run.clutch_torque, run.normal_force,
                                    **fused_fields(est, cfg, run.clutch_torque,
                                                   run.normal_force, run.kiss_point))
            m = compute_metrics(series, ReportMeta(sc.name, sc.t_contact, sc.t_engaged))
            fu = m["fusion"]
            # the engaged level: the peak true Tc of the (last) engagement
            ref = max(float(run.clutch_torque.max()), 1e-9)
            rms = m["estimators"]["fused"]["clutch_torque"]["engaged"]["rms"]
            worst = min(worst, fu["coverage_2sigma"])
            print(f"| {name} | {label} | {100 * rms / ref:.2f} | "
                  f"{100 * fu['sigma_engaged_mean'] / ref:.2f} | "
                  f"{100 * fu['clutch_abs_error_engaged_mean'] / ref:.2f} | "
                  f"{100 * fu['coverage_2sigma']:.1f} % |", flush=True)
    print(f"lowest coverage of the ±2σ band: {100 * worst:.1f} % (target ≥ 90 %)")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
