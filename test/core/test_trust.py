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
from seca_ros.estimation.fusion import (
    FUSED_STATE,
    U_FN,
    U_GATE,
    U_HOLD,
    U_KISS,
    U_MU,
    U_SIZE,
    pack_fusion,
)
from seca_ros.estimation.records import new_record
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


def _unit(params, state=None):
    """The σ kernel's inputs for one engaged sample (pack, link terms off)."""
    pl = params.plant
    fg, px, pf = pack_fusion(params.with_group("fusion", pack_tolerance=0.0,
                                               link_tolerance=0.0))
    g = U.pack_uncertainty(params.with_group("fusion", pack_tolerance=0.0,
                                             link_tolerance=0.0), fg)
    st_fu = new_record(FUSED_STATE)
    st_fu["kiss_sd"], st_fu["omega_a"] = 0.0, 1.0        # plate sliding: no fsa
    for k, v in (state or {}).items():
        st_fu[k] = v
    fu_out = np.zeros(U_SIZE)
    fu_out[U_GATE], fu_out[U_FN], fu_out[U_KISS] = 1.0, 6000.0, pl.x_kiss
    tau = 0.5
    theta = pl.Ng * ((pl.x_kiss + 6000.0 / pl.kp) / pl.beta + pl.Ng * tau / pl.ka)
    return g, px, pf, st_fu, fu_out, theta, tau


def test_static_band_at_standstill_outside_a_hold():
    """§8: at standstill (the fusion's own detector) τL is known only within ±fsm, which
    costs Ng (1 + β² kp/ka) fsm/√3 of σ(T̂c) where T̂c is the slip formula's."""
    params = load_params()
    pl = params.plant
    g, px, pf, st_fu, fu_out, theta, tau = _unit(params)
    out = np.zeros(U.V_SIZE)
    U.sigma_step(g, px, pf, st_fu, fu_out, theta, tau, out)
    moving = out[U.V_TC]
    floor = g["floor"]
    assert moving == pytest.approx(pl.Ng * (1.0 + pl.beta**2 * pl.kp / pl.ka) * floor,
                                   rel=1e-12)
    st_fu["n_still"] = g["n_hold"]
    U.sigma_step(g, px, pf, st_fu, fu_out, theta, tau, out)
    band = pl.Ng * (1.0 + pl.beta**2 * pl.kp / pl.ka) * pl.fsm / math.sqrt(3.0)
    assert out[U.V_TC] == pytest.approx(math.hypot(band, moving), rel=1e-12)
    assert band == pytest.approx(570.0 * pl.fsm / math.sqrt(3.0), rel=0.02)   # §8's 570


def test_hold_band_is_the_hold_modes():
    """In a hold (the fusion's hold flag) T̂c = μ̂ Rc F̂n from position: τ̂L's noise and
    static band do not enter; the plate's static friction enters only through the link's
    twist (§8: ±0.7 % of Tc), μ̂ through its least-squares spread over the slip."""
    params = load_params()
    pl = params.plant
    mu = 0.3
    g, px, pf, st_fu, fu_out, theta, tau = _unit(params, {"n_still": 1e6, "var": 1e-2})
    fu_out[U_HOLD], fu_out[U_MU] = 1.0, mu
    out = np.zeros(U.V_SIZE)
    U.sigma_step(g, px, pf, st_fu, fu_out, theta, tau, out)
    c = pl.beta * pl.xi(mu) / pl.ka
    dfn = pl.kp * pl.beta / (pl.ka * (1.0 + pl.kp * c)) * pl.fsa / math.sqrt(3.0)
    assert out[U.V_TC] == pytest.approx(mu * pl.Rc * dfn, rel=1e-12)
    assert out[U.V_FN] == pytest.approx(dfn, rel=1e-12)
    tc = mu * pl.Rc * 6000.0
    assert 0.002 < math.sqrt(3.0) * out[U.V_TC] / tc < 0.01      # ±fsa: under 1 % of Tc
    # μ̂ of a slip whose T̂c scatters by 2 N m about μ Rc F̂n: that spread, first order
    rng = np.random.default_rng(19)
    f = np.linspace(2000.0, 6000.0, 400)
    t = mu * pl.Rc * f + rng.normal(0.0, 2.0, len(f))
    st_fu["mu_n"], st_fu["mu_sff"] = len(f), float(f @ f)
    st_fu["mu_stf"], st_fu["mu_stt"] = float(t @ f), float(t @ t)
    sd = U.mu_spread(st_fu, pl.Rc)
    res = t - (t @ f) / (f @ f) * f
    assert sd == pytest.approx(math.sqrt(res @ res / (len(f) - 1) / (f @ f)) / pl.Rc,
                               rel=1e-9)
    U.sigma_step(g, px, pf, st_fu, fu_out, theta, tau, out)
    dtc_dmu = pl.Rc * 6000.0 * (1.0 + mu * pl.kp * pl.beta * pl.Rc / (pl.ka * (1 + pl.kp * c)))
    assert out[U.V_TC] == pytest.approx(math.hypot(mu * pl.Rc * dfn, dtc_dmu * sd), rel=1e-9)
