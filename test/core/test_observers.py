"""PI and RISE: error bounds on every named scenario, convergence on a known
disturbance, the misprint of (24), input rejection, batch == per sample."""

from __future__ import annotations

import math

import numpy as np
import pytest

from seca_ros.estimation.bank import EstimatorBank
from seca_ros.estimation.observers import PIObserver, RISEObserver, pack_model, theorem1_check
from seca_ros.params import ParamError, load_params
from seca_ros.pipeline.simulate import simulate

BOUNDS = {"free": 0.010, "slip": 0.015, "engaged_mean": 0.04}


def _errors(series, tc, te):
    t = series.t
    out = {}
    for est in ("rise", "pi"):
        e = getattr(series, f"{est}_load") - series.truth_load
        out[est] = {
            "free": float(np.sqrt(np.mean(e[t < tc] ** 2))),
            "slip": float(np.sqrt(np.mean(e[(t >= tc) & (t < te)] ** 2))),
            "engaged_mean": float(abs(np.mean(e[t >= te]))),
            "ramp_mean": float(np.mean(e[(t >= tc + 0.05) & (t <= tc + 0.5)])),
        }
    return out


@pytest.mark.parametrize("name, factor", [
    ("nominal", 1.0), ("mu_low", 1.0), ("mu_high", 1.0), ("kiss_late", 1.0), ("slow", 1.0),
    ("voltage_noise", 1.0), ("coarse_encoder", 2.0)])
def test_rise_load_error_bounds(name, factor):
    scenario, run, _, series = simulate(name)
    tc = run.t[np.argmax(run.normal_force > 0.0)]
    err = _errors(series, tc, scenario.t_engaged)["rise"]
    for key, bound in BOUNDS.items():
        assert err[key] <= factor * bound, (name, key, err[key])


def test_pi_lags_the_ramp_and_rise_does_not():
    scenario, run, _, series = simulate("nominal")
    tc = run.t[np.argmax(run.normal_force > 0.0)]
    err = _errors(series, tc, scenario.t_engaged)
    assert err["pi"]["ramp_mean"] <= err["rise"]["ramp_mean"] - 0.004
    assert abs(err["rise"]["ramp_mean"]) < 0.003


def _simplified_plant(d_of_t, n=3000, ts=1e-3, sub=50):
    """Exact samples of J̄ ẋ2 = p u − q x2 + J̄ d(t) (no friction, smooth u), fine RK4."""
    p = load_params().plant
    m = pack_model(p)
    j, pp, q = m[0], m[1], m[2]
    x2, out_x2, out_u, t_out = 0.0, [], [], []   # at rest, as x̂2(0) = 0 assumes
    h = ts / sub

    def u_of(t):
        return 2.0 + 0.5 * math.sin(3.0 * t)

    def rhs(t, x, u):
        return (pp * u - q * x) / j + d_of_t(t)

    for k in range(n):
        t = k * ts
        t_out.append(t)
        out_x2.append(x2)
        u = u_of(t)
        out_u.append(u)
        for i in range(sub):          # ZOH voltage over the sample, as on the rig
            tt = t + i * h
            k1 = rhs(tt, x2, u)
            k2 = rhs(tt + h / 2, x2 + h / 2 * k1, u)
            k3 = rhs(tt + h / 2, x2 + h / 2 * k2, u)
            k4 = rhs(tt + h, x2 + h * k3, u)
            x2 += h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
    return p, np.array(t_out), np.array(out_x2), np.array(out_u)


