"""The fused clutch-torque estimator (SECA_MODEL.md §7) against the plant's truth.

The bounds are the issue's targets, not figures of our own runs: engaged T̂c RMS ≤ 4 %
of the (peak) true Tc, |T̂c| RMS ≤ 0.5 N·m before contact and ≤ 1 N·m while open between
engagements, μ̂ within ±0.01, the kiss point within ±0.02 mm after the first engagement.
"""

from __future__ import annotations

import numpy as np
import pytest

from seca_ros.estimation.bank import EstimatorBank
from seca_ros.estimation.kiss_state import KissStateError, load_kiss_state, save_kiss_state
from seca_ros.params import load_params
from seca_ros.report.fusion_metrics import fused_fields
from seca_ros.report.metrics import EstimateSeries, ReportMeta, compute_metrics
from seca_ros.scenario.rig import run_scenario
from seca_ros.scenario.scenarios import SHORT_NAMES, get_scenario

KISS_TOL = 2.0e-5       # m
MU_TOL = 0.01
ENGAGED_PCT = 4.0


def _metrics(scenario, run, est):
    series = EstimateSeries(run.t, run.theta_m, run.omega_m, run.u_volts, est.rise_load,
                            est.pi_load, est.rise_clutch, est.pi_clutch, run.tau_load,
                            run.clutch_torque, run.normal_force,
                            **fused_fields(est, scenario.nominal_params, run.clutch_torque,
                                           run.normal_force, run.kiss_point))
    return compute_metrics(series, ReportMeta(scenario.name, scenario.t_contact,
                                              scenario.t_engaged))


@pytest.fixture(scope="module")
def runs(scenario_runs):
    out = {}
    for name, (sc, run) in scenario_runs.items():
        bank = EstimatorBank(sc.nominal_params)
        est = bank.run_batch(run.stamps_ns, run.theta_m, run.omega_m, run.u_volts)
        out[name] = (sc, run, est, bank)
    return out


@pytest.mark.parametrize("name", [n for n in SHORT_NAMES if n != "cycles"])
def test_single_engagement_targets(runs, name):
    sc, run, est, bank = runs[name]
    m = _metrics(sc, run, est)
    fu, tc = m["fusion"], m["estimators"]["fused"]["clutch_torque"]
    final_tc = run.clutch_torque[-1]
    assert tc["engaged"]["rms"] <= ENGAGED_PCT / 100 * final_tc, (name, tc["engaged"])
    assert fu["clutch_open_rms_before_contact"] <= 0.5
    assert abs(fu["mu_hat_engaged_mean"] - sc.true_params.plant.mu) <= MU_TOL
    assert abs(fu["kiss_point_m"] - sc.true_params.plant.x_kiss) <= KISS_TOL
    assert fu["engagements"] == 1 and len(fu["per_engagement"]) == 1
    # the gate opens after the true contact (on the load's rise), within 50 ms
    assert 0.0 < fu["per_engagement"][0]["gate_delay_s"] < 0.05
    # and the fused map beats the static map (12) wherever μ or the kiss point is off
    static = m["estimators"]["rise"]["clutch_torque"]["engaged"]["rms"]
    assert tc["engaged"]["rms"] < static


def test_cycles_every_engagement(runs):
    sc, run, est, bank = runs["cycles"]
    m = _metrics(sc, run, est)
    fu = m["fusion"]
    assert sc.cycles >= 8 and fu["engagements"] == sc.cycles
    per = fu["per_engagement"]
    assert len(per) == sc.cycles
    mus = [p["mu_true_mean"] for p in per]
    assert mus[0] > 0.31 and mus[-1] < 0.26                      # heat: μ fades
    assert per[-1]["kiss_true_m"] - per[0]["kiss_true_m"] >= 5.0e-5   # wear
    for p in per:
        assert p["fused_clutch_engaged_rms"] <= ENGAGED_PCT / 100 * p["tc_peak_true"], p
        assert abs(p["mu_hat_mean"] - p["mu_true_mean"]) <= MU_TOL, p
        assert abs(p["kiss_hat_m"] - p["kiss_true_m"]) <= KISS_TOL, p
    assert fu["clutch_open_rms_before_contact"] <= 0.5
    assert fu["clutch_open_rms_between"] <= 1.0
    # the static map with μ0 = 0.30 is tens of percent off once the clutch is hot
    static = np.array(est.rise_clutch) - run.clutch_torque
    last = per[-1]
    i0 = int(round(last["t_contact_s"] / sc.sample_period))
    seg = slice(i0, None)
    eng = run.clutch_torque[seg] >= 0.9 * last["tc_peak_true"]
    assert np.sqrt(np.mean(static[seg][eng] ** 2)) > 0.2 * last["tc_peak_true"]


