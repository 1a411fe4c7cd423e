"""Results of every named scenario, both observers, all windows of SECA_MODEL.md §6,
as the Markdown tables of docs/results.md and the nominal figure
(docs/estimates_nominal.png). `make results` runs it.

    .venv/bin/python bench/results_table.py
"""

from __future__ import annotations

import shutil
import tempfile
from pathlib import Path

import numpy as np

from seca_ros.params import load_params
from seca_ros.pipeline.simulate import simulate
from seca_ros.report.metrics import ReportMeta, ramp_lag
from seca_ros.report.report import write_report
from seca_ros.scenario.scenarios import SHORT_NAMES, get_scenario

DOCS = Path(__file__).resolve().parent.parent / "docs"
# The paper's single-engagement windows (§6) apply to these; `cycles` has §7's.
SINGLE = tuple(n for n in SHORT_NAMES if n != "cycles")


def _f(x, d=4):
    return "—" if x is None else f"{x:.{d}f}"


def memory_table(params) -> str:
    """Beyond the paper: the same runs with the friction model with memory."""
    from seca_ros.estimation.bank import EstimatorBank
    from seca_ros.scenario.rig import run_scenario

    rows = ["", "With `observer.friction_model: lugre` (friction with memory, beyond the paper; "
            "τL errors in N·m, paper model → with memory):", "",
            "| scenario | est. | free rms | slip rms | engaged mean |", "|---|---|---|---|---|"]
    for name in SINGLE:
        sc = get_scenario(name, params)
        run = run_scenario(sc)
        t = run.t
        tc = t[np.argmax(run.normal_force > 0.0)]
        te = sc.t_engaged
        res = {}
        mem = sc.nominal_params.with_group("observer", friction_model="lugre")
        for label, prm in (("paper", sc.nominal_params), ("memory", mem)):
            r = EstimatorBank(prm).run_batch(run.stamps_ns, run.theta_m, run.omega_m,
                                             run.u_volts)
            res[label] = r
        for e in ("rise", "pi"):
            cells = []
            for window in ("free", "slip", "engaged"):
                vals = []
                for label in ("paper", "memory"):
                    err = getattr(res[label], f"{e}_load") - run.tau_load
                    if window == "free":
                        v = np.sqrt(np.mean(err[t < tc] ** 2))
                    elif window == "slip":
                        v = np.sqrt(np.mean(err[(t >= tc) & (t < te)] ** 2))
                    else:
                        v = np.mean(err[t >= te])
                    vals.append(f"{v:+.4f}" if window == "engaged" else f"{v:.4f}")
                cells.append(" → ".join(vals))
            rows.append(f"| {name} | {e.upper()} | " + " | ".join(cells) + " |")
    return "\n".join(rows) + "\n"


def _fused_row(name: str, scenario, run, est, m: dict) -> str:
    fu = m["fusion"]
    per = fu["per_engagement"]
    static = m["estimators"]["rise"]["clutch_torque"]["engaged"]["rms"]
    if len(per) > 1:
        pct = max(p["fused_clutch_engaged_rms_pct"] for p in per)
        # the static map per engagement, worst one
        map_pct = 0.0
        for p in per:
            i0 = int(round(p["t_contact_s"] / scenario.sample_period))
            seg = slice(i0, None)
            tc = run.clutch_torque[seg]
            stop = int(np.argmax(tc <= 0.0)) or len(tc)
            tc = tc[:stop]
            eng = tc >= 0.9 * p["tc_peak_true"]
            err = (est.rise_clutch[seg][:stop] - tc)[eng]
            map_pct = max(map_pct, 100 * float(np.sqrt(np.mean(err ** 2))) / p["tc_peak_true"])
        mu_err = max((p["mu_hat_mean"] - p["mu_true_mean"] for p in per), key=abs)
        kiss_err = max((p["kiss_hat_m"] - p["kiss_true_m"] for p in per), key=abs)
        mu = f"{per[0]['mu_true_mean']:.2f} → {per[-1]['mu_true_mean']:.2f}"
    else:
        final = float(run.clutch_torque[-1])
        pct = 100 * m["estimators"]["fused"]["clutch_torque"]["engaged"]["rms"] / final
        map_pct = 100 * static / final
        mu_err = fu["mu_hat_engaged_mean"] - fu["mu_true"]
        kiss_err = fu["kiss_point_m"] - fu["kiss_point_true_m"]
        mu = f"{scenario.true_params.plant.mu:.2f}"
    before_map = m["estimators"]["rise"]["clutch_torque"]["free"]["rms"]
    slip = max(p["fused_clutch_slip_rms"] for p in per)
    late = max(p["gate_delay_s"] for p in per) * 1e3
    between = fu["clutch_open_rms_between"]
    return (f"| {name} | {mu} | {map_pct:.1f} % → **{pct:.2f} %** | {before_map:.2f} → "
            f"{fu['clutch_open_rms_before_contact']:.3f} | "
            f"{'—' if between is None or len(per) < 2 else f'{between:.3f}'} | {slip:.2f} | "
            f"{late:.0f} | {mu_err:+.4f} | {kiss_err * 1e6:+.1f} |")


