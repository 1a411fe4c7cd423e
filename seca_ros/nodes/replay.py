"""``replay``: republish a bag's messages with their recorded timing.

Reads the bag with :class:`seca_ros.io.bag.BagReader` (no deserialization: the
stored CDR bytes go straight to ``Publisher.publish``, which accepts serialized
messages) and publishes message k at

    t_wall(k) = t_start + (log_time(k) - log_time(first) - start_offset) / rate

where ``t_start`` is the moment every publisher has ``min_subscribers`` matched
subscriptions (bounded by ``wait_for_subscribers_s``). Pacing: ``time.sleep`` to
~1 ms before the target, then a busy-wait, because a plain sleep overshoots by
0.1-1 ms on these machines and at 1 kHz that is the whole budget (p99 |actual -
scheduled| <= 1 ms is the target). The whole bag is loaded first so that no
chunk decompression (milliseconds) happens between two scheduled messages. The
loop runs in the main thread with no executor beside it: a second Python thread
(an executor spinning) takes the GIL for up to its 5 ms switch interval, which
measured as 5-10 ms late bursts. Nothing needs spinning: publishers work without
it and ``/diagnostics`` is published from the loop.

QoS per topic: reliability and durability from the bag's
``offered_qos_profiles`` (reliable, volatile where absent), keep-last 1000.
``publish_clock`` publishes ``/clock`` (rosgraph_msgs/Clock) carrying the bag's
log time at up to ``clock_rate_hz``. At the end the node exits (status 0) or,
with ``loop``, starts over.
"""

from __future__ import annotations

import gc
import os
import sys
import time
from typing import Any

import rclpy
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock

from seca_ros.io import cdr
from seca_ros.io.bag import BagError, BagReader, parse_qos
from seca_ros.nodes.common import (
    DEFAULT_NAMESPACE,
    NodeDiagnostics,
    declare_node_params,
    one_line,
)
from seca_ros.nodes.recorder import check_unknown_overrides, message_class
from seca_ros.params import ParamError

PARAMS: dict[str, tuple[Any, str]] = {
    "bag": ("", "rosbag2 directory or .mcap file to replay (required)"),
    "rate": (1.0, "playback speed factor: 2.0 plays twice as fast"),
    "start_offset_s": (0.0, "skip this much of the bag's beginning [s of log time]"),
    "loop": (False, "start over at the end instead of exiting"),
    "namespace_from": ("/seca", "topic prefix to move (with namespace_to)"),
    "namespace_to": ("", "new prefix for namespace_from; empty: names as recorded"),
    "publish_clock": (False, "publish /clock from the bag's log time"),
    "clock_rate_hz": (100.0, "highest /clock rate [Hz]"),
    "wait_for_subscribers_s": (5.0, "longest wait for every topic to have a subscriber [s]"),
    "min_subscribers": (1, "matched subscriptions each topic waits for (observer + recorder: 2)"),
    "queue_depth": (1000, "keep-last depth of each publisher [messages]"),
    "realtime_priority": (0, "SCHED_FIFO priority 1-99 for the pacing loop; 0: normal"),
}
LIST_PARAMS = {
    "topics": "topics to replay (as recorded); empty: all",
    "exclude": "topics not to replay (as recorded)",
}
SPIN_S = 0.0005  # busy-wait this close to a target: a sleep overshoots ~0.07 ms (p90)


def qos_from_yaml(text: str | list, depth: int) -> QoSProfile:
    """Reliability and durability of the first recorded publisher profile, in any
    form rosbag2 wrote it (:func:`seca_ros.io.bag.parse_qos`: a sequence or its
    YAML string, policy names or the enum integers of metadata version <= 8)."""
    reliability, durability = ReliabilityPolicy.RELIABLE, DurabilityPolicy.VOLATILE
    profiles = parse_qos(text)
    if profiles:
        first = profiles[0]
        if first.get("reliability") == "best_effort":
            reliability = ReliabilityPolicy.BEST_EFFORT
        if first.get("durability") == "transient_local":
            durability = DurabilityPolicy.TRANSIENT_LOCAL
    return QoSProfile(
        reliability=reliability,
        durability=durability,
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
    )