def test_live_updates_equal_batch_bit_for_bit(runs):
    sc, run, est, _ = runs["cycles"]
    bank = EstimatorBank(sc.nominal_params)
    keys = ("fused_load", "fused_clutch", "fused_normal_force", "mu_hat")
    live = {k: np.empty(len(run.t)) for k in keys}
    kiss = np.empty(len(run.t))
    for k in range(len(run.t)):
        e = bank.update(int(run.stamps_ns[k]), run.theta_m[k], run.omega_m[k], run.u_volts[k])
        for key in keys:
            live[key][k] = getattr(e, key)
        kiss[k] = e.kiss_point
    for key in keys:
        np.testing.assert_array_equal(live[key], getattr(est, key))
    np.testing.assert_array_equal(kiss, est.kiss_hat)


def test_fusion_leaves_the_paper_observers_alone(runs):
    sc, run, est, _ = runs["kiss_late"]
    other = sc.nominal_params.with_group("fusion", gate_sigma=20.0, fit_travel=2.0e-4)
    est2 = EstimatorBank(other).run_batch(run.stamps_ns, run.theta_m, run.omega_m, run.u_volts)
    for key in ("rise_load", "pi_load", "rise_clutch", "pi_clutch"):
        np.testing.assert_array_equal(getattr(est2, key), getattr(est, key))
    assert not np.array_equal(est2.fused_clutch, est.fused_clutch)


def test_one_bad_engagement_cannot_move_the_kiss_point(runs):
    """An input gap at the third contact (the observers restart in contact) and a
    spurious fit: the learned kiss point stays within tolerance for every engagement."""
    sc, run, _, _ = runs["cycles"]
    fn = run.normal_force
    starts = np.flatnonzero(np.diff((fn > 0).astype(int)) == 1) + 1
    gap = slice(starts[2] - 5, starts[2] + 80)          # 85 ms lost around contact
    keep = np.ones(len(run.t), bool)
    keep[gap] = False
    bank = EstimatorBank(sc.nominal_params)
    est = bank.run_batch(run.stamps_ns[keep], run.theta_m[keep], run.omega_m[keep],
                         run.u_volts[keep])
    assert est.counts["resets"] == 1
    kiss_true = run.kiss_point[keep]
    t = run.t[keep]
    for i, s in enumerate(starts):
        if i == 2:
            continue
        # the estimate the engagement ends with
        end = np.flatnonzero((t > run.t[s]) & (fn[keep] == 0))[0] - 1
        assert abs(est.kiss_hat[end] - kiss_true[end]) <= KISS_TOL, i
    ok = np.isfinite(est.fused_clutch)
    assert np.all(est.fused_clutch[ok] >= 0.0)


def test_start_from_a_learned_kiss_point(runs, tmp_path):
    sc, run, _, _ = runs["kiss_late"]
    learned = sc.true_params.plant.x_kiss
    path = tmp_path / "kiss.yaml"
    save_kiss_state(path, learned, 7, 123)
    assert load_kiss_state(path) == learned
    bank = EstimatorBank(sc.nominal_params, kiss=load_kiss_state(path))
    assert bank.kiss_point == learned and bank.kiss_learned
    est = bank.run_batch(run.stamps_ns, run.theta_m, run.omega_m, run.u_volts)
    cold = EstimatorBank(sc.nominal_params).run_batch(run.stamps_ns, run.theta_m,
                                                      run.omega_m, run.u_volts)
    slip = (run.normal_force > 0) & (run.t < sc.t_engaged)
    warm_err = np.sqrt(np.mean((est.fused_clutch - run.clutch_torque)[slip] ** 2))
    cold_err = np.sqrt(np.mean((cold.fused_clutch - run.clutch_torque)[slip] ** 2))
    assert warm_err < 0.5 * cold_err          # no 0.3 mm stale kiss point in the slip phase


@pytest.mark.parametrize("text, reason", [
    ("kiss_point_m: -0.001\n", "must be a number"),
    ("kiss_point_m: .nan\n", "must be a number"),
    ("engagements: 3\n", "no kiss_point_m"),
    ("[1, 2\n", "not YAML"),
])
def test_bad_kiss_state_is_one_line(tmp_path, text, reason):
    path = tmp_path / "kiss.yaml"
    path.write_text(text)
    with pytest.raises(KissStateError) as exc:
        load_kiss_state(path)
    assert reason in str(exc.value) and "\n" not in str(exc.value)
    with pytest.raises(KissStateError, match="cannot read"):
        load_kiss_state(tmp_path / "missing.yaml")


