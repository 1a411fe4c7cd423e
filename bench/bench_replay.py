"""Replay timing at 1 kHz: |actual − scheduled| of every message of a 3,000-sample bag,
measured by an independent subscriber process over DDS on localhost, replay with
SCHED_FIFO where permitted (root here). Target: p99 ≤ 1 ms. Prints p50/p99/max of each
run and the median p99 of the runs.

    ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST .venv/bin/python bench/bench_replay.py [--runs 3]
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "test" / "nodes"))
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("ROS_DOMAIN_ID", str(60 + os.getpid() % 30))

from test_replay import replay_deviation  # noqa: E402 - the test's own measurement


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=3)
    args = ap.parse_args()
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    p99s = []
    for run in range(args.runs):
        with tempfile.TemporaryDirectory() as tmp:
            dev = replay_deviation(env, Path(tmp)) * 1e3
        p99 = float(np.percentile(dev, 99))
        p99s.append(p99)
        print(f"run {run + 1}: p50 {np.median(dev):.3f} ms, p99 {p99:.3f} ms, "
              f"max {dev.max():.2f} ms", flush=True)
    print(f"replay timing at 1 kHz: median p99 {np.median(p99s):.3f} ms over {args.runs} runs "
          f"(target <= 1 ms): {'met' if np.median(p99s) <= 1.0 else 'NOT met'}")


if __name__ == "__main__":
    main()