def test_rise_converges_where_pi_lags():
    """At the rig's 1 kHz. A sampled RISE keeps a floor of one to a few K1 Ts
    (the sign term's chatter, the loop needs a few samples to see its own step)
    plus a half-sample lag amp w Ts/2, so the disturbance is chosen slow enough
    (w = 0.2 rad/s) for the 1e-3 criterion; PI's lag amp w/γ0 stays."""
    amp, w = 2000.0, 0.2                      # d(t) = amp sin(w t) [rad/s²]
    d_of_t = lambda t: amp * math.sin(w * t)  # noqa: E731
    p, t, x2, u = _simplified_plant(d_of_t, n=4000, ts=1e-3, sub=20)
    # Theorem 1 with alpha = 1: K1 > rho1 + rho2 = amp w + amp w², with 10 % margin
    k1 = 1.1 * (amp * w + amp * w * w)
    # the observers' model has no friction here: φ1 = φ2 = 0
    from dataclasses import replace
    plant = replace(p, fcm=1e-12, sigma2m=0.0)
    rise = RISEObserver(plant, ks=100.0, alpha=1.0, k1=k1)
    pi = PIObserver(plant, gamma0=100.0)
    d_true = amp * np.sin(w * t)
    e_rise, e_pi = [], []
    for k in range(len(t)):
        dt = t[k] - t[k - 1] if k else 0.0
        e_rise.append(-rise.update(dt, x2[k], u[k]) / plant.J_bar - d_true[k])
        e_pi.append(-pi.update(dt, x2[k], u[k]) / plant.J_bar - d_true[k])
    late = t > 1.0
    assert np.max(np.abs(np.array(e_rise)[late])) < 1e-3 * amp
    # PI: first-order lag, error ≈ ḋ/γ0 in amplitude
    pi_amp = np.max(np.abs(np.array(e_pi)[late]))
    assert pi_amp == pytest.approx(amp * w / 100.0, rel=0.15)
    rms = lambda e: float(np.sqrt(np.mean(np.array(e)[late] ** 2)))  # noqa: E731
    assert rms(e_pi) > 4 * rms(e_rise)


def test_literal_eq24_diverges_within_02s():
    _, run, _, _ = simulate("nominal")
    params = load_params()
    good = EstimatorBank(params).run_batch(run.stamps_ns, run.theta_m, run.omega_m, run.u_volts)
    bad = EstimatorBank(params, literal_eq24=True).run_batch(run.stamps_ns, run.theta_m,
                                                             run.omega_m, run.u_volts)
    m = run.t <= 0.2
    assert np.max(np.abs(good.rise_load[m] - run.tau_load[m])) < 0.05
    assert np.max(np.abs(bad.rise_load[m] - run.tau_load[m])) > 1.0


def test_nonfinite_sample_rejected_and_state_unchanged():
    bank = EstimatorBank(load_params())
    for k in range(10):
        bank.update(k * 1_000_000, 0.01 * k, 10.0, 1.0)
    observers = (bank.pi, bank.rise, bank.fused_rise)
    before = [o.state.tobytes() + o.friction.tobytes() for o in observers]
    for bad in (math.nan, math.inf, -math.inf):
        assert bank.update(10_000_000, bad, 10.0, 1.0) is None
        assert bank.update(10_000_000, 0.1, bad, 1.0) is None
        assert bank.update(10_000_000, 0.1, 10.0, bad) is None
    assert bank.rejected["nonfinite"] == 9
    assert before == [o.state.tobytes() + o.friction.tobytes() for o in observers]
    assert bank.update(5_000_000, 0.1, 10.0, 1.0) is None          # out of order
    assert bank.update(9_000_000, 0.1, 10.0, 1.0) is None          # duplicate stamp
    assert bank.rejected["out_of_order"] == 2
    assert bank.update(10_000_000, 0.1, 10.0, 1.0) is not None
    assert bank.samples == 11


def test_gap_resets_the_observers():
    bank = EstimatorBank(load_params())
    for k in range(20):
        bank.update(k * 1_000_000, 0.0, 10.0, 2.0)
    est = bank.update(200_000_000, 0.0, 10.0, 2.0)     # 180 ms gap > gap_reset 50 ms
    assert est.reset and bank.resets == 1
    assert est.rise_load == 0.0 and est.pi_load == 0.0