def test_pack_table_equal_to_kp_gives_the_same_force(runs):
    sc, run, est, _ = runs["nominal"]
    kp = sc.nominal_params.plant.kp
    table = sc.nominal_params.with_group("fusion", pack_model="table",
                                         pack_travel=[0.0, 2.0e-3],
                                         pack_force=[0.0, kp * 2.0e-3])
    est2 = EstimatorBank(table).run_batch(run.stamps_ns, run.theta_m, run.omega_m, run.u_volts)
    np.testing.assert_allclose(est2.fused_normal_force, est.fused_normal_force, rtol=1e-9,
                               atol=1e-6)


def test_pack_stiffness_error_is_the_documented_limit(runs):
    """kp 5 % off costs about 8.6 % of T̂c (SECA_MODEL.md §7): the estimator is only as
    good as the pack characteristic, and the test pins that honestly."""
    sc, run, _, _ = runs["nominal"]
    off = sc.nominal_params.with_group("plant", kp=sc.nominal_params.plant.kp * 1.05)
    est = EstimatorBank(off).run_batch(run.stamps_ns, run.theta_m, run.omega_m, run.u_volts)
    eng = run.t >= sc.t_engaged
    rel = np.mean((est.fused_clutch - run.clutch_torque)[eng]) / run.clutch_torque[-1]
    assert 0.05 < rel < 0.12


@pytest.mark.parametrize("start_s", [0.9, 1.2])
def test_a_run_that_starts_inside_an_engagement(runs, start_s):
    """An observer started (or a bag cut) while the clutch slips: the gate opens on
    position once the restarted observer has converged; T̂c is right from then on."""
    sc, run, _, _ = runs["nominal"]
    k = run.t >= start_s
    bank = EstimatorBank(sc.nominal_params)
    est = bank.run_batch(run.stamps_ns[k], run.theta_m[k], run.omega_m[k], run.u_volts[k])
    eng = run.t[k] >= sc.t_engaged
    err = (est.fused_clutch - run.clutch_torque[k])[eng]
    assert np.sqrt(np.mean(err ** 2)) <= ENGAGED_PCT / 100 * run.clutch_torque[-1]
    assert bank.engagements == 1


@pytest.mark.parametrize("gap_at_s", [1.0, 1.8])
def test_a_gap_in_slip_or_hold_keeps_the_engagement(runs, gap_at_s):
    """100 ms of lost samples while slipping or holding: the observers restart, the
    engagement goes on (one engagement, T̂c back within the target after the restart)."""
    sc, run, _, _ = runs["nominal"]
    keep = ~((run.t >= gap_at_s) & (run.t < gap_at_s + 0.1))
    bank = EstimatorBank(sc.nominal_params)
    est = bank.run_batch(run.stamps_ns[keep], run.theta_m[keep], run.omega_m[keep],
                         run.u_volts[keep])
    assert est.counts["resets"] == 1 and bank.engagements == 1
    t = run.t[keep]
    after = t >= max(sc.t_engaged, gap_at_s + 0.1 + 0.15)    # the restart's warm-up done
    err = (est.fused_clutch - run.clutch_torque[keep])[after]
    assert np.sqrt(np.mean(err ** 2)) <= ENGAGED_PCT / 100 * run.clutch_torque[-1]


def test_a_slow_creeping_engagement(runs):
    """Contact at 1 s, engaged at 6 s: the plate creeps at a third of nominal speed
    (below the plate's Stribeck speed): the gate still opens, the kiss point is learned."""
    params = load_params().with_group("scenario", t_contact=1.0, t_engaged=6.0, duration=7.0)
    sc = get_scenario("nominal", params)
    run = run_scenario(sc)
    bank = EstimatorBank(sc.nominal_params)
    est = bank.run_batch(run.stamps_ns, run.theta_m, run.omega_m, run.u_volts)
    m = _metrics(sc, run, est)
    assert m["fusion"]["engagements"] == 1
    assert abs(m["fusion"]["kiss_point_m"] - sc.true_params.plant.x_kiss) <= KISS_TOL
    assert m["estimators"]["fused"]["clutch_torque"]["engaged"]["rms"] <= (
        ENGAGED_PCT / 100 * run.clutch_torque[-1])
