"""Plant simulation speed: real-time factor of the `nominal` scenario at the default
internal rate (plant + controller + measurement, as `seca simulate` runs it),
median of five runs, beside scipy Radau (rtol 1e-8) on the same scenario in the
same run, and the accuracy of our integrator against that Radau solution.

    .venv/bin/python bench/bench_plant.py [--radau-runs N]
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
from scipy.integrate import solve_ivp

from seca_ros.params import load_params
from seca_ros.physics.plant import TH_A, TH_M, SecaPlant, full_rhs, normal_force, pack_plant
from seca_ros.scenario.rig import run_scenario
from seca_ros.scenario.scenarios import get_scenario


def radau_replay(params, u_seq, ts):
    P = pack_plant(params.plant)
    pl = params.plant
    x = np.zeros(7)
    tau, fn = [], []
    for uk in u_seq:
        sol = solve_ivp(lambda _t, y, uk=uk: full_rhs(y, uk, P), (0.0, ts), x, method="Radau",
                        rtol=1e-8, atol=1e-11)
        x = sol.y[:, -1].copy()
        tau.append(pl.ka * (x[TH_M] / pl.Ng - x[TH_A]) / pl.Ng)
        fn.append(normal_force(x[TH_A], P))
    return np.array(tau), np.array(fn)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--radau-runs", type=int, default=1)
    args = ap.parse_args()
    params = load_params()
    sc = get_scenario("nominal", params)
    duration = sc.n_samples * sc.sample_period
    run_scenario(sc)                         # compile / load the numba cache
    times = []
    for _ in range(args.runs):
        t0 = time.perf_counter()
        run = run_scenario(sc)
        times.append(time.perf_counter() - t0)
    ours = statistics.median(times)
    # the plant alone on the same voltages (no controller, no Python per-sample objects)
    plant_times = []
    for _ in range(args.runs):
        p = SecaPlant(params.plant, params.simulation.internal_rate_hz)
        t0 = time.perf_counter()
        tau = np.empty(len(run.u_applied))
        fn = np.empty(len(run.u_applied))
        for k, uk in enumerate(run.u_applied):
            p.advance(uk, sc.sample_period)
            o = p.outputs()
            tau[k], fn[k] = o.tau_load, o.normal_force
        plant_times.append(time.perf_counter() - t0)
    radau_times = []
    for _ in range(args.radau_runs):
        t0 = time.perf_counter()
        tau_ref, fn_ref = radau_replay(params, run.u_applied, sc.sample_period)
        radau_times.append(time.perf_counter() - t0)
    if not radau_times:
        return print(f"seca run median {statistics.median(times) * 1e3:.1f} ms, plant alone "
                     f"{statistics.median(plant_times) * 1e3:.1f} ms for {duration} s")
    radau = statistics.median(radau_times)
    print(f"nominal scenario, {duration:.1f} s simulated, internal rate "
          f"{params.simulation.internal_rate_hz:.0f} Hz, sample rate {1 / sc.sample_period:.0f} Hz")
    print(f"  seca (plant+controller+sensors): median {ours * 1e3:.1f} ms of {args.runs} -> "
          f"real-time factor {duration / ours:.0f}x")
    print(f"  seca plant alone:                median {statistics.median(plant_times) * 1e3:.1f} "
          f"ms -> real-time factor {duration / statistics.median(plant_times):.0f}x")
    print(f"  scipy Radau rtol 1e-8:           {radau:.2f} s (median of {args.radau_runs}) -> "
          f"real-time factor {duration / radau:.2f}x")
    print(f"  speed-up over Radau: {radau / ours:.0f}x (whole run), "
          f"{radau / statistics.median(plant_times):.0f}x (plant alone)")
    print(f"  accuracy vs Radau over the run: max |tau_L err| "
          f"{np.max(np.abs(tau - tau_ref)):.2e} N m, "
          f"max |Fn err| {np.max(np.abs(fn - fn_ref)):.2e} N")


if __name__ == "__main__":
    main()
