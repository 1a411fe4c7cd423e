"""What each part of the live view costs, and whom: a publisher of 11 topics, a relay.

One publisher process sends ``--rate`` WrenchStamped/s in total, round robin over 11
topics (stamp = publish time, torque.z = its index per topic), with the rig's stream QoS
(reliable, keep last 1,000); one relay process takes them. Parts, one run each:

- ``alone``: the publisher with no subscriber (its own cost);
- ``rclpy``: raw subscriptions (``raw=True``) on the EventsExecutor, reliable, nothing else;
- ``rclpy best effort``: the same subscriptions best effort;
- ``rclpy, thread niced``: ``rclpy`` with the process at nice 0 and only its executor
  thread at ``--nice`` (DDS's receiving threads keep 0);
- ``rclpy + log``: reliable, and each message logged to a foxglove-sdk ``Channel`` of a
  context without a server;
- ``live_view + client``: the real node (``topics:=`` the 11) and this script's
  WebSocket client (``bench_live_view.py --client``) subscribed to every channel;
- ``stalled, reliable`` / ``stalled, best effort``: ``rclpy`` with the relay stopped
  (SIGSTOP) for ``--stall`` s in the window, as a relay starved by the scheduler.

Figures per part over a 10 s window: publisher CPU and the duration of its ``publish()``
calls (p50, p99, max), relay CPU and CPU per message, messages received / sent, lag
publish -> relay (p50/p99) or publish -> client. The relay and the client at ``--nice``.

    .venv/bin/python bench/bench_live_view_parts.py [--rate 11000] [--reps 1]

Medians over the repetitions; every process is bounded in time.
"""

from __future__ import annotations

import argparse
import json
import os
import signal
import statistics
import struct
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
from bench_live_view import wait_port  # this script's folder: the rig bench beside it

from seca_ros.procs import cpu_seconds
from seca_ros.procs import stop_process as stop

REPO = Path(__file__).resolve().parent.parent
LIVE_BENCH = REPO / "bench" / "bench_live_view.py"
PARAMS = REPO / "config" / "seca_params.yaml"
STAMP = struct.Struct("<iI")
N_TOPICS = 11
TOPICS = [f"/bench/parts/t{i}" for i in range(N_TOPICS)]
SETTLE_S = 4.0      # [s] the publisher waits for discovery before it sends
WINDOW_S = 10.0     # [s] of sending measured, after 2 s of sending
PARTS = {  # name -> (relay kind, best effort, stall)
    "alone": (None, False, False),
    "rclpy": ("rclpy", False, False),
    "rclpy, thread niced": ("rclpy-thread", False, False),
    "rclpy best effort": ("rclpy", True, False),
    "rclpy + log": ("log", False, False),
    "live_view + client": ("live_view", False, False),
    "stalled, reliable": ("rclpy", False, True),
    "stalled, best effort": ("rclpy", True, True),
}


def ros_env() -> dict[str, str]:
    env = dict(os.environ)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env.setdefault("ROS_DOMAIN_ID", str(101 + os.getpid() % 40))
    env["PYTHONUNBUFFERED"] = "1"
    return env


def stamp_ns(data: bytes) -> int:
    """The header stamp of a CDR WrenchStamped (after the 4-byte encapsulation)."""
    sec, nsec = STAMP.unpack_from(data, 4)
    return sec * 1_000_000_000 + nsec


# --- helper processes --------------------------------------------------------------

