"""The live ``observer`` node across processes: CPU, latency and the highest lossless rate.

Three processes on localhost DDS: a feeder (this script with ``--feed``) publishing
pre-encoded JointState at a fixed rate, stamped t0 + k/rate on the system clock;
the observer node; an independent subscriber (``test/nodes/seca_probe.py``) on
``rise/load_torque`` and ``/diagnostics``. Latency = estimate receipt minus the
sample's stamp (both system clock, one machine): feeder, DDS twice, the queue
and the 1 kHz processing timer. CPU = the observer process's user+system time
over the feed window (/proc). Targets: p99 <= 2 ms at 1 kHz, >= 5 kHz lossless.

    .venv/bin/python bench/bench_observer_node.py [--reps 3] [--seconds 8]

Medians over the repetitions are printed; every run is bounded in time.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from seca_ros.nodes.diagnostics import status_name
from seca_ros.procs import cpu_seconds as cpu_s
from seca_ros.procs import stop_process as stop

REPO = Path(__file__).resolve().parent.parent
PROBE = REPO / "test" / "nodes" / "seca_probe.py"
RATES = (1000, 2000, 5000, 10000, 20000)


def ros_env() -> dict[str, str]:
    env = dict(os.environ)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env.setdefault("ROS_DOMAIN_ID", str(101 + os.getpid() % 100))
    env["PYTHONUNBUFFERED"] = "1"
    return env


def feed(rate: float, seconds: float) -> int:
    """The feeder process: ``rate`` samples/s for ``seconds``; prints a JSON summary."""
    import gc
    import math

    import rclpy
    from sensor_msgs.msg import JointState

    from seca_ros.io.cdr import encode_joint_state
    from seca_ros.nodes.qos import MOTOR_STATE_QOS

    rclpy.init()
    node = rclpy.create_node("bench_feeder")
    pub = node.create_publisher(JointState, "/seca/motor/state", MOTOR_STATE_QOS)
    end = time.monotonic() + 20.0
    while pub.get_subscription_count() < 1 and time.monotonic() < end:
        time.sleep(0.01)
    time.sleep(0.5)
    gc.freeze()
    n = int(rate * seconds)
    period_ns = int(round(1e9 / rate))
    t0_ns = time.time_ns()
    t0 = time.monotonic()
    k = 0
    max_lag = 0
    while k < n:
        due = min(n, int((time.monotonic() - t0) * rate) + 1)
        max_lag = max(max_lag, due - k)
        while k < due:
            th = 0.001 * k
            pub.publish(encode_joint_state(t0_ns + k * period_ns, "seca_motor", ["seca_motor"],
                                           [th], [math.sin(th)], [1.0]))
            k += 1
        time.sleep(0.0002)
    elapsed = time.monotonic() - t0
    pub.wait_for_all_acked(rclpy.duration.Duration(seconds=5.0))
    print(json.dumps({"sent": n, "elapsed_s": elapsed, "max_burst": max_lag}), flush=True)
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


def percentile(xs: list[float], q: float) -> float:
    xs = sorted(xs)
    return xs[min(len(xs) - 1, int(q * len(xs)))]


def one_run(env: dict[str, str], observer_pid: int, rate: int, seconds: float,
            tmp: Path) -> dict:
    out = tmp / f"probe_{rate}_{time.monotonic_ns()}.json"
    probe = subprocess.Popen([sys.executable, str(PROBE), "--topics", "/seca/rise/load_torque",
                              "--diag", "--out", str(out), "--idle", "1.5",
                              "--ready-when-published", "/seca/rise/load_torque",
                              "--timeout", str(seconds + 40)],
                             env=env, stdout=subprocess.PIPE, text=True)
    feeder = None
    try:
        assert probe.stdout.readline().strip() == "READY"
        feeder = subprocess.Popen([sys.executable, __file__, "--feed", str(rate),
                                   "--seconds", str(seconds)], env=env, stdout=subprocess.PIPE,
                                  text=True)
        # CPU over the feed window: from the feeder's start of publishing to its end
        time.sleep(0.5)
        c0, t0 = cpu_s(observer_pid), time.monotonic()
        summary = json.loads(feeder.stdout.readline())
        c1, t1 = cpu_s(observer_pid), time.monotonic()
        feeder.wait(30)
        probe.wait(seconds + 45)
    finally:
        for p in (feeder, probe):
            if p is not None:
                stop(p)
    res = json.loads(out.read_text())
    got = res["topics"]["/seca/rise/load_torque"]
    lat_ms = [(r - s) / 1e6 for r, s in zip(got["recv"], got["stamp"], strict=True)]
    diag = res["diag"].get(status_name("observer"), {}).get("last", {})
    received = len(got["stamp"])
    return {
        "rate": rate, "sent": summary["sent"], "received": received,
        "lost": summary["sent"] - received,
        "dropped": int(diag.get("dropped", -1)), "rejected": int(diag.get("samples_rejected", -1)),
        "p50_ms": percentile(lat_ms, 0.50) if lat_ms else float("nan"),
        "p99_ms": percentile(lat_ms, 0.99) if lat_ms else float("nan"),
        "cpu_pct": 100.0 * (c1 - c0) / max(t1 - t0, 1e-9),
        "feeder_max_burst": summary["max_burst"],
        "observer_in_total": int(diag.get("samples_in", -1)),
        "observer_processed_total": int(diag.get("samples_processed", -1)),
    }


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reps", type=int, default=3, help="1 kHz repetitions (at least 1)")
    ap.add_argument("--seconds", type=float, default=8.0, help="feed time of the 1 kHz runs")
    ap.add_argument("--sweep-seconds", type=float, default=4.0, help="0: no rate sweep")
    ap.add_argument("--process-rate", type=float, default=1000.0,
                    help="the observer's process_rate_hz (queue-draining timer) [Hz]")
    ap.add_argument("--feed", type=float, default=None, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.feed is not None:
        return feed(args.feed, args.seconds)
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env = ros_env()
    observer = subprocess.Popen([sys.executable, "-m", "seca_ros.nodes.observer", "--ros-args",
                                 "-p", "diagnostics_period_s:=0.25",
                                 "-p", f"process_rate_hz:={args.process_rate}"], env=env,
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        time.sleep(3.0)  # imports and the numba cache
        with tempfile.TemporaryDirectory() as td:
            tmp = Path(td)
            runs = []
            for i in range(args.reps):
                r = one_run(env, observer.pid, 1000, args.seconds, tmp)
                runs.append(r)
                print(f"1 kHz run {i + 1}: {json.dumps(r)}", flush=True)
            sweep = []
            for rate in RATES if args.sweep_seconds > 0 else ():
                before = runs[-1] if not sweep else sweep[-1]
                r = one_run(env, observer.pid, rate, args.sweep_seconds, tmp)
                # where a loss happened: the observer's input (in) or after it (processed)
                r["observer_in"] = r["observer_in_total"] - before["observer_in_total"]
                r["observer_processed"] = (r["observer_processed_total"]
                                           - before["observer_processed_total"])
                sweep.append(r)
                print(f"sweep {rate} Hz: {json.dumps(r)}", flush=True)
                if r["lost"] or r["dropped"] or r["rejected"]:
                    break
    finally:
        stop(observer)
    med = {k: statistics.median(r[k] for r in runs) for k in ("p50_ms", "p99_ms", "cpu_pct")}
    lossless = [r["rate"] for r in sweep if not (r["lost"] or r["dropped"] or r["rejected"])]
    total_lost = sum(r["lost"] for r in runs)
    print(f"observer node at 1 kHz input, process_rate_hz {args.process_rate:g} "
          f"({args.reps} x {args.seconds:g} s, medians): "
          f"latency stamp->estimate p50 {med['p50_ms']:.2f} ms, p99 {med['p99_ms']:.2f} ms, "
          f"CPU {med['cpu_pct']:.1f} %, lost {total_lost}")
    print(f"highest swept input rate with 0 lost/dropped: "
          f"{max(lossless) if lossless else 0} Hz (swept {', '.join(map(str, RATES))})")
    print(f"targets: p99 <= 2 ms {'met' if med['p99_ms'] <= 2.0 else 'NOT met'}, "
          f">= 5 kHz {'met' if lossless and max(lossless) >= 5000 else 'NOT met'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
