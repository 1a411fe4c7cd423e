"""Holds and long runs (issue 18, SECA_MODEL.md §8) against the plant's truth.

Bounds are the issue's targets: over a hold, the fused T̂c RMS ≤ 2 % of the final true Tc,
over its last 5 s ≤ 2 %, and no drift (last 5 s ≤ first second + 1 %); ticking encoder
counts at standstill do not move it; the scenario parameters describe long runs and their
defaults leave today's runs as they were.
"""

from __future__ import annotations

import numpy as np
import pytest

from seca_ros.estimation.bank import EstimatorBank
from seca_ros.params import ParamError, load_params
from seca_ros.scenario.rig import run_scenario
from seca_ros.scenario.scenarios import (
    ENDURANCE,
    ENDURANCE_MU_COLD,
    described,
    get_scenario,
)
from seca_ros.scenario.schedule import cycle_windows

HOLD_S = 40.0


@pytest.fixture(scope="module")
def long_hold():
    sc = get_scenario("nominal", load_params().with_group("scenario", duration=HOLD_S))
    run = run_scenario(sc)
    est = EstimatorBank(sc.nominal_params).run_batch(run.stamps_ns, run.theta_m, run.omega_m,
                                                     run.u_volts)
    return sc, run, est


def _pct(err, final):
    return float(np.sqrt(np.mean(err ** 2))) / final * 100.0


def test_fused_clutch_torque_does_not_drift_in_a_long_hold(long_hold):
    sc, run, est = long_hold
    h = run.t >= sc.t_engaged
    t, err = run.t[h], (est.fused_clutch - run.clutch_torque)[h]
    final = run.clutch_torque[-1]
    whole, first = _pct(err, final), _pct(err[t < t[0] + 1.0], final)
    last5 = _pct(err[t >= t[-1] - 5.0], final)
    assert whole <= 2.0 and last5 <= 2.0 and last5 <= first + 1.0, (whole, first, last5)
    # the encoder ticks at standstill (the position loop's limit cycle) ...
    ticks = np.count_nonzero(np.diff(run.encoder_count[h]))
    assert ticks > 100 * (HOLD_S / 10)
    # ... and the estimate does not jump with them: one count is 0.03 N m of T̂c (§8)
    late = (t >= sc.t_engaged + 1.0)
    assert np.max(np.abs(np.diff(est.fused_clutch[h][late]))) < 0.005 * final
    # the static map (12) drifts over the same hold: the hold mode is what keeps T̂c
    assert _pct((est.rise_clutch - run.clutch_torque)[h][late], final) > last5
    # μ̂ is the last slip's, the published fused load the one position implies
    assert np.all(est.hold[h][late] == 1.0)
    assert abs(np.nanmean(est.mu_hat[h][late]) - sc.true_params.plant.mu) <= 0.005
    assert abs(np.mean(est.fused_load[h][late] - run.tau_load[h][late])) <= 0.01


def test_hold_leaves_the_paper_observers_alone(long_hold):
    sc, run, est = long_hold
    live = EstimatorBank(sc.nominal_params)
    k = slice(0, 5000)
    for i in range(5000):
        e = live.update(int(run.stamps_ns[i]), run.theta_m[i], run.omega_m[i], run.u_volts[i])
    assert e.hold and est.hold[4999] == 1.0
    assert e.fused_clutch == est.fused_clutch[4999] and e.fused_load == est.fused_load[4999]
    other = EstimatorBank(sc.nominal_params.with_group("fusion", gate_sigma=20.0))
    est2 = other.run_batch(run.stamps_ns[k], run.theta_m[k], run.omega_m[k], run.u_volts[k])
    for key in ("rise_load", "pi_load", "rise_clutch", "pi_clutch"):
        np.testing.assert_array_equal(getattr(est2, key), getattr(est, key)[k])


def test_scenario_defaults_keep_todays_runs():
    p = load_params()
    for name in ("nominal", "mu_low", "slow"):
        sc = get_scenario(name, p)
        assert sc.cycles == 1 and sc.condition is None
    c = get_scenario("cycles", p)
    assert c.cycles == 8 and abs(c.duration - 26.6) < 1e-9


def test_long_run_parameters_are_checked():
    p = load_params()
    with pytest.raises(ParamError, match="scenario.mu_hot"):
        p.with_group("scenario", mu_hot=0.1)
    with pytest.raises(ParamError, match="scenario.cycles"):
        p.with_group("scenario", cycles=5000, hold_s=2000.0)
    with pytest.raises(ParamError, match="scenario.mu_drift"):
        p.with_group("scenario", mu_drift=0.2)


def test_endurance_schedule_is_what_the_issue_asks():
    sc = get_scenario("endurance", load_params())
    assert sc.duration >= 1800.0 and sc.cycles >= 150
    holds = [t.hold for t in sc.timings]
    opens = [t.dwell for t in sc.timings]
    assert min(holds) >= 1.0 and max(holds) > 60.0 and sum(h >= 60.0 for h in holds) >= 3
    assert min(opens) >= 0.5 - 1e-12 and max(opens) <= 10.0 + 1e-12
    prof = sc.profile()
    mu = np.array([sc.plant_condition(t)[0] for t in np.arange(0.0, sc.duration, 1.0)])
    assert mu[0] == pytest.approx(0.35) and mu.min() < 0.245 and mu[-1] > 0.34
    for i in range(sc.cycles):        # within any hold μ moves by at most 0.005
        e, h = prof.segments[3 * i + 1][1], prof.segments[3 * i + 2][0]
        assert abs(sc.plant_condition(h - 1e-6)[0] - sc.plant_condition(e)[0]) <= 0.005
    kiss0, kiss1 = sc.plant_condition(0.0)[1], sc.plant_condition(sc.duration)[1]
    assert kiss1 - kiss0 == pytest.approx(1.0e-4)
    # seeded: the same plan every time
    assert get_scenario("endurance", load_params()).timings == sc.timings


