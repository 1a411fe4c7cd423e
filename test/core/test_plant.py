"""The full plant: accuracy against scipy Radau, the nominal scenario's physics."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from seca_ros.params import load_params
from seca_ros.physics.plant import TH_A, TH_M, SecaPlant, full_rhs, normal_force, pack_plant
from seca_ros.scenario.rig import SimulatedRig, run_scenario
from seca_ros.scenario.scenarios import get_scenario


@pytest.fixture(scope="module")
def nominal_run():
    return run_scenario(get_scenario("nominal", load_params()))


def test_against_radau_on_a_run_through_contact():
    """0.8 s of the nominal scenario (contact at 0.70 s), the same ZOH voltages
    replayed open loop into our integrator and into Radau (rtol 1e-8)."""
    params = load_params()
    rig = SimulatedRig(get_scenario("nominal", params))
    u = [rig.step().u_applied for _ in range(800)]
    P = pack_plant(params.plant)
    ts = params.sensor.sample_period
    ours = SecaPlant(params.plant, params.simulation.internal_rate_hz)
    x_ref = np.zeros(7)
    err_tau, err_fn, fn_max = 0.0, 0.0, 0.0
    pl = params.plant
    for uk in u:
        sol = solve_ivp(lambda _t, y, uk=uk: full_rhs(y, uk, P), (0.0, ts), x_ref,
                        method="Radau", rtol=1e-8, atol=1e-11)
        assert sol.success
        x_ref = sol.y[:, -1].copy()
        ours.advance(uk, ts)
        tau_ref = pl.ka * (x_ref[TH_M] / pl.Ng - x_ref[TH_A]) / pl.Ng
        fn_ref = normal_force(x_ref[TH_A], P)
        out = ours.outputs()
        err_tau = max(err_tau, abs(out.tau_load - tau_ref))
        err_fn = max(err_fn, abs(out.normal_force - fn_ref))
        fn_max = max(fn_max, fn_ref)
    assert fn_max > 1000.0, "the run must go well past contact"
    assert err_tau <= 1e-4
    assert err_fn <= 1.0


def test_nominal_scenario_physics(nominal_run):
    r = nominal_run
    t_contact = r.t[np.argmax(r.normal_force > 0.0)]
    assert t_contact == pytest.approx(0.70, abs=0.02)
    assert 0.49 <= r.tau_load[-1] <= 0.51
    assert 190.0 <= r.clutch_torque[-1] <= 210.0
    assert np.max(np.abs(r.current)) < 15.0
    assert np.max(np.abs(r.u_applied)) < load_params().plant.u_max
    # at rest shortly after 1.6 s
    assert np.all(np.abs(np.diff(r.theta_m[r.t > 1.7])) < 2 * 2 * np.pi / 4096)


def test_clutch_torque_follows_mu():
    p = load_params()
    lo = run_scenario(get_scenario("mu_low", p)).clutch_torque[-1]
    hi = run_scenario(get_scenario("mu_high", p)).clutch_torque[-1]
    # same wedge travel target, clutch torque Tc = mu Rc Fn with Fn set by xi(mu)
    assert lo < 190.0 < 210.0 < hi


def test_kiss_late_delays_contact():
    r = run_scenario(get_scenario("kiss_late", load_params()))
    assert r.t[np.argmax(r.normal_force > 0.0)] > 0.72


WARM = """
from seca_ros.params import load_params
from seca_ros.physics import plant
p = plant.SecaPlant(load_params().plant, 20_000.0)
before = plant.advance_observe.signatures
x = p.x.copy()
p.advance(1.0, 1e-3)
print(len(before), len(plant.advance_observe.signatures), bool((p.x != x).any()))
"""


def test_the_stepping_kernel_is_ready_when_the_plant_is_built():
    """A plant paced by the wall clock (plant_sim) must not compile on its first sample:
    on a cold numba cache that took seconds, and the CAN bridge downstream took the stall
    for a controller clock jump. Building the plant loads its stepping kernel (one
    signature, the one the first step uses), and the first step is a real one."""
    r = subprocess.run([sys.executable, "-c", WARM], capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0, r.stderr
    assert r.stdout.split() == ["1", "1", "True"], r.stdout