def wait_until(target: float) -> None:
    """Sleep, then spin, until ``time.monotonic() >= target``."""
    while True:
        left = target - time.monotonic()
        if left <= 0:
            return
        if left > SPIN_S:
            time.sleep(left - SPIN_S)


class Replay(Node):
    """Publishes a bag's messages from :meth:`play` (the main thread)."""

    def __init__(self) -> None:
        super().__init__("replay", namespace=DEFAULT_NAMESPACE)
        p = declare_node_params(self, PARAMS)
        for name, description in LIST_PARAMS.items():
            self.declare_parameter(
                name, Parameter.Type.STRING_ARRAY, ParameterDescriptor(description=description)
            )
            try:
                p[name] = list(self.get_parameter(name).value)
            except Exception:  # noqa: BLE001 - not set: rclpy leaves it uninitialised
                p[name] = []
        check_unknown_overrides(self, set(PARAMS) | set(LIST_PARAMS))
        if not p["bag"]:
            raise ParamError("bag: required (the bag directory or .mcap file to replay)")
        if not p["rate"] > 0:
            raise ParamError(f"rate: {p['rate']!r} must be positive")
        for key in ("start_offset_s", "wait_for_subscribers_s"):
            if p[key] < 0:
                raise ParamError(f"{key}: {p[key]!r} must be >= 0")
        if not p["clock_rate_hz"] > 0 or not p["queue_depth"] > 0 or not p["min_subscribers"] > 0:
            raise ParamError("clock_rate_hz, queue_depth and min_subscribers must be positive")
        self.params = p
        try:
            reader = BagReader(p["bag"])
        except BagError as exc:
            raise ParamError(f"bag: {exc}") from exc

        wanted = [
            t
            for t in reader.topics
            if (not p["topics"] or t in p["topics"])
            and t not in p["exclude"]
            and not (p["publish_clock"] and t == "/clock")
        ]
        self._pubs: dict[str, Any] = {}
        for topic in wanted:
            info = reader.topics[topic]
            try:
                cls = message_class(info.msgtype)
            except (ImportError, AttributeError, ValueError):
                self.get_logger().warning(f"{topic}: type {info.msgtype} not installed; skipped")
                continue
            qos = qos_from_yaml(info.qos, p["queue_depth"])
            self._pubs[topic] = self.create_publisher(cls, self._rename(topic), qos)
        self._clock_pub = self.create_publisher(Clock, "/clock", 10) if p["publish_clock"] else None
        offset_ns = int(p["start_offset_s"] * 1e9)
        msgs = [(t, topic, data) for topic, _ty, data, t, _pub in reader.messages(list(self._pubs))]
        for warning in reader.warnings:  # after reading: damage inside chunks shows only then
            self.get_logger().warning(warning)
        if msgs and offset_ns:
            first = msgs[0][0]
            msgs = [m for m in msgs if m[0] - first >= offset_ns]
        self._messages = msgs
        self.published = 0
        self.loops = 0
        self.late_max_s = 0.0
        self.late_1ms = 0  # messages published more than 1 ms after their target
        self._stopped = False
        self.diagnostics = NodeDiagnostics(self, 1.0, values_hook=self._diag_values)
        self.get_logger().info(
            f"replaying {len(msgs)} messages on {len(self._pubs)} topics from {reader.path}"
        )

    def _rename(self, topic: str) -> str:
        src, dst = self.params["namespace_from"].rstrip("/"), self.params["namespace_to"]
        if dst and (topic == src or topic.startswith(src + "/")):
            return dst.rstrip("/") + topic[len(src) :]
        return topic

    def _wait_for_subscribers(self) -> None:
        deadline = time.monotonic() + self.params["wait_for_subscribers_s"]
        pubs = list(self._pubs.values())
        need = int(self.params["min_subscribers"])
        while rclpy.ok() and time.monotonic() < deadline:
            if all(pub.get_subscription_count() >= need for pub in pubs):
                return
            time.sleep(0.01)
        missing = [f"{t} ({pub.get_subscription_count()}/{need})"
                   for t, pub in self._pubs.items() if pub.get_subscription_count() < need]
        if missing:
            self.get_logger().warning(f"starting without subscribers on {', '.join(missing)}")

    def _set_priority(self) -> None:
        """SCHED_FIFO for the pacing loop, if asked and allowed. On a loaded machine
        the scheduler otherwise preempts the replay for 3-10 ms (a time slice),
        bursts that no sleep/busy-wait scheme can hide. The loop sleeps except
        for the last SPIN_S before each message, so it cannot starve the machine."""
        prio = int(self.params["realtime_priority"])
        if prio <= 0:
            return
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(min(prio, 99)))
        except (OSError, AttributeError) as exc:
            self.get_logger().warning(f"realtime_priority {prio} not granted ({exc}); normal")

    def _drain(self, timeout_s: float = 2.0) -> None:
        """Wait (bounded) until reliable subscribers acknowledged everything: leaving
        right after the last publish would drop the messages still in flight."""
        from rclpy.duration import Duration

        deadline = time.monotonic() + timeout_s
        for pub in self._pubs.values():
            left = max(0.0, deadline - time.monotonic())
            try:
                pub.wait_for_all_acked(Duration(nanoseconds=int(left * 1e9)))
            except Exception:  # noqa: BLE001 - best effort publishers, shut-down context
                pass

    def play(self) -> int:
        """Wait for subscribers, publish the bag (again and again with ``loop``).
        Returns the exit status: 0 at the end or after SIGINT/SIGTERM."""
        self._wait_for_subscribers()
        gc.freeze()  # the loaded bag is permanent: no full collection walks it mid-replay
        self._set_priority()
        while rclpy.ok() and not self._stopped:
            self._play_once()
            self.loops += 1
            if not self.params["loop"] or not self._messages:
                break
        self._drain()
        self.diagnostics.publish()
        self.get_logger().info(
            f"published {self.published} messages; {self.late_1ms} more than 1 ms late, "
            f"latest {self.late_max_s * 1e3:.2f} ms"
        )
        return 0

    def _play_once(self) -> None:
        msgs = self._messages
        if not msgs:
            return
        rate = self.params["rate"]
        clock_step = int(1e9 / self.params["clock_rate_hz"])
        clock_pub = self._clock_pub
        pubs = self._pubs
        first = msgs[0][0]
        start = time.monotonic() + 0.05  # margin: the first publishes allocate
        next_diag = start + 1.0
        last_clock = None
        for t, topic, data in msgs:
            target = start + (t - first) / 1e9 / rate
            if target >= next_diag:  # between two messages, ahead of time
                if not rclpy.ok():  # SIGINT/SIGTERM shut the context down
                    self._stopped = True
                    return
                self.diagnostics.publish()
                next_diag = time.monotonic() + 1.0
            wait_until(target)
            if clock_pub is not None and (last_clock is None or t - last_clock >= clock_step):
                clock_pub.publish(cdr.encode_clock(t))
                last_clock = t
            try:
                pubs[topic].publish(data)
            except Exception:  # noqa: BLE001 - context shut down under us by a signal
                if not rclpy.ok():
                    self._stopped = True
                    return
                raise
            late = time.monotonic() - target
            if late > self.late_max_s:
                self.late_max_s = late
            if late > 0.001:
                self.late_1ms += 1
            self.published += 1

    def _diag_values(self) -> list[tuple[str, Any]]:
        self.diagnostics.samples_in = self.published
        return [
            ("messages_published", self.published),
            ("messages_in_bag", len(self._messages)),
            ("loops", self.loops),
            ("late_max_ms", f"{self.late_max_s * 1e3:.3f}"),
            ("late_over_1ms", self.late_1ms),
        ]


def main(args: list[str] | None = None) -> int:
    """Entry point of the ``replay`` console script: init, construct, play, destroy,
    shutdown. No executor (see the module docstring); a bad parameter is one line."""
    rclpy.init(args=args)
    try:
        node = Replay()
    except (ParamError, ValueError, ParameterException) as exc:
        print(f"replay: error: {one_line(exc)}", file=sys.stderr)
        rclpy.try_shutdown()
        return 2
    try:
        return node.play()
    except (KeyboardInterrupt, ExternalShutdownException):
        return 0
    finally:
        node.destroy_node()
        rclpy.try_shutdown()


if __name__ == "__main__":
    raise SystemExit(main())
