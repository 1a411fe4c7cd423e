"""Observer throughput offline over the `nominal` samples, PI and RISE together:
the compiled batch path (`seca simulate`/`seca analyze`) and the per-sample
`update()` the live node calls. Median of several repetitions.

    .venv/bin/python bench/bench_observers.py
"""

from __future__ import annotations

import statistics
import time

import numpy as np

from seca_ros.estimation.bank import EstimatorBank
from seca_ros.params import load_params
from seca_ros.scenario.rig import run_scenario
from seca_ros.scenario.scenarios import get_scenario


def main() -> None:
    params = load_params()
    run = run_scenario(get_scenario("nominal", params))
    n = len(run.stamps_ns)
    reps = 400                                   # 1e6 samples: the nominal run 400 times
    stamps = np.concatenate([run.stamps_ns + r * n * 1_000_000 for r in range(reps)])
    theta = np.tile(run.theta_m, reps)
    omega = np.tile(run.omega_m, reps)
    u = np.tile(run.u_volts, reps)
    EstimatorBank(params).run_batch(stamps[:10], theta[:10], omega[:10], u[:10])  # warm up
    batch = []
    for _ in range(5):
        bank = EstimatorBank(params)
        t0 = time.perf_counter()
        res = bank.run_batch(stamps, theta, omega, u)
        batch.append(time.perf_counter() - t0)
    assert np.isfinite(res.rise_load).all()
    per = []
    for _ in range(3):
        bank = EstimatorBank(params)
        t0 = time.perf_counter()
        for k in range(n):
            bank.update(int(run.stamps_ns[k]), run.theta_m[k], run.omega_m[k], run.u_volts[k])
        per.append(time.perf_counter() - t0)
    b, p = statistics.median(batch), statistics.median(per)
    print(f"PI + RISE + fused over {len(stamps):,} samples (nominal x{reps}):")
    print(f"  batch (compiled loop):  median {b * 1e3:.1f} ms -> {len(stamps) / b:,.0f} samples/s "
          f"({b / len(stamps) * 1e9:.0f} ns/sample)")
    print(f"  per sample update():    median {p / n * 1e6:.2f} us/sample -> {n / p:,.0f} samples/s "
          f"(the live node's path; 1 kHz needs {1000 * p / n * 100:.2f} % of a core)")


if __name__ == "__main__":
    main()
