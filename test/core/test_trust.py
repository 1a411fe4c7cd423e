"""σ(T̂c), σ(F̂n) of the fused estimator (SECA_MODEL.md §9) against the plant's truth.

Targets of issue 19 with the default tolerances: the ±2σ band covers the true Tc on at
least 90 % of the engaged samples of every named scenario, with the configured pack as
the plant's, 5 % stiffer than the plant's ("plant soft") or 5 % softer ("plant stiff").
The band's width is pinned by its derivation: at least the pack term 2 β ρ F̂n, and for
the default tolerances below the observer's WARN fraction (0.20 of T̂c) on nominal.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from seca_ros.estimation import uncertainty as U
from seca_ros.estimation.bank import EstimatorBank
from seca_ros.estimation.fusion import FUSED_STATE, U_FN, U_GATE, U_KISS
from seca_ros.estimation.observers import new_record
from seca_ros.params import load_params
from seca_ros.report.fusion_metrics import fused_fields
from seca_ros.report.metrics import EstimateSeries, ReportMeta, compute_metrics
from seca_ros.scenario.scenarios import SHORT_NAMES

PACKS = {"as_configured": 1.0, "plant_soft": 0.95, "plant_stiff": 1.05}
COVERAGE = 0.90


def _metrics(sc, run, est, params):
    series = EstimateSeries(run.t, run.theta_m, run.omega_m, run.u_volts, est.rise_load,
                            est.pi_load, est.rise_clutch, est.pi_clutch, run.tau_load,
                            run.clutch_torque, run.normal_force,
                            **fused_fields(est, params, run.clutch_torque, run.normal_force,
                                           run.kiss_point))
    return compute_metrics(series, ReportMeta(sc.name, sc.t_contact, sc.t_engaged))


def configured(sc, plant_factor: float):
    """The estimator's parameters when the plant's pack is ``plant_factor`` × configured."""
    nom = sc.nominal_params
    return nom.with_group("plant", kp=nom.plant.kp / plant_factor)


@pytest.mark.parametrize("pack", list(PACKS))
@pytest.mark.parametrize("name", SHORT_NAMES)
def test_two_sigma_band_covers_the_truth(scenario_runs, name, pack):
    sc, run = scenario_runs[name]
    params = configured(sc, PACKS[pack])
    est = EstimatorBank(params).run_batch(run.stamps_ns, run.theta_m, run.omega_m,
                                          run.u_volts)
    fu = _metrics(sc, run, est, params)["fusion"]
    assert fu["coverage_2sigma"] >= COVERAGE, (name, pack, fu["coverage_2sigma"])
    # the band is the derivation's, not an arbitrary width: at least the pack term
    # β ρ F̂n, and a mean σ of the size of the actual error when the pack is off
    pl, rho = params.plant, params.fusion.pack_tolerance
    closed = est.fused_normal_force > 0.0
    assert np.all(est.fused_clutch_sigma[closed] >= pl.beta * rho
                  * est.fused_normal_force[closed] * (1 - 1e-12))
    if pack != "as_configured":
        # σ is the root sum of squares of independent terms: where another bias has the
        # opposite sign of the pack's (the 1024-count encoder's kiss point, +16 µm), the
        # actual error is smaller than the band; twice it means a band too wide
        ratio = fu["sigma_engaged_mean"] / fu["clutch_abs_error_engaged_mean"]
        assert 0.7 < ratio < 2.0, (name, pack, ratio)


def test_band_zero_while_open_and_below_the_warn_fraction(scenario_runs):
    sc, run = scenario_runs["nominal"]
    est = EstimatorBank(sc.nominal_params).run_batch(run.stamps_ns, run.theta_m,
                                                     run.omega_m, run.u_volts)
    assert np.all(est.fused_clutch_sigma[est.gate == 0.0] == 0.0)
    assert np.all(est.fused_normal_force_sigma[est.gate == 0.0] == 0.0)
    eng = run.t >= sc.t_engaged
    frac = 2.0 * est.fused_clutch_sigma[eng] / est.fused_clutch[eng]
    # the pack term alone is 2 ρ β F̂n / T̂c = 17 %; everything else adds little
    assert 0.17 < float(np.mean(frac)) < 0.20
    # σ(F̂n) at least the pack's own ρ F̂n
    assert np.all(est.fused_normal_force_sigma[eng] >= 0.05 * est.fused_normal_force[eng]
                  * (1 - 1e-12))


def test_sigma_live_equals_batch_bit_for_bit(scenario_runs):
    sc, run = scenario_runs["cycles"]
    est = EstimatorBank(sc.nominal_params).run_batch(run.stamps_ns, run.theta_m,
                                                     run.omega_m, run.u_volts)
    bank = EstimatorBank(sc.nominal_params)
    live = np.empty((2, len(run.t)))
    for k in range(len(run.t)):
        e = bank.update(int(run.stamps_ns[k]), run.theta_m[k], run.omega_m[k], run.u_volts[k])
        live[0, k], live[1, k] = e.fused_clutch_sigma, e.fused_normal_force_sigma
    np.testing.assert_array_equal(live[0], est.fused_clutch_sigma)
    np.testing.assert_array_equal(live[1], est.fused_normal_force_sigma)


def test_pack_tolerance_scales_the_pack_term(scenario_runs):
    """With every other term zero σ(T̂c) is exactly β ρ F̂n: the first-order pack term."""
    sc, run = scenario_runs["nominal"]
    p = sc.nominal_params.with_group("fusion", pack_tolerance=0.1, link_tolerance=0.0)
    est = EstimatorBank(p).run_batch(run.stamps_ns, run.theta_m, run.omega_m, run.u_volts)
    eng = run.t >= sc.t_engaged
    pack = p.plant.beta * 0.1 * est.fused_normal_force[eng]
    rest = np.sqrt(est.fused_clutch_sigma[eng] ** 2 - pack**2)
    assert np.all(rest >= 0.0) and float(np.median(rest)) < 0.2 * float(np.median(pack))


def test_hold_band_after_a_count_reversal():
    """§8: a count reversal at standstill loses the friction memory, so τL is known only
    within ±fsm, which costs Ng (1 + β² kp/ka) fsm/√3 of σ(T̂c); motion restores it."""
    params = load_params()
    pl = params.plant
    g = U.pack_uncertainty(params.with_group("fusion", pack_tolerance=0.0,
                                             link_tolerance=0.0), 0.0)
    px = np.array([0.0, 1.0e-3])
    pf = np.array([0.0, pl.kp * 1.0e-3])
    st_fu = new_record(FUSED_STATE)
    st_fu["var"], st_fu["kiss_sd"], st_fu["omega_a"] = 0.0, 0.0, 1.0   # plate sliding: no fsa
    fu_out = np.zeros(8)
    fu_out[U_GATE], fu_out[U_FN], fu_out[U_KISS] = 1.0, 6000.0, pl.x_kiss
    tau = 0.5
    theta = pl.Ng * ((pl.x_kiss + 6000.0 / pl.kp) / pl.beta + pl.Ng * tau / pl.ka)
    count = 2.0 * math.pi / params.sensor.encoder_counts / params.sensor.sample_period
    st, out = U.initial_state(), np.zeros(U.V_SIZE)
    sigmas = []
    for x2 in (5.0 * count, count, 0.0, -count, 0.0, 0.0, 3.0 * count):
        U.sigma_step(st, g, px, pf, st_fu, fu_out, theta, x2, tau, out)
        sigmas.append(out[U.V_TC])
    band = pl.Ng * (1.0 + pl.beta**2 * pl.kp / pl.ka) * pl.fsm / math.sqrt(3.0)
    assert sigmas[:3] == [0.0, 0.0, 0.0]                 # forward motion then rest: known
    assert sigmas[3:6] == pytest.approx([band] * 3, rel=1e-12)    # the reversal
    assert sigmas[6] == 0.0                               # moving again: known again
    assert band == pytest.approx(570.0 * pl.fsm / math.sqrt(3.0), rel=0.02)   # §8's 570
