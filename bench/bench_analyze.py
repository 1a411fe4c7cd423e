"""`seca analyze` end to end (MCAP read, CDR decode, the observers, report: the
18-column estimates.csv, estimates.png, metrics.json) on a synthetic 10-minute 1 kHz
bag (600,000 motor-state samples: the nominal run repeated), median of three runs,
with the share of each stage. The command is run in a fresh process each time
(`python -m seca_ros.cli analyze`), so the figure includes start-up, imports and the
numba cache load. A child process forked at the start reads the bag while the command
starts numba, then renders the figure beside the CSV: the read+decode stage is what the
command waited for the bag beyond its start-up, the report stage the CSV and metrics;
what the figure adds shows in the wall time.
`--format parquet` times the Parquet output instead of the CSV.

    .venv/bin/python bench/bench_analyze.py [--minutes 10] [--format csv|parquet]
"""

from __future__ import annotations

import argparse
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from seca_ros.io.session import write_run_bag
from seca_ros.params import load_params
from seca_ros.scenario.rig import run_scenario
from seca_ros.scenario.scenarios import get_scenario


class _Motor:
    def __init__(self, theta, omega, u):
        self.theta_m, self.omega_m, self.u_volts = theta, omega, u
        self.tau_load = None


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--minutes", type=float, default=10.0)
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--format", default="csv", choices=("csv", "parquet"))
    args = ap.parse_args()
    run = run_scenario(get_scenario("nominal", load_params()))
    n = int(args.minutes * 60_000)
    reps = -(-n // len(run.stamps_ns))
    motor = _Motor(np.tile(run.theta_m, reps)[:n], np.tile(run.omega_m, reps)[:n],
                   np.tile(run.u_volts, reps)[:n])
    stamps = 1_700_000_000 * 10**9 + np.arange(n, dtype=np.int64) * 1_000_000
    with tempfile.TemporaryDirectory() as tmp:
        bag = Path(tmp) / "bag"
        t0 = time.perf_counter()
        write_run_bag(bag, stamps, motor)
        size = sum(f.stat().st_size for f in bag.glob("*.mcap"))
        print(f"synthetic bag: {n:,} samples, {size / 1e6:.1f} MB, written in "
              f"{time.perf_counter() - t0:.1f} s")
        walls, stages = [], []
        for i in range(args.runs):
            t0 = time.perf_counter()
            r = subprocess.run([sys.executable, "-m", "seca_ros.cli", "analyze", str(bag),
                                "--out", str(Path(tmp) / f"rep{i}"), "--format", args.format],
                               capture_output=True,
                               text=True, timeout=600)
            walls.append(time.perf_counter() - t0)
            if r.returncode != 0:
                sys.exit(f"analyze failed: {r.stderr}")
            m = re.search(r"read\+decode ([\d.]+) s, estimate ([\d.]+) s, report ([\d.]+) s",
                          r.stdout)
            stages.append(tuple(float(x) for x in m.groups()))
        w = statistics.median(walls)
        rd, es, rp = (statistics.median(s[i] for s in stages) for i in range(3))
        print(f"seca analyze ({args.format}), median of {args.runs} fresh processes: {w:.2f} s -> "
              f"{n / w:,.0f} samples/s end to end")
        print(f"  stages (median): read+decode {rd:.2f} s ({rd / w:.0%}), estimate {es:.3f} s "
              f"({es / w:.0%}), report ({args.format}+JSON; the PNG beside it) {rp:.2f} s "
              f"({rp / w:.0%}), start-up, imports, figure wait {w - rd - es - rp:.2f} s "
              f"({(w - rd - es - rp) / w:.0%})")
        print(f"  without start-up: {n / (rd + es + rp):,.0f} samples/s; read+decode alone "
              f"{n / rd:,.0f} samples/s, estimation alone {n / es:,.0f} samples/s")


if __name__ == "__main__":
    main()
