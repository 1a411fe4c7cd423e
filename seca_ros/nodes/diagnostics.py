"""``/diagnostics`` of every node: one ``DiagnosticStatus`` per node, and its helpers."""

from __future__ import annotations

import math
import time
from collections import Counter
from collections.abc import Callable, Mapping
from typing import Any

from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.node import Node

from seca_ros.nodes.base import SecaNode, steady_clock
from seca_ros.nodes.qos import DIAGNOSTICS_QOS, TOPIC_DIAGNOSTICS

# Levels as ints (the message field is a ``byte``: bytes of length 1 in rclpy).
OK = DiagnosticStatus.OK[0]
WARN = DiagnosticStatus.WARN[0]
ERROR = DiagnosticStatus.ERROR[0]


class LoopMonitor:
    """Counts late ticks of a fixed-rate timer (an overrun: interval > 2 periods)."""

    def __init__(self, period_s: float) -> None:
        self.period_s = period_s
        self.overruns = 0
        self.max_interval_s = 0.0
        self._last: float | None = None

    def tick(self) -> None:
        now = time.monotonic()
        if self._last is not None:
            dt = now - self._last
            self.max_interval_s = max(self.max_interval_s, dt)
            if dt > 2.0 * self.period_s:
                self.overruns += 1
        self._last = now


# The task of each node's status, by node name: the status is named
# ``<node name>: <task>`` (status_name), as diagnostic_updater names it.
DIAG_TASKS = {
    "plant_sim": "plant",
    "observer": "estimators",
    "recorder": "recording",
    "replay": "playback",
    "can_bridge": "CAN motor frames",
    "live_view": "live view",
}


def status_name(node_name: str, task: str | None = None) -> str:
    """``"observer: estimators"``: the ``/diagnostics`` status name of a node."""
    return f"{node_name}: {task or DIAG_TASKS[node_name]}"


class NodeDiagnostics:
    """The one diagnostics builder: one ``DiagnosticStatus`` per node on
    ``/diagnostics`` every ``period_s`` (wall clock).

    ``name`` is ``<node name>: <task>`` as diagnostic_updater forms it, and
    ``hardware_id`` the node's ``hardware_id`` parameter (default: the namespace
    without its slash), so several rigs on one network stay apart. The node
    updates the counters from its callbacks (``note_input``, ``processed``,
    ``drop``, ``set_level``); ``values_hook`` adds node-specific key/values (a
    mapping or ``(key, value)`` pairs), ``level_hook`` may set the level just
    before publishing. Standard keys: ``input_rate_hz``, ``last_input_age_s``
    (``inf`` before the first input), ``samples_in``, ``samples_processed``,
    ``dropped``, ``dropped.<reason>``, ``timer_overruns``.
    """

    def __init__(self, node: Node, task: str, period_s: float = 1.0,
                 loop: LoopMonitor | None = None,
                 values_hook: Callable[[], Any] | None = None,
                 level_hook: Callable[[NodeDiagnostics], None] | None = None,
                 hardware_id: str | None = None) -> None:
        self._node = node
        self.name = status_name(node.get_name(), task)
        if hardware_id is None:
            hardware_id = (node.hardware_id() if isinstance(node, SecaNode)
                           else node.get_namespace().strip("/"))
        self.hardware_id = hardware_id
        self.loop = loop
        self.values_hook = values_hook
        self.level_hook = level_hook
        self.samples_in = 0
        self.processed = 0
        self.dropped: Counter[str] = Counter()
        self.level = OK
        self.message = "ok"
        self._last_input: float | None = None
        self._rate_mark = (time.monotonic(), 0)
        self.input_rate_hz = 0.0
        self._pub = node.create_publisher(DiagnosticArray, TOPIC_DIAGNOSTICS, DIAGNOSTICS_QOS)
        self._timer = node.create_timer(period_s, self.publish, clock=steady_clock())

    def note_input(self, n: int = 1) -> None:
        self.samples_in += n
        self._last_input = time.monotonic()

    def drop(self, reason: str, n: int = 1) -> None:
        self.dropped[reason] += n

    def set_level(self, level: int, message: str) -> None:
        self.level, self.message = level, message

    def last_input_age_s(self) -> float:
        """Seconds since the last input (wall clock); inf before the first."""
        return math.inf if self._last_input is None else time.monotonic() - self._last_input

    def build(self) -> DiagnosticArray:
        now = time.monotonic()
        t0, n0 = self._rate_mark
        if now > t0:
            self.input_rate_hz = (self.samples_in - n0) / (now - t0)
        self._rate_mark = (now, self.samples_in)
        if self.level_hook is not None:
            self.level_hook(self)
        values: list[tuple[str, Any]] = [
            ("input_rate_hz", f"{self.input_rate_hz:.1f}"),
            ("last_input_age_s", f"{self.last_input_age_s():.3f}"),
            ("samples_in", self.samples_in),
            ("samples_processed", self.processed),
            ("dropped", sum(self.dropped.values())),
        ]
        values += [(f"dropped.{k}", v) for k, v in sorted(self.dropped.items())]
        if self.loop is not None:
            values += [("timer_overruns", self.loop.overruns),
                       ("timer_max_interval_s", f"{self.loop.max_interval_s:.4f}")]
        if self.values_hook is not None:
            extra = self.values_hook()
            values += list(extra.items() if isinstance(extra, Mapping) else extra)
        return self._array(values)

    def status(self) -> DiagnosticStatus:
        """The status as it would be published now (without moving the rate mark)."""
        mark = self._rate_mark
        try:
            return self.build().status[0]
        finally:
            self._rate_mark = mark

    def _array(self, values: list[tuple[str, Any]]) -> DiagnosticArray:
        status = DiagnosticStatus(level=bytes([self.level]), name=self.name,
                                  message=self.message, hardware_id=self.hardware_id)
        status.values = [KeyValue(key=k, value=str(v)) for k, v in values]
        arr = DiagnosticArray()
        arr.header.stamp = self._node.get_clock().now().to_msg()
        arr.status = [status]
        return arr

    def publish(self) -> None:
        self._pub.publish(self.build())


def level_of(status: DiagnosticStatus) -> int:
    """The level of a status as an int (OK, WARN, ERROR)."""
    lv = status.level
    return lv[0] if isinstance(lv, (bytes, bytearray)) else int(lv)


def diagnostic_values(status: DiagnosticStatus) -> dict[str, str]:
    """``key -> value`` of a status, for tests and the demo's progress bar."""
    return {kv.key: kv.value for kv in status.values}
