"""``replay``: republish a bag's messages with their recorded timing.

Reads the bag with :class:`seca_ros.io.bag.BagReader` (no deserialization: the
stored CDR bytes go straight to ``Publisher.publish``, which accepts serialized
messages) and publishes message k at

    t_wall(k) = t_start + (log_time(k) - log_time(first) - start_offset) / rate

where ``t_start`` is the moment every publisher has ``min_subscribers`` matched
subscriptions (bounded by ``wait_for_subscribers_s``). Pacing: ``time.sleep`` to
~0.5 ms before the target, then a busy-wait, because a plain sleep overshoots by
0.1-1 ms on these machines and at 1 kHz that is the whole budget (p99 |actual -
scheduled| <= 1 ms is the target); the schedule is
:class:`seca_ros.sources.pacing.Paced`'s. The whole bag is loaded first so that no
chunk decompression (milliseconds) happens between two scheduled messages.

The node runs on the common runtime (:func:`seca_ros.nodes.runtime.run_node`) in
the main thread, with no second Python thread (an executor spinning in another
thread takes the GIL for up to its 5 ms switch interval, measured as 5-10 ms late
bursts): the runtime calls :meth:`ReplayNode.step`, which publishes every message
due within :data:`seca_ros.nodes.runtime.STEP_MARGIN_S` and returns the time to the
next one; the runtime spins the executor in that gap (parameter services,
``/diagnostics``), never across a message's target. In a dense bag (no gap of
that size) the step itself publishes ``/diagnostics`` when due and returns at
least every :data:`~seca_ros.nodes.runtime.SPIN_SLICE_S`, so a signal is seen.

QoS per topic: reliability and durability from the bag's
``offered_qos_profiles`` (reliable, volatile where absent), keep-last 1000.
``publish_clock`` publishes ``/clock`` (rosgraph_msgs/Clock) carrying the bag's
log time at up to ``clock_rate_hz``. At the end the node exits (status 0) or,
with ``loop``, starts over.
"""

from __future__ import annotations

import os
import time
from dataclasses import dataclass
from operator import itemgetter
from typing import Any

from rclpy.duration import Duration
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock

from seca_ros.errors import ParamError
from seca_ros.io import cdr
from seca_ros.io.bag import BagReader, parse_qos
from seca_ros.nodes.base import SecaNode
from seca_ros.nodes.diagnostics import DIAG_TASKS, NodeDiagnostics
from seca_ros.nodes.parameters import NodeSettings, diagnostics_period_field, hardware_id_field
from seca_ros.nodes.qos import CLOCK_QOS, TOPIC_CLOCK
from seca_ros.nodes.recorder import message_class
from seca_ros.nodes.runtime import SPIN_SLICE_S, STEP_MARGIN_S, run_node
from seca_ros.params import BOOL, INTEGER, NONNEGATIVE, STRING, STRINGS, rule_field
from seca_ros.sources.pacing import Paced


@dataclass(frozen=True)
class ReplayConfig:
    """replay's own parameters."""

    bag: str = rule_field(STRING, default="",
                          doc="rosbag2 directory or .mcap file to replay (required)")
    rate: float = rule_field(unit="1", lo=1e-3, hi=1e3, default=1.0,
                             doc="playback speed factor: 2.0 plays twice as fast")
    start_offset_s: float = rule_field(NONNEGATIVE, unit="s", default=0.0,
                                       doc="skip this much of the bag's beginning (log time)")
    loop: bool = rule_field(BOOL, default=False, doc="start over at the end instead of exiting")
    namespace_from: str = rule_field(STRING, default="/seca",
                                     doc="topic prefix to move (with namespace_to)")
    namespace_to: str = rule_field(STRING, default="",
                                   doc="new prefix for namespace_from; empty: names as recorded")
    publish_clock: bool = rule_field(BOOL, default=False,
                                     doc="publish /clock from the bag's log time")
    clock_rate_hz: float = rule_field(unit="Hz", lo=0.1, hi=100_000.0, default=100.0,
                                      doc="highest /clock rate")
    wait_for_subscribers_s: float = rule_field(NONNEGATIVE, unit="s", default=5.0,
                                               doc="longest wait for every topic to have a "
                                                   "subscriber")
    min_subscribers: int = rule_field(INTEGER, unit="1", lo=1, default=1,
                                      doc="matched subscriptions each topic waits for "
                                          "(observer + recorder: 2)")
    queue_depth: int = rule_field(INTEGER, unit="messages", lo=1, hi=1_000_000, default=1000,
                                  doc="keep-last depth of each publisher")
    realtime_priority: int = rule_field(INTEGER, unit="1", lo=0, hi=99, default=0,
                                        doc="SCHED_FIFO priority 1-99 for the pacing loop; "
                                            "0: normal")
    topics: list = rule_field(STRINGS, default=[],
                              doc="topics to replay (as recorded); empty: all")
    exclude: list = rule_field(STRINGS, default=[], doc="topics not to replay (as recorded)")
    diagnostics_period_s: float = diagnostics_period_field()
    hardware_id: str = hardware_id_field()

    def check(self) -> None:
        if not self.bag:
            raise ParamError("bag: required (the bag directory or .mcap file to replay)")