def test_per_sample_equals_batch_bit_for_bit():
    _, run, est, _ = simulate("voltage_noise")
    bank = EstimatorBank(load_params())
    rise = np.array([bank.update(int(s), th, w, u).rise_load for s, th, w, u in
                     zip(run.stamps_ns, run.theta_m, run.omega_m, run.u_volts, strict=True)])
    assert np.array_equal(rise, est.rise_load)


def test_bad_gain_rejected_old_gain_kept():
    bank = EstimatorBank(load_params())
    for bad in (-1.0, 0.0, math.nan, "x"):
        with pytest.raises(ParamError, match="observer.rise_k1"):
            bank.set_gains(rise_k1=bad)
    assert bank.gains.rise_k1 == 29000.0
    bank.set_gains(rise_k1=1000.0, gamma0=50.0)
    assert (bank.gains.rise_k1, bank.gains.gamma0) == (1000.0, 50.0)


def test_theorem1_bound_exceeds_k1_on_nominal():
    """The paper's sufficient condition is not met by the gains that work at 1 kHz."""
    _, run, _, _ = simulate("nominal")
    p = load_params()
    th = theorem1_check(run.t, run.tau_load, p.plant, p.observer.rise_k1)
    assert th["rho1_raw"] > 1.0e4 and th["rho1_raw"] < 3.0e4
    assert th["rho2_raw"] > th["rho2_band"] > 1.0e5
    assert not th["satisfied_raw"] and not th["satisfied_band"]


def test_friction_with_memory_removes_the_standstill_floor():
    """Beyond the paper: the nominal LuGre friction with memory in both observers."""
    _, run, paper, _ = simulate("nominal")
    params = load_params().with_group("observer", friction_model="lugre")
    mem = EstimatorBank(params).run_batch(run.stamps_ns, run.theta_m, run.omega_m, run.u_volts)
    engaged = run.t >= 1.7
    for est in ("rise_load", "pi_load"):
        bias_paper = abs(np.mean(getattr(paper, est)[engaged] - run.tau_load[engaged]))
        bias_mem = abs(np.mean(getattr(mem, est)[engaged] - run.tau_load[engaged]))
        assert bias_paper > 0.02 and bias_mem < bias_paper / 5, (est, bias_paper, bias_mem)
    tc = run.t[np.argmax(run.normal_force > 0.0)]
    slip = (run.t >= tc) & ~engaged
    assert np.sqrt(np.mean((mem.rise_load - run.tau_load)[slip] ** 2)) <= 0.015
    with pytest.raises(ParamError, match="observer.friction_model"):
        load_params().with_group("observer", friction_model="coulomb")


@pytest.mark.parametrize("friction_model", ["static", "lugre"])
def test_observer_classes_are_the_banks_code_path_bit_for_bit(friction_model):
    """PIObserver/RISEObserver.update() per sample give exactly the bank's columns: the
    bank composes the same classes and its compiled step calls the same step functions."""
    _, run, _, _ = simulate("voltage_noise")
    params = load_params().with_group("observer", friction_model=friction_model)
    est = EstimatorBank(params).run_batch(run.stamps_ns, run.theta_m, run.omega_m, run.u_volts)
    ob = params.observer
    rise = RISEObserver(params.plant, ob.rise_ks, ob.rise_alpha, ob.rise_k1,
                        friction_model=friction_model)
    pi = PIObserver(params.plant, ob.gamma0, friction_model=friction_model)
    stamps = [int(s) for s in run.stamps_ns]
    tau_rise, tau_pi = [], []
    for k, stamp in enumerate(stamps):
        dt = (stamp - stamps[k - 1]) * 1e-9 if k else 0.0
        tau_rise.append(rise.update(dt, float(run.omega_m[k]), float(run.u_volts[k])))
        tau_pi.append(pi.update(dt, float(run.omega_m[k]), float(run.u_volts[k])))
    assert np.array_equal(tau_rise, est.rise_load)
    assert np.array_equal(tau_pi, est.pi_load)
    assert np.max(np.abs(est.rise_load - run.tau_load)) > 0.0       # not trivially zero