def test_endurance_slice_against_truth():
    """The same generator, 8 cycles (about 70 s): every engagement within the targets."""
    p = load_params()
    nominal = p.with_group("scenario", **dict(ENDURANCE, cycles=8, kiss_drift=2.0e-5))
    sc = described("endurance_slice", "", nominal.with_group("plant", mu=ENDURANCE_MU_COLD),
                   nominal)
    run = run_scenario(sc)
    assert run.mu[0] == pytest.approx(0.35) and run.mu.min() < 0.35
    bank = EstimatorBank(sc.nominal_params)
    est = bank.run_batch(run.stamps_ns, run.theta_m, run.omega_m, run.u_volts)
    assert bank.engagements == 8
    fn = run.normal_force
    starts = np.flatnonzero(np.diff(np.r_[0, (fn > 0).astype(int)]) == 1)
    stops = np.flatnonzero(np.diff(np.r_[(fn > 0).astype(int), 0]) == -1) + 1
    assert len(starts) == 8
    pct = []
    for a, b in zip(starts, stops, strict=True):
        tc = run.clutch_torque[a:b]
        eng = tc >= 0.9 * tc.max()
        pct.append(_pct((est.fused_clutch[a:b] - tc)[eng], tc.max()))
    assert max(pct) <= 3.0 and float(np.median(pct)) <= 2.0, pct
    open_ = (fn == 0) & (np.arange(len(fn)) >= starts[0])
    assert np.sqrt(np.mean(est.fused_clutch[open_] ** 2)) <= 0.5
    assert abs(est.kiss_hat[-1] - run.kiss_point[-1]) <= 2.0e-5


def test_long_open_dwells_do_not_open_the_gate_early():
    """After open dwells of 6-10 s (τ̂L wanders at rest inside the motor's static band,
    §8, by more than the gate's threshold) the gate opens after the disks touch, once per
    engagement, and every touch-point fit is accepted."""
    p = load_params()
    nominal = p.with_group("scenario", **dict(ENDURANCE, cycles=5, open_s=6.0,
                                              hold_max_s=3.0, kiss_drift=2.0e-5))
    sc = described("long_dwells", "", nominal.with_group("plant", mu=0.30), nominal)
    run = run_scenario(sc)
    bank = EstimatorBank(sc.nominal_params)
    est = bank.run_batch(run.stamps_ns, run.theta_m, run.omega_m, run.u_volts)
    fn = run.normal_force
    contacts = np.flatnonzero(np.diff(np.r_[0, (fn > 0).astype(int)]) == 1)
    opens = np.flatnonzero(np.diff(np.r_[0, (est.gate > 0).astype(int)]) == 1)
    assert len(contacts) == 5 and len(opens) == 5 and bank.kiss_fits == (5, 0)
    late = (opens - contacts) * sc.sample_period
    assert np.all(late > 0.0) and np.all(late <= 0.05), late
    # the mechanism is there: at the end of some dwell τ̂L is off by more than the
    # threshold the gate opens at (a few mN m)
    starts = [round(w[0] / sc.sample_period) for w in cycle_windows(sc.profile())[1:]]
    drift = [abs(float(np.mean((est.fused_load - run.tau_load)[k - 100:k]))) for k in starts]
    assert max(drift) > 0.01, drift
    assert abs(est.kiss_hat[-1] - run.kiss_point[-1]) <= 2.0e-5


def test_hold_keeps_the_mu_of_the_slips_end():
    """A slip that heats the clutch (μ falls by 0.01-0.03 within one slip): the hold
    keeps the μ it had as it locked, not the slip's mean."""
    p = load_params()
    nominal = p.with_group("scenario", **dict(ENDURANCE, cycles=4, heat_per_engagement=0.3,
                                              hold_max_s=3.0, kiss_drift=0.0))
    sc = described("hot_slips", "", nominal.with_group("plant", mu=ENDURANCE_MU_COLD),
                   nominal)
    run = run_scenario(sc)
    est = EstimatorBank(sc.nominal_params).run_batch(run.stamps_ns, run.theta_m,
                                                     run.omega_m, run.u_volts)
    fn = run.normal_force
    starts = np.flatnonzero(np.diff(np.r_[0, (fn > 0).astype(int)]) == 1)
    stops = np.flatnonzero(np.diff(np.r_[(fn > 0).astype(int), 0]) == -1) + 1
    fall, off = [], []
    for a, b in zip(starts, stops, strict=True):
        h = a + int(np.flatnonzero(est.hold[a:b] > 0)[0])
        fall.append(run.mu[a] - run.mu[h])
        off.append(abs(est.mu_hat[h] - run.mu[h]))
    assert max(fall) > 0.01, fall               # the slips do heat the clutch
    # within 2 % of μ, the hold's target (the slip's mean was 0.009-0.013 off here)
    assert max(off) <= 0.02 * float(run.mu.min()), (fall, off)