SUBSCRIBER_POLL_S = 0.01  # graph polling while waiting for subscribers [s]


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


class ReplayNode(SecaNode):
    """Publishes a bag's messages from :meth:`step` (the main thread)."""

    NAME = "replay"
    Config = ReplayConfig

    def __init__(self, settings: NodeSettings, **node_kwargs: Any) -> None:
        p = settings.config
        # the whole bag, read before the node exists: a bag that cannot be read (a
        # BagError, bad input) is one line, exit 2
        reader = BagReader(p.bag)
        wanted = [
            t
            for t in reader.topics
            if (not p.topics or t in p.topics)
            and t not in p.exclude
            and not (p.publish_clock and t == TOPIC_CLOCK)
        ]
        classes: dict[str, type] = {}
        missing: list[str] = []
        for topic in wanted:
            try:
                classes[topic] = message_class(reader.topics[topic].msgtype)
            except (ImportError, AttributeError, ValueError):
                missing.append(topic)
        offset_ns = int(p.start_offset_s * 1e9)
        msgs = [(t, c.topic, data) for c, t, data, _pub in reader.messages(list(classes))]
        if msgs and offset_ns:
            first = msgs[0][0]
            msgs = [m for m in msgs if m[0] - first >= offset_ns]
        super().__init__(settings, **node_kwargs)
        for topic in missing:
            self.get_logger().warning(f"{topic}: type {reader.topics[topic].msgtype} not "
                                      f"installed; skipped")
        self._pubs: dict[str, Any] = {
            topic: self.create_publisher(cls, self._rename(topic),
                                         qos_from_yaml(reader.topics[topic].qos, p.queue_depth))
            for topic, cls in classes.items()}
        self._clock_pub = (self.create_publisher(Clock, TOPIC_CLOCK, CLOCK_QOS)
                           if p.publish_clock else None)
        for warning in reader.warnings:  # after reading: damage inside chunks shows only then
            self.get_logger().warning(warning)
        self._messages = msgs
        self._paced = Paced(msgs, itemgetter(0), p.rate)
        self.published = 0
        self.loops = 0
        self.late_max_s = 0.0
        self.late_1ms = 0  # messages published more than 1 ms after their target
        self.exit_code = 0
        # state of step(): waiting for subscribers -> playing -> finished
        self._state = "waiting"
        self._wait_deadline = time.monotonic() + p.wait_for_subscribers_s
        self._last_clock: int | None = None
        self._next_diag = time.monotonic() + p.diagnostics_period_s
        self._clock_step = int(1e9 / p.clock_rate_hz)
        self.diagnostics = NodeDiagnostics(
            self, DIAG_TASKS["replay"], p.diagnostics_period_s,
            values_hook=self._diag_values)
        self.get_logger().info(
            f"replaying {len(msgs)} messages on {len(self._pubs)} topics from {reader.path}"
        )

    def _rename(self, topic: str) -> str:
        src, dst = self.cfg.namespace_from.rstrip("/"), self.cfg.namespace_to
        if dst and (topic == src or topic.startswith(src + "/")):
            return dst.rstrip("/") + topic[len(src) :]
        return topic

    def _subscribers_ready(self) -> bool:
        need = self.cfg.min_subscribers
        if all(pub.get_subscription_count() >= need for pub in self._pubs.values()):
            return True
        if time.monotonic() < self._wait_deadline:
            return False
        missing = [f"{t} ({pub.get_subscription_count()}/{need})"
                   for t, pub in self._pubs.items() if pub.get_subscription_count() < need]
        self.get_logger().warning(f"starting without subscribers on {', '.join(missing)}")
        return True

    def _set_priority(self) -> None:
        """SCHED_FIFO for the pacing loop, if asked and allowed. On a loaded machine
        the scheduler otherwise preempts the replay for 3-10 ms (a time slice),
        bursts that no sleep/busy-wait scheme can hide. The loop sleeps except
        for the last pacing.SPIN_S before each message, so it cannot starve the machine."""
        prio = self.cfg.realtime_priority
        if prio <= 0:
            return
        try:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(prio))
        except (OSError, AttributeError) as exc:
            self.get_logger().warning(f"realtime_priority {prio} not granted ({exc}); normal")

    def _drain(self, timeout_s: float = 2.0) -> None:
        """Wait (bounded) until reliable subscribers acknowledged everything: leaving
        right after the last publish would drop the messages still in flight."""
        deadline = time.monotonic() + timeout_s
        for pub in self._pubs.values():
            left = max(0.0, deadline - time.monotonic())
            pub.wait_for_all_acked(Duration(nanoseconds=int(left * 1e9)))

    def step(self) -> float | None:
        """The runtime's work slice: wait for subscribers, then publish every message
        whose target is within STEP_MARGIN_S. Returns the seconds until the next
        target (the runtime spins the executor meanwhile), None when finished."""
        if self._state == "waiting":
            if not self._subscribers_ready():
                return SUBSCRIBER_POLL_S
            self._set_priority()
            self._state = "playing"
            self._last_clock = None
        paced = self._paced
        margin = STEP_MARGIN_S
        # back to the runtime at least every slice (signals), even in a dense bag
        slice_end = time.monotonic() + SPIN_SLICE_S
        while (left := paced.time_left()) is not None:
            if left > margin:
                return left
            now = time.monotonic()
            if now >= self._next_diag:  # ahead of this message's target: no timer needed
                self.diagnostics.publish()
                self._next_diag = now + self.cfg.diagnostics_period_s
            if now >= slice_end:
                return 0.0
            target, (t, topic, data) = next(paced)     # waits the last < margin
            self._publish(target, t, topic, data)
        self.loops += 1
        if self.cfg.loop and self._messages:
            paced.restart()
            self._last_clock = None
            return 0.0
        self._finish()
        return None

    def _publish(self, target: float, t: int, topic: str, data: bytes) -> None:
        clock_pub = self._clock_pub
        if clock_pub is not None and (self._last_clock is None
                                      or t - self._last_clock >= self._clock_step):
            clock_pub.publish(cdr.encode_clock(t))
            self._last_clock = t
        self._pubs[topic].publish(data)
        late = time.monotonic() - target
        if late > self.late_max_s:
            self.late_max_s = late
        if late > 0.001:
            self.late_1ms += 1
        self.published += 1

    def _finish(self) -> None:
        """At the end, or when stopped by a signal: drain, last diagnostics, summary."""
        if self._state == "finished":
            return
        self._state = "finished"
        self._drain()
        self.diagnostics.publish()
        self.get_logger().info(
            f"published {self.published} messages; {self.late_1ms} more than 1 ms late, "
            f"latest {self.late_max_s * 1e3:.2f} ms"
        )

    def close(self) -> None:
        if self.context.ok():
            self._finish()  # stopped by a signal mid-bag: still drain and report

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
    """Entry point of the ``replay`` console script (the common runtime; see the module
    docstring for why the work runs in :meth:`ReplayNode.step`)."""
    return run_node(ReplayNode, args, prog="replay")


if __name__ == "__main__":
    raise SystemExit(main())
