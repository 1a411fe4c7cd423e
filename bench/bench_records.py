"""Named estimator state (estimation/records.py): what the record dtypes cost.

1. Same-run A/B of the estimator kernel: ``bench/bench_observers.py`` of ``--before``
   (default /work/main, its own ``.venv``) and of this checkout, alternately ``--runs``
   times; medians of the compiled batch [ns/sample] and of the per-sample ``update()``
   [µs/sample], and the ratios after/before.
2. The two ways of handing the records to the compiled step, in this process, on the
   nominal samples: the byte buffers viewed as records inside the kernel (what the bank
   does, ``bank_update``), and the records themselves as arguments (``bank_step`` called
   with ``numpy.void`` records, which numba must type on every call).

    .venv/bin/python bench/bench_records.py [--before /work/main] [--runs 3]
"""

from __future__ import annotations

import argparse
import os
import re
import statistics
import subprocess
import time
from pathlib import Path

import numpy as np

from seca_ros.estimation.bank import N_OUT, EstimatorBank, bank_step, bank_update
from seca_ros.params import load_params
from seca_ros.scenario.rig import run_scenario
from seca_ros.scenario.scenarios import get_scenario

REPO = Path(__file__).resolve().parent.parent
BATCH = re.compile(r"\((\d+) ns/sample\)")
PER = re.compile(r"median ([\d.]+) us/sample")


def observers_bench(checkout: Path) -> tuple[float, float]:
    """(batch ns/sample, update() µs/sample) of that checkout's bench_observers.py."""
    env = dict(os.environ, NUMBA_CACHE_DIR=str(checkout / ".venv" / "numba-cache"))
    r = subprocess.run([str(checkout / ".venv" / "bin" / "python"),
                        str(checkout / "bench" / "bench_observers.py")], cwd=checkout, env=env,
                       capture_output=True, text=True, check=True)
    return float(BATCH.search(r.stdout).group(1)), float(PER.search(r.stdout).group(1))


def ab(before: Path, runs: int) -> None:
    res: dict[str, list[tuple[float, float]]] = {"before": [], "after": []}
    for _ in range(runs):
        res["before"].append(observers_bench(before))
        res["after"].append(observers_bench(REPO))
    med = {k: (statistics.median(b for b, _ in v), statistics.median(p for _, p in v))
           for k, v in res.items()}
    print(f"A/B, bench_observers.py x{runs} each, alternating ({before} -> {REPO}):")
    print(f"  batch:    {med['before'][0]:.0f} -> {med['after'][0]:.0f} ns/sample "
          f"(ratio {med['after'][0] / med['before'][0]:.2f})")
    print(f"  update(): {med['before'][1]:.2f} -> {med['after'][1]:.2f} us/sample "
          f"(ratio {med['after'][1] / med['before'][1]:.2f})")


def argument_styles(n: int = 2000) -> None:
    params = load_params()
    run = run_scenario(get_scenario("nominal", params))
    n = min(n, len(run.stamps_ns))
    row = np.zeros(N_OUT)
    times = {}
    for style in ("byte buffers", "records"):
        bank = EstimatorBank(params)
        args = ((bank._st_buf, bank._cfg_buf) if style == "byte buffers"
                else (bank._st, bank._cfg))
        step = bank_update if style == "byte buffers" else bank_step
        step(*args, bank._px, bank._pf, 1, 0.0, 0.0, 0.0, row)       # load / compile
        t0 = time.perf_counter()
        for k in range(1, n):
            step(*args, bank._px, bank._pf, int(run.stamps_ns[k]) + 1, float(run.theta_m[k]),
                 float(run.omega_m[k]), float(run.u_volts[k]), row)
        times[style] = (time.perf_counter() - t0) / (n - 1)
    print(f"one compiled step called from Python, {n - 1} nominal samples:")
    for style, t in times.items():
        print(f"  {style:13s} {t * 1e6:8.2f} us/call")
    print(f"  ratio records/byte buffers: {times['records'] / times['byte buffers']:.1f}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--before", type=Path, default=Path("/work/main"))
    ap.add_argument("--runs", type=int, default=3)
    args = ap.parse_args()
    argument_styles()
    ab(args.before, args.runs)


if __name__ == "__main__":
    main()
