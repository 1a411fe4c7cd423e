"""Recorder throughput: the highest publish rate the recorder keeps with zero loss,
beside the raw pub/sub rate (raw subscription, EventsExecutor) in the same run.

Each step publishes JointState messages from another process at a fixed rate for
--seconds, stops the recorder with SIGINT and counts what the bag holds. Bounded:
every process has a timeout; ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST is set here.

    .venv/bin/python bench/bench_recorder.py [--rates 5000 10000 20000 30000] [--seconds 3]
"""

from __future__ import annotations

import argparse
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parent.parent
ROSPROC = str(REPO / "test" / "nodes" / "rosproc.py")
RECORDER = [
    sys.executable,
    "-c",
    "import sys; from seca_ros.nodes.recorder import main; sys.exit(main())",
]


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env["ROS_DOMAIN_ID"] = str(150 + os.getpid() % 80)
    env["PYTHONUNBUFFERED"] = "1"
    return env


def _pub(env, count: int, rate: float) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, ROSPROC, "pub", "--count", str(count), "--rate", str(rate),
         "--linger", "1.0"],
        env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )  # fmt: skip


def _kill(p: subprocess.Popen) -> None:
    if p.poll() is None:
        p.kill()
    p.wait(timeout=10)


def raw_pubsub_rate(env, tmp: Path, count: int) -> float:
    """Messages/s a raw subscriber receives from a publisher going flat out."""
    out = tmp / "raw.txt"
    sub = subprocess.Popen(
        [sys.executable, ROSPROC, "sub", "--count", str(count), "--out", str(out),
         "--timeout", "30"],
        env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )  # fmt: skip
    pub = None
    try:
        sub.stdout.readline()
        pub = _pub(env, count, 0)
        sub.wait(timeout=60)
    finally:
        _kill(sub)
        if pub is not None:
            _kill(pub)
    recv = np.loadtxt(out, ndmin=2)[:, 0]
    return (len(recv) - 1) / ((recv[-1] - recv[0]) / 1e9) if len(recv) > 1 else 0.0


def recorder_step(env, tmp: Path, rate: float, seconds: float) -> tuple[int, int, float]:
    """(sent, recorded, achieved publish rate) for one fixed-rate step."""
    from seca_ros.io.bag import BagReader

    bag = tmp / f"rec_{int(rate)}_{time.monotonic_ns()}"
    count = int(rate * seconds)
    rec = subprocess.Popen([*RECORDER, "--ros-args", "-p", f"output:={bag}"], env=env,
                           stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)  # fmt: skip
    pub = None
    achieved = 0.0
    try:
        while "recording to" not in (rec.stdout.readline() or "recording to"):
            pass
        pub = _pub(env, count, rate)
        for line in pub.stdout:
            if line.startswith("DONE"):
                achieved = count / float(line.split()[2])
                break
        pub.wait(timeout=seconds + 30)
        time.sleep(1.0)
        rec.send_signal(signal.SIGINT)
        rec.wait(timeout=30)
    finally:
        _kill(rec)
        if pub is not None:
            _kill(pub)
    topics = BagReader(bag).topics
    recorded = topics["/seca/motor/state"].count if "/seca/motor/state" in topics else 0
    return count, recorded, achieved


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--rates", type=float, nargs="+", default=[5000, 10000, 20000, 30000])
    p.add_argument("--seconds", type=float, default=3.0)
    p.add_argument("--runs", type=int, default=1, help="repetitions of the raw baseline")
    args = p.parse_args()
    env = _env()
    with tempfile.TemporaryDirectory() as tmp:
        tmp_path = Path(tmp)
        raw = [raw_pubsub_rate(env, tmp_path, 60_000) for _ in range(args.runs)]
        print(f"raw pub/sub (raw=True, EventsExecutor): {statistics.median(raw):,.0f} msgs/s "
              f"(runs: {', '.join(f'{r:,.0f}' for r in raw)})")  # fmt: skip
        best = 0.0
        for rate in args.rates:
            sent, got, achieved = recorder_step(env, tmp_path, rate, args.seconds)
            lost = sent - got
            print(f"recorder @ {rate:>8,.0f} msgs/s target ({achieved:,.0f} achieved): "
                  f"{got}/{sent} recorded, {lost} lost")  # fmt: skip
            if lost == 0:
                best = max(best, achieved)
            else:
                break
    print(f"highest zero-loss recorder rate: {best:,.0f} msgs/s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
