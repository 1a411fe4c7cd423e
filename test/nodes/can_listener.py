"""Test helper, run as its own process: subscribes to ``<ns>/motor/state`` and
``<ns>/reference/clutch`` (the bridge's QoS: reliable, keep-last 1000) and
``/diagnostics`` and prints one JSON
line per message, so the test sees what really went over DDS between processes.
Prints ``{"ready": true}`` once subscribed; exits after ``--timeout`` seconds at
the latest, or on SIGINT/SIGTERM."""

from __future__ import annotations

import argparse
import json
import signal
import sys
import time

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import WrenchStamped
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState


def emit(obj: dict) -> None:
    sys.stdout.write(json.dumps(obj) + "\n")
    sys.stdout.flush()


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--ns", default="/seca")
    ap.add_argument("--timeout", type=float, default=60.0)
    args = ap.parse_args()
    rclpy.init()
    node = Node("can_listener")
    qos = QoSProfile(
        history=HistoryPolicy.KEEP_LAST, depth=1000, reliability=ReliabilityPolicy.RELIABLE
    )

    def on_state(m: JointState) -> None:
        emit(
            {
                "js": [
                    m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec,
                    m.header.frame_id,
                    list(m.name),
                    list(m.position),
                    list(m.velocity),
                    list(m.effort),
                ]
            }
        )

    def on_diag(m: DiagnosticArray) -> None:
        for st in m.status:
            emit(
                {
                    "diag": {
                        "name": st.name,
                        "hardware_id": st.hardware_id,
                        "level": st.level[0] if isinstance(st.level, bytes) else int(st.level),
                        "message": st.message,
                        "values": {kv.key: kv.value for kv in st.values},
                    }
                }
            )

    def on_reference(m: WrenchStamped) -> None:
        emit({"ref": [m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec,
                      m.header.frame_id, m.wrench.torque.z]})

    node.create_subscription(JointState, f"{args.ns}/motor/state", on_state, qos)
    node.create_subscription(WrenchStamped, f"{args.ns}/reference/clutch", on_reference, qos)
    node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, 100)
    try:
        from rclpy.experimental import EventsExecutor

        executor = EventsExecutor()
    except ImportError:
        executor = rclpy.executors.SingleThreadedExecutor()
    executor.add_node(node)
    signal.signal(signal.SIGTERM, lambda *_: rclpy.try_shutdown())
    emit({"ready": True})
    deadline = time.monotonic() + args.timeout
    try:
        while rclpy.ok() and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.1)
    except (KeyboardInterrupt, rclpy.executors.ExternalShutdownException):
        pass
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