def main() -> None:
    head = ("| scenario | est. | τL free rms | τL slip rms | τL engaged rms | τL eng. mean "
            "| ramp mean | Tc free rms | Tc slip rms | Tc engaged rms | Tc final err "
            "| settle [s] |")
    rows = [head, "|" + "---|" * 12]
    fused_rows = [
        "", "Beyond the paper: the fused clutch torque (SECA_MODEL.md §7: F̂n from position, "
        "T̂c and μ̂ from the plate balance, kiss point learned; μ and kiss point unknown to "
        "it) against the static map (12) of RISE (μ0 = 0.30, configured kiss point). "
        "Tc engaged RMS in % of the final (for `cycles`: each engagement's peak, the worst "
        "engagement) true Tc:", "",
        "| scenario | plant μ | Tc engaged: map → fused | Tc before contact: map → fused "
        "[N·m] | Tc open between [N·m] | Tc slip rms fused [N·m] | gate late [ms] "
        "| μ̂ − μ | kiss err [µm] |", "|" + "---|" * 9]
    with tempfile.TemporaryDirectory() as tmp:
        for name in SHORT_NAMES:
            scenario, run, est, series = simulate(name)
            out = Path(tmp) / name
            m = write_report(out, series, ReportMeta(name, scenario.t_contact,
                                                     scenario.t_engaged))
            fused_rows.append(_fused_row(name, scenario, run, est, m))
            if name == "cycles":
                continue
            if name == "nominal":
                DOCS.mkdir(exist_ok=True)
                shutil.copy(out / "estimates.png", DOCS / "estimates_nominal.png")
            lag = ramp_lag(series, m["contact_time_s"])
            te = scenario.t_engaged
            for e in ("rise", "pi"):
                lt = m["estimators"][e]["load_torque"]
                ct = m["estimators"][e]["clutch_torque"]
                err = getattr(series, f"{e}_load") - series.truth_load
                eng_mean = float(np.mean(err[series.t >= te]))
                tc_final = float(getattr(series, f"{e}_clutch")[-1] - series.truth_clutch[-1])
                rows.append(
                    f"| {name} | {e.upper()} | {_f(lt['free']['rms'])} | {_f(lt['slip']['rms'])} "
                    f"| {_f(lt['engaged']['rms'])} | {eng_mean:+.4f} | {lag[e]:+.4f} "
                    f"| {_f(ct['free']['rms'], 1)} | {_f(ct['slip']['rms'], 1)} "
                    f"| {_f(ct['engaged']['rms'], 1)} | {tc_final:+.1f} "
                    f"| {_f(m['estimators'][e]['settling_time_s'], 3)} |")
    p = load_params()
    sc = get_scenario("nominal", p)
    text = "\n".join(rows) + "\n"
    text += memory_table(p)
    text += "\n".join(fused_rows) + "\n"
    note = (f"\nErrors are estimate − truth: τL in N·m at the motor shaft, Tc in N·m; "
            f"ramp mean = mean τL error over [tc + 0.05 s, tc + 0.5 s]; Tc final err at the "
            f"last sample. Gains γ0 = {p.observer.gamma0:g}, K0+1 = {p.observer.rise_ks:g}, "
            f"α = {p.observer.rise_alpha:g}, K1 = {p.observer.rise_k1:g}; "
            f"{sc.n_samples} samples at {1 / sc.sample_period:g} Hz (nominal). "
            f"Generated by `make results` (bench/results_table.py).\n")
    (DOCS / "results.md").write_text(text + note)
    print(text + note)


if __name__ == "__main__":
    main()