def publish(rate: float, seconds: float) -> int:
    """``rate`` messages/s over TOPICS; prints sent and the publish() durations."""
    import gc

    import rclpy
    from geometry_msgs.msg import WrenchStamped

    from seca_ros.io.cdr import encode_wrench_stamped
    from seca_ros.nodes.qos import STREAM_QOS

    rclpy.init()
    node = rclpy.create_node("bench_parts_publisher")
    pubs = [node.create_publisher(WrenchStamped, t, STREAM_QOS) for t in TOPICS]
    gc.freeze()
    time.sleep(SETTLE_S)
    durations = np.zeros(int(rate * seconds) + N_TOPICS, dtype=np.int64)
    t0 = time.monotonic()
    k = 0
    while (now := time.monotonic() - t0) < seconds:
        due = min(int(now * rate) + 1, len(durations))
        while k < due:
            msg = encode_wrench_stamped(time.time_ns(), "bench", (0.0, 0.0, 0.0),
                                        (0.0, 0.0, float(k // N_TOPICS)))
            a = time.perf_counter_ns()
            pubs[k % N_TOPICS].publish(msg)
            durations[k] = time.perf_counter_ns() - a
            k += 1
        time.sleep(0.001)
    d = durations[:k] / 1e3
    print(json.dumps({"sent": k, "publish_p50_us": float(np.percentile(d, 50)),
                      "publish_p99_us": float(np.percentile(d, 99)),
                      "publish_max_us": float(d.max())}), flush=True)
    time.sleep(1.0)
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


def relay(kind: str, best_effort: bool, thread_nice: int) -> int:
    """Raw subscriptions on TOPICS (EventsExecutor as the nodes use it); with ``log``
    each message also goes to a foxglove-sdk channel. Ends on SIGINT, prints counts."""
    import gc

    import rclpy
    from geometry_msgs.msg import WrenchStamped
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    from rclpy.task import Future

    from seca_ros.nodes.runtime import make_executor

    rclpy.init()
    node = rclpy.create_node("bench_parts_relay")
    if thread_nice:  # this thread only: DDS's own threads keep the process's niceness
        os.setpriority(os.PRIO_PROCESS, threading.get_native_id(), thread_nice)
    executor = make_executor()
    executor.add_node(node)
    qos = QoSProfile(reliability=ReliabilityPolicy.BEST_EFFORT if best_effort
                     else ReliabilityPolicy.RELIABLE,
                     history=HistoryPolicy.KEEP_LAST, depth=10000)
    logs = [None] * N_TOPICS
    if kind == "log":
        import foxglove

        context = foxglove.Context()
        schema = foxglove.Schema(name="geometry_msgs/msg/WrenchStamped", encoding="ros2msg",
                                 data=b"")
        logs = [foxglove.Channel(t, message_encoding="cdr", schema=schema,
                                 context=context).log for t in TOPICS]
    received: list[tuple[int, bytes]] = []
    keep = received.append
    subs = []
    for topic, log in zip(TOPICS, logs, strict=True):
        def on_message(data: bytes, log=log) -> None:
            rx = time.time_ns()
            if log is not None:
                log(data, log_time=rx)
            keep((rx, data[:12]))
        subs.append(node.create_subscription(WrenchStamped, topic, on_message, qos, raw=True))
    gc.freeze()
    stopped: list[int] = []
    signal.signal(signal.SIGINT, lambda *_: stopped.append(1))
    print("READY", flush=True)
    never = Future()
    while not stopped:
        executor.spin_until_future_complete(never, timeout_sec=0.1)
    lag = np.asarray([rx - stamp_ns(head) for rx, head in received]) / 1e6
    print(json.dumps({"received": len(received),
                      "lag_p50_ms": float(np.percentile(lag, 50)) if len(lag) else None,
                      "lag_p99_ms": float(np.percentile(lag, 99)) if len(lag) else None}),
          flush=True)
    return 0


# --- one part ----------------------------------------------------------------------

def one_part(name: str, rate: float, stall_s: float, nice: list[str], tmp: Path) -> dict:
    kind, best_effort, stall = PARTS[name]
    env = ros_env()
    procs: dict[str, subprocess.Popen] = {}
    res: dict = {"part": name}
    client_out = tmp / f"client_{time.monotonic_ns()}.npz"
    try:
        if kind == "rclpy-thread":  # the process at 0, its executor thread at nice
            procs["relay"] = subprocess.Popen(
                [sys.executable, __file__, "--relay", kind, "--thread-nice",
                 nice[-1] if nice else "0", *(["--best-effort"] if best_effort else [])],
                env=env, stdout=subprocess.PIPE, text=True)
            assert procs["relay"].stdout.readline().strip() == "READY"
        elif kind in ("rclpy", "log"):
            procs["relay"] = subprocess.Popen(
                [*nice, sys.executable, __file__, "--relay", kind,
                 *(["--best-effort"] if best_effort else [])],
                env=env, stdout=subprocess.PIPE, text=True)
            assert procs["relay"].stdout.readline().strip() == "READY"
        elif kind == "live_view":
            log = tmp / "live_view.log"
            procs["relay"] = subprocess.Popen(
                [*nice, sys.executable, "-m", "seca_ros.nodes.live_view", "--ros-args",
                 "--params-file", str(PARAMS), "-p", "port:=0", "-p", "parameter_node:=''",
                 "-p", f"topics:=[{','.join(TOPICS)}]", "-p", "discovery_period_s:=0.2"],
                env=env, stdout=log.open("w"), stderr=subprocess.STDOUT)
            port = wait_port(log, procs["relay"])
        procs["publisher"] = subprocess.Popen(
            [sys.executable, __file__, "--publish", str(rate), "--seconds",
             str(WINDOW_S + 4.0)], env=env, stdout=subprocess.PIPE, text=True)
        if kind == "live_view":
            procs["client"] = subprocess.Popen(
                [*nice, sys.executable, str(LIVE_BENCH), "--client", str(port), "--seconds",
                 str(SETTLE_S + WINDOW_S + 6.0), "--out", str(client_out)],
                env=env, stdout=subprocess.PIPE, text=True)
        time.sleep(SETTLE_S + 2.0)
        c0, t0 = {k: cpu_seconds(p.pid) for k, p in procs.items()}, time.monotonic()
        if stall:
            time.sleep(1.0)
            os.kill(procs["relay"].pid, signal.SIGSTOP)
            time.sleep(stall_s)
            os.kill(procs["relay"].pid, signal.SIGCONT)
        time.sleep(max(0.0, WINDOW_S - (time.monotonic() - t0)))
        dt = time.monotonic() - t0
        res["cpu_pct"] = {k: 100.0 * (cpu_seconds(p.pid) - c0[k]) / dt
                          for k, p in procs.items()}
        res["load"] = os.getloadavg()[0]
        res.update(json.loads(procs["publisher"].stdout.readline()))
        procs["publisher"].wait(30)
        time.sleep(1.0)
        if kind in ("rclpy", "rclpy-thread", "log"):
            procs["relay"].send_signal(signal.SIGINT)
            res.update(json.loads(procs["relay"].communicate(timeout=60)[0].splitlines()[-1]))
        elif kind == "live_view":
            assert procs["client"].stdout.readline().strip() == "STOPPING"
            procs["relay"].send_signal(signal.SIGINT)
            procs["relay"].wait(30)
            procs["client"].wait(60)
            data = np.load(client_out)
            rows = np.concatenate([data[f] for f in data.files if f.startswith("times:")])
            lag = (rows[:, 2] - rows[:, 0]) / 1e6
            res.update(received=len(rows), lag_p50_ms=float(np.percentile(lag, 50)),
                       lag_p99_ms=float(np.percentile(lag, 99)))
    finally:
        for p in reversed(list(procs.values())):
            stop(p)
    if "relay" in res["cpu_pct"]:
        # CPU per message handled: the relay's CPU over the window at the sending rate
        res["relay_us_per_msg"] = 1e4 * res["cpu_pct"]["relay"] / rate
    return res


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rate", type=float, default=11000.0, help="messages/s in total")
    ap.add_argument("--reps", type=int, default=1)
    ap.add_argument("--stall", type=float, default=3.0, help="relay stopped this long [s]")
    ap.add_argument("--nice", type=int, default=0,
                    help="niceness of the relay and the client (default 0, as launched)")
    ap.add_argument("--part", action="append", choices=list(PARTS), default=None)
    ap.add_argument("--publish", type=float, default=None, help=argparse.SUPPRESS)
    ap.add_argument("--seconds", type=float, default=0.0, help=argparse.SUPPRESS)
    ap.add_argument("--relay", default=None, help=argparse.SUPPRESS)
    ap.add_argument("--best-effort", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--thread-nice", type=int, default=0, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.publish is not None:
        return publish(args.publish, args.seconds)
    if args.relay is not None:
        return relay(args.relay, args.best_effort, args.thread_nice)
    nice = ["nice", "-n", str(args.nice)] if args.nice else []
    runs: dict[str, list[dict]] = {p: [] for p in (args.part or PARTS)}
    load_start = os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as td:
        for _ in range(args.reps):
            for part in runs:
                r = one_part(part, args.rate, args.stall, nice, Path(td))
                runs[part].append(r)
                print(json.dumps(r), flush=True)

    def med(rs: list[dict], get) -> float:
        vals = [get(r) for r in rs]
        vals = [v for v in vals if v is not None]
        return statistics.median(vals) if vals else float("nan")

    print(f"{args.rate:,.0f} msgs/s over {N_TOPICS} topics, relay and client at nice "
          f"{args.nice}, {args.reps} reps (medians); 1-min load average {load_start:.1f} at "
          f"the start, {os.getloadavg()[0]:.1f} at the end, on {os.cpu_count()} cores")
    print(f"{'part':22s} {'pub CPU':>8s} {'publish p50/p99/max µs':>24s} {'relay CPU':>9s} "
          f"{'µs/msg':>7s} {'client':>7s} {'received/sent':>15s} {'lag p50/p99 ms':>16s} "
          f"{'load':>5s}")
    for part, rs in runs.items():
        relay_cpu = med(rs, lambda r: r["cpu_pct"].get("relay"))
        print(f"{part:22s} {med(rs, lambda r: r['cpu_pct']['publisher']):7.0f}% "
              f"{med(rs, lambda r: r['publish_p50_us']):8.0f}/"
              f"{med(rs, lambda r: r['publish_p99_us']):6.0f}/"
              f"{med(rs, lambda r: r['publish_max_us']):8.0f} "
              f"{relay_cpu:8.0f}% {med(rs, lambda r: r.get('relay_us_per_msg')):7.1f} "
              f"{med(rs, lambda r: r['cpu_pct'].get('client')):6.0f}% "
              f"{med(rs, lambda r: r.get('received', 0) / r['sent']):15.4f} "
              f"{med(rs, lambda r: r.get('lag_p50_ms')):7.1f}/"
              f"{med(rs, lambda r: r.get('lag_p99_ms')):8.1f} "
              f"{med(rs, lambda r: r['load']):5.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
