"""`seca simulate` of the nominal scenario as a user runs it: a fresh process each time
(`python -m seca_ros.cli simulate --overwrite`, report and bag included), numba's cache
warm (one run first, not counted). Prints the median wall time and the CPU time the
command used (its own and its figure process's), so that a slow moment of a shared
machine shows as such: on 2 cores the wall time cannot be below half the CPU time.

    .venv/bin/python bench/bench_simulate.py [--runs 5] [--scenario nominal]
"""

from __future__ import annotations

import argparse
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--scenario", default="nominal")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [sys.executable, "-m", "seca_ros.cli", "simulate", "--scenario", args.scenario,
               "--out", str(Path(tmp) / "out"), "--overwrite"]
        env = dict(os.environ)
        subprocess.run(cmd, check=True, capture_output=True, env=env, timeout=600)  # warm
        walls, cpus = [], []
        for _ in range(args.runs):
            before = resource.getrusage(resource.RUSAGE_CHILDREN)
            t0 = time.perf_counter()
            r = subprocess.run(cmd, capture_output=True, text=True, env=env, timeout=600)
            walls.append(time.perf_counter() - t0)
            after = resource.getrusage(resource.RUSAGE_CHILDREN)
            cpus.append(after.ru_utime - before.ru_utime + after.ru_stime - before.ru_stime)
            if r.returncode != 0:
                sys.exit(f"simulate failed: {r.stderr}")
    w, c = statistics.median(walls), statistics.median(cpus)
    print(f"seca simulate ({args.scenario}, report + bag), median of {args.runs} fresh "
          f"processes: {w:.2f} s (min {min(walls):.2f}, max {max(walls):.2f}; "
          f"{' '.join(f'{x:.2f}' for x in walls)})")
    print(f"  CPU per run (median): {c:.2f} s on {os.cpu_count()} cores -> at least "
          f"{c / (os.cpu_count() or 1):.2f} s of wall time; wall/CPU {w / c:.2f}")


if __name__ == "__main__":
    main()
