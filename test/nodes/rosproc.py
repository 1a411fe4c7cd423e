"""Helper processes for the node tests (run as scripts, never imported by pytest).

``pub``: publishes ``--count`` JointState messages (position[0] = index,
stamp = send time; ``--two-joints``: another joint before ``seca_motor``) at
``--rate`` Hz on ``--topic`` once a subscriber matched.
``sub``: subscribes to ``--topic`` and writes one line per message
(receive time ns, position[0], header stamp ns) to ``--out`` until ``--count``
messages or ``--timeout`` s; prints READY once the subscription exists.
"""

from __future__ import annotations

import argparse
import gc
import math
import os
import sys
import time

import rclpy
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState

from seca_ros.io import cdr

QOS = QoSProfile(
    reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST, depth=10000
)


def pub(args: argparse.Namespace) -> int:
    node = rclpy.create_node("test_pub")
    publisher = node.create_publisher(JointState, args.topic, QOS)
    deadline = time.monotonic() + args.match_timeout
    while publisher.get_subscription_count() < args.subscribers and time.monotonic() < deadline:
        time.sleep(0.01)
    if publisher.get_subscription_count() < args.subscribers:
        print("no subscriber", file=sys.stderr)
        return 3
    time.sleep(args.settle)
    print("PUBLISHING", flush=True)
    gc.freeze()
    period = 1.0 / args.rate if args.rate > 0 else 0.0
    t0 = time.monotonic()
    for k in range(args.count):
        if period:
            target = t0 + k * period
            while True:
                left = target - time.monotonic()
                if left <= 0:
                    break
                if left > 0.0015:
                    time.sleep(left - 0.001)
        if args.two_joints:  # another joint first: seca_motor is found by name
            w = math.sin(0.02 * k)
            data = cdr.encode_joint_state(
                time.time_ns(), "seca_motor", ["other_joint", "seca_motor"],
                [-1.0, float(k)], [5.0, w], [9.0, 0.5 + 0.1 * w]
            )
        else:
            data = cdr.encode_joint_state(
                time.time_ns(), "seca_motor", ["seca_motor"], [float(k)], [0.0], [0.0]
            )
        publisher.publish(data)
    print(f"DONE {args.count} {time.monotonic() - t0:.3f}", flush=True)
    time.sleep(args.linger)
    node.destroy_node()
    return 0


def sub(args: argparse.Namespace) -> int:
    from rclpy.experimental import EventsExecutor

    node = rclpy.create_node("test_sub")
    got: list[tuple[int, bytes]] = []

    def on_msg(data: bytes) -> None:
        got.append((time.time_ns(), data))

    node.create_subscription(JointState, args.topic, on_msg, QOS, raw=True)
    executor = EventsExecutor()
    executor.add_node(node)
    gc.freeze()
    print("READY", flush=True)
    deadline = time.monotonic() + args.timeout
    while len(got) < args.count and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.05)
    with open(args.out, "w") as f:
        for t, data in got:
            js = cdr.decode_joint_state(data)
            f.write(f"{t} {js.position[0]!r} {js.stamp_ns}\n")
    executor.shutdown()
    node.destroy_node()
    return 0


def main() -> int:
    p = argparse.ArgumentParser()
    p.add_argument("mode", choices=["pub", "sub"])
    p.add_argument("--topic", default="/seca/motor/state")
    p.add_argument("--rate", type=float, default=1000.0)
    p.add_argument("--count", type=int, default=1000)
    p.add_argument("--subscribers", type=int, default=1)
    p.add_argument("--match-timeout", type=float, default=15.0)
    p.add_argument("--settle", type=float, default=0.3)
    p.add_argument("--linger", type=float, default=0.5)
    p.add_argument("--timeout", type=float, default=30.0)
    p.add_argument("--out", default="")
    p.add_argument("--two-joints", action="store_true",
                   help="pub: joints [other_joint, seca_motor], ω = sin(0.02 k), u = 0.5 + 0.1 ω")
    p.add_argument("--rt", type=int, default=0, help="SCHED_FIFO priority of the subscriber")
    args = p.parse_args()
    if args.rt:  # before rclpy.init: the DDS receive threads inherit the policy
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(args.rt))
        except OSError as exc:
            print(f"no SCHED_FIFO: {exc}", file=sys.stderr)
    rclpy.init()
    try:
        return pub(args) if args.mode == "pub" else sub(args)
    finally:
        rclpy.try_shutdown()


if __name__ == "__main__":
    sys.exit(main())
