"""A campaign of bags through `seca analyze` (one fresh process: start-up, bag discovery,
workers, read, decode, estimation, metrics, campaign.csv/engagements.csv/campaign.png)
on local worker processes and on a Dask cluster (a `dask scheduler` and two `dask
worker` processes on 127.0.0.1, no dashboard), against one plain Python process that
only reads and decodes the same motor-state messages with mcap + rosbags, in the same
run. Prints medians, aggregate samples/s and the ratio.

The bags are the nominal run tiled to --minutes at 1 kHz (motor state only, as a CAN
log gives it), written once and copied --bags times. The plain reader is timed over one
bag (its rate is per message; the whole campaign would take it minutes).

    .venv/bin/python bench/bench_campaign.py [--bags 6] [--minutes 10] [--runs 3]
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]

PLAIN_READER = r"""
import sys, time
from pathlib import Path
from mcap.reader import make_reader
from rosbags.typesys import Stores, get_typestore
t0 = time.perf_counter()
ts = get_typestore(Stores.ROS2_JAZZY)
stamps, pos, vel, eff = [], [], [], []
for f in sorted(Path(sys.argv[1]).glob("*.mcap")):
    with open(f, "rb") as fh:
        for _s, _c, m in make_reader(fh).iter_messages(topics=["/seca/motor/state"]):
            js = ts.deserialize_cdr(m.data, "sensor_msgs/msg/JointState")
            stamps.append(js.header.stamp.sec * 10**9 + js.header.stamp.nanosec)
            pos.append(js.position[0]); vel.append(js.velocity[0]); eff.append(js.effort[0])
print(len(stamps), time.perf_counter() - t0)
"""


class _Motor:
    def __init__(self, theta, omega, u):
        self.theta_m, self.omega_m, self.u_volts = theta, omega, u
        self.tau_load = None


def make_bags(root: Path, count: int, minutes: float) -> int:
    from seca_ros.io.session import write_run_bag
    from seca_ros.params import load_params
    from seca_ros.scenario.rig import run_scenario
    from seca_ros.scenario.scenarios import get_scenario

    run = run_scenario(get_scenario("nominal", load_params()))
    n = int(minutes * 60_000)
    reps = -(-n // len(run.stamps_ns))
    motor = _Motor(np.tile(run.theta_m, reps)[:n], np.tile(run.omega_m, reps)[:n],
                   np.tile(run.u_volts, reps)[:n])
    stamps = 1_700_000_000 * 10**9 + np.arange(n, dtype=np.int64) * 1_000_000
    first = root / "bag_00"
    write_run_bag(first, stamps, motor)
    for i in range(1, count):
        shutil.copytree(first, root / f"bag_{i:02d}")
    return n


def env() -> dict[str, str]:
    e = dict(os.environ)
    e["PYTHONPATH"] = os.pathsep.join([str(REPO), e.get("PYTHONPATH", "")])
    return e


def seca_analyze(bags: Path, out: Path, *extra: str) -> tuple[float, str]:
    t0 = time.perf_counter()
    r = subprocess.run([sys.executable, "-m", "seca_ros.cli", "analyze", str(bags), "--out",
                        str(out), "--overwrite", *extra], capture_output=True, text=True,
                       timeout=900, env=env())
    wall = time.perf_counter() - t0
    if r.returncode != 0:
        sys.exit(f"seca analyze failed ({r.returncode}): {r.stderr.strip()}")
    return wall, (out / "campaign.csv").read_text()


class DaskCluster:
    def __init__(self, base: Path, workers: int = 2) -> None:
        dask = str(Path(sys.executable).parent / "dask")
        sched_file = base / "scheduler.json"
        self.procs = [subprocess.Popen(
            [dask, "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard",
             "--dashboard-address", "127.0.0.1:0", "--scheduler-file", str(sched_file)],
            env=env(), cwd=base,
            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
        deadline = time.monotonic() + 60
        while not sched_file.exists() or not sched_file.read_text().strip():
            if time.monotonic() > deadline or self.procs[0].poll() is not None:
                self.close()
                sys.exit("dask scheduler did not start")
            time.sleep(0.2)
        self.address = json.loads(sched_file.read_text())["address"]
        for i in range(workers):
            self.procs.append(subprocess.Popen(
                [dask, "worker", self.address, "--host", "127.0.0.1", "--no-dashboard",
                 "--dashboard-address", "127.0.0.1:0", "--nthreads", "1", "--nworkers", "1",
                 "--local-directory", str(base / f"w{i}"),
                 "--death-timeout", "60"], env=env(), cwd=base, stdout=subprocess.DEVNULL,
                stderr=subprocess.DEVNULL))
        from distributed import Client

        with Client(self.address, timeout=30) as client:
            client.wait_for_workers(workers, timeout=120)

    def close(self) -> None:
        for p in reversed(self.procs):
            p.terminate()
        for p in reversed(self.procs):
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--bags", type=int, default=6)
    ap.add_argument("--minutes", type=float, default=10.0, help="length of each bag")
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--no-dask", action="store_true")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        bags = tmp / "bags"
        t0 = time.perf_counter()
        n = make_bags(bags, args.bags, args.minutes)
        total = n * args.bags
        print(f"{args.bags} bags x {n:,} motor-state samples ({total:,}), written in "
              f"{time.perf_counter() - t0:.1f} s; {os.cpu_count()} cores")

        r = subprocess.run([sys.executable, "-c", PLAIN_READER, str(bags / "bag_00")],
                           capture_output=True, text=True, timeout=900, env=env())
        count, plain_s = r.stdout.split()
        plain_rate = int(count) / float(plain_s)
        print(f"plain mcap + rosbags read+decode, one process: {int(count):,} messages in "
              f"{float(plain_s):.2f} s -> {plain_rate:,.0f} samples/s "
              f"(the campaign would take it {total / plain_rate:.0f} s)")

        local = [seca_analyze(bags, tmp / "local") for _ in range(args.runs)]
        w_local = statistics.median(w for w, _ in local)
        rate_local = total / w_local
        print(f"seca analyze, local workers (default: all cores), median of {args.runs} fresh "
              f"processes: {w_local:.2f} s -> {rate_local:,.0f} samples/s aggregate, "
              f"{rate_local / plain_rate:.1f}x the plain reader")
        if args.no_dask:
            return
        cluster = DaskCluster(tmp)
        try:
            dask = [seca_analyze(bags, tmp / "dask", "--scheduler", cluster.address)
                    for _ in range(args.runs)]
        finally:
            cluster.close()
        w_dask = statistics.median(w for w, _ in dask)
        same = all(csv == local[0][1] for _w, csv in dask)
        print(f"seca analyze --scheduler (2 dask workers, 1 thread each), median of {args.runs}: "
              f"{w_dask:.2f} s -> {total / w_dask:,.0f} samples/s aggregate, "
              f"{total / w_dask / plain_rate:.1f}x the plain reader; first run "
              f"{dask[0][0]:.2f} s (worker imports); campaign.csv identical to local: {same}")


if __name__ == "__main__":
    main()
