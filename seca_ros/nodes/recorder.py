"""``recorder``: write the rig's topics to a rosbag2 (MCAP) bag, losslessly at 1 kHz and beyond.

A thin shell over :class:`seca_ros.io.bag.BagWriter`. Subscriptions are raw
(``raw=True``: the callback gets the CDR bytes, nothing is deserialized) so a
message costs one write into the open chunk; the log time is the receive time.

Which topics. ``topics`` (relative names follow ``__ns``) is subscribed at
start with the contract's types, so a topic whose publisher appears late is
still caught from its first message; with ``record_namespace`` every other
topic discovered under the node's namespace (``/seca/...`` by default) is
added as it appears (graph polled every ``discovery_period_s``).

QoS. Reliable, keep-last ``queue_depth`` (10,000 = 10 s at 1 kHz): a full
garbage collection or a machine stall of ~100 ms must not overflow the queue
(PLATFORM_NOTES.md). A topic whose publishers are all best effort (``/clock``)
gets a best-effort subscription, since a reliable one would never match. The
publishers' offered QoS goes into the bag (``offered_qos_profiles``) so that
``replay`` can offer the same.

Durability. The writer closes a chunk at least every ``flush_period_s``; a
timer flushes while no message arrives. SIGINT/SIGTERM end the spin and
``destroy_node`` (its :meth:`close`) closes the bag (summary, ``metadata.yaml``). SIGKILL loses at
most the last ``flush_period_s``; ``seca reindex`` repairs the rest.

Parameters go under the ``recorder:`` section of a params file (the ``/**``
core section is ignored here); an unknown key or a bad value ends the node
with a one-line error naming the key. An output that cannot be created (under
``/proc``, under a file) is one line and exit status 2; so is a write that fails
while recording (the folder removed, the disk full): the bag is closed as far
as it goes and the node ends.
"""

from __future__ import annotations

import importlib
import sys
import time
from dataclasses import dataclass
from datetime import datetime
from typing import Any

from rclpy.duration import Duration
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    LivelinessPolicy,
    QoSProfile,
    ReliabilityPolicy,
)
from rclpy.task import Future

from seca_ros import topics as T
from seca_ros.errors import OutputDirError, SecaError
from seca_ros.io.bag import BagError, BagWriteError, BagWriter, qos_list_yaml
from seca_ros.nodes.base import SecaNode, steady_clock
from seca_ros.nodes.diagnostics import DIAG_TASKS, ERROR, OK, NodeDiagnostics
from seca_ros.nodes.parameters import NodeSettings, diagnostics_period_field, hardware_id_field
from seca_ros.nodes.qos import relative
from seca_ros.nodes.runtime import run_node
from seca_ros.params import BOOL, CHOICE, INTEGER, NONNEGATIVE, STRING, STRINGS, rule_field

# The contract's topics (INTERFACES.md, seca_ros/topics.py) and their types; relative
# names follow __ns.
CONTRACT_TOPICS: dict[str, str] = {relative(t): msgtype
                                   for t, msgtype in T.CONTRACT_TYPES.items()}

# Latched topics of the contract: subscribed transient-local from the start, so that
# the value published before the recorder joined is recorded too.
TRANSIENT_LOCAL_TOPICS = frozenset({"fused/kiss_point", "truth/kiss_point"})


@dataclass(frozen=True)
class RecorderConfig:
    """The recorder's own parameters."""

    output: str = rule_field(STRING, default="",
                             doc="bag directory to create; empty: rosbag2_<date-time> in the "
                                 "working directory")
    compression: str = rule_field(CHOICE, ("zstd", "lz4", "none"), default="zstd",
                                  doc="chunk compression")
    chunk_size: int = rule_field(INTEGER, unit="bytes", lo=1, hi=2**31 - 1, default=1 << 20,
                                 doc="uncompressed chunk size bound")
    flush_period_s: float = rule_field(unit="s", lo=0.001, hi=3600.0, default=1.0,
                                       doc="longest time a message stays in memory before "
                                           "the disk")
    split_duration_s: float = rule_field(NONNEGATIVE, unit="s", default=0.0,
                                         doc="start a new .mcap after this much log time; "
                                             "0: never")
    split_size_bytes: int = rule_field(INTEGER, unit="bytes", lo=0, default=0,
                                       doc="start a new .mcap beyond this size; 0: never")
    topics: list = rule_field(STRINGS, default=list(CONTRACT_TOPICS),
                              doc="topics recorded from the start (relative names follow "
                                  "__ns)")
    record_namespace: bool = rule_field(BOOL, default=True,
                                        doc="also record every topic discovered under the "
                                            "node namespace")
    queue_depth: int = rule_field(INTEGER, unit="messages", lo=1, hi=1_000_000, default=10000,
                                  doc="keep-last depth of each subscription")
    discovery_period_s: float = rule_field(unit="s", lo=0.01, hi=3600.0, default=0.5,
                                           doc="graph polling period for new topics")
    diagnostics_period_s: float = diagnostics_period_field()
    hardware_id: str = hardware_id_field()


def message_class(msgtype: str) -> type:
    """The rclpy message class of ``pkg/msg/Type``."""
    pkg, _, name = msgtype.split("/")
    return getattr(importlib.import_module(f"{pkg}.msg"), name)


def qos_to_dict(q: QoSProfile) -> dict[str, Any]:
    """One rclpy QoS profile as rosbag2's (v9) offered_qos_profiles entry."""

    def dur(d: Duration) -> dict[str, int]:
        sec, nsec = divmod(int(d.nanoseconds), 1_000_000_000)
        return {"sec": sec, "nsec": nsec}

    return {
        "history": HistoryPolicy(q.history).name.lower(),
        "depth": int(q.depth),
        "reliability": ReliabilityPolicy(q.reliability).name.lower(),
        "durability": DurabilityPolicy(q.durability).name.lower(),
        "deadline": dur(q.deadline),
        "lifespan": dur(q.lifespan),
        "liveliness": LivelinessPolicy(q.liveliness).name.lower(),
        "liveliness_lease_duration": dur(q.liveliness_lease_duration),
        "avoid_ros_namespace_conventions": bool(q.avoid_ros_namespace_conventions),
    }


def open_writer(p: RecorderConfig) -> BagWriter:
    """The bag of ``output`` (default ``rosbag2_<date-time>``), created now."""
    output = p.output or datetime.now().strftime("rosbag2_%Y_%m_%d-%H_%M_%S")
    try:
        return BagWriter(
            output,
            compression=p.compression,
            chunk_size=p.chunk_size,
            flush_period_s=p.flush_period_s,
            split_duration_s=p.split_duration_s or None,
            split_size_bytes=p.split_size_bytes or None,
        )
    except BagError as exc:
        raise OutputDirError(f"output: {exc}") from exc
    except OSError as exc:  # the writer creates the folder: under /proc, under a file
        raise OutputDirError(f"output: cannot create the bag {output}: "
                             f"{exc.strerror or exc}") from None


class RecorderNode(SecaNode):
    """Raw subscriptions written to a :class:`BagWriter`; ``/diagnostics`` at ~1 Hz."""

    NAME = "recorder"
    Config = RecorderConfig

    def __init__(self, settings: NodeSettings, **node_kwargs: Any) -> None:
        # an output that cannot be created: one line, exit 2, before the node exists
        writer = open_writer(settings.config)
        super().__init__(settings, **node_kwargs)
        p = self.cfg
        self.writer = writer
        self._use_sim_time = bool(self.get_parameter("use_sim_time").value)
        self.exit_code = 0
        self.done = Future()
        self._subs: dict[str, Any] = {}
        self._best_effort: set[str] = set()
        self._durable: set[str] = set()  # subscribed transient-local
        self._types: dict[str, str] = {}
        self._fixed = {self.resolve_topic_name(t): CONTRACT_TOPICS.get(t) for t in p.topics}
        ns = self.get_namespace()
        self._prefix = "/" if ns == "/" else ns + "/"
        self._rate_mark = (time.monotonic(), 0)
        self._rates: dict[str, float] = {}
        self._last_counts: dict[str, int] = {}
        latched = {self.resolve_topic_name(t) for t in TRANSIENT_LOCAL_TOPICS}
        for topic, msgtype in self._fixed.items():
            if msgtype is not None:
                self._subscribe(topic, msgtype, durable=topic in latched)
        self._discover()
        self.create_timer(p.discovery_period_s, self._discover, clock=steady_clock())
        self.create_timer(min(0.25, p.flush_period_s / 2), self._flush,
                          clock=steady_clock())
        self.diagnostics = NodeDiagnostics(
            self, DIAG_TASKS["recorder"], p.diagnostics_period_s,
            values_hook=self._diag_values)
        self.get_logger().info(f"recording to {self.writer.path} ({len(self._subs)} topics)")

    # -- subscriptions
    def _qos(self, best_effort: bool, durable: bool = False) -> QoSProfile:
        return QoSProfile(
            reliability=ReliabilityPolicy.BEST_EFFORT
            if best_effort
            else ReliabilityPolicy.RELIABLE,
            history=HistoryPolicy.KEEP_LAST,
            depth=self.cfg.queue_depth,
            durability=DurabilityPolicy.TRANSIENT_LOCAL if durable else DurabilityPolicy.VOLATILE,
        )

    def _subscribe(
        self, topic: str, msgtype: str, best_effort: bool = False, durable: bool = False
    ) -> None:
        try:
            cls = message_class(msgtype)
        except (ImportError, AttributeError, ValueError):
            self.get_logger().warning(f"{topic}: type {msgtype} is not installed; not recorded")
            self._types[topic] = msgtype
            return
        old = self._subs.pop(topic, None)
        if old is not None:
            self.destroy_subscription(old)
        self._types[topic] = msgtype
        self._subs[topic] = self.create_subscription(
            cls, topic, self._callback(topic, msgtype), self._qos(best_effort, durable), raw=True
        )
        self._best_effort.discard(topic)
        self._durable.discard(topic)
        if best_effort:
            self._best_effort.add(topic)
        if durable:
            self._durable.add(topic)

    def _callback(self, topic: str, msgtype: str):
        writer = self.writer
        clock = self.get_clock()
        diag_holder = self
        now_ns = (lambda: clock.now().nanoseconds) if self._use_sim_time else time.time_ns

        def on_message(data: bytes) -> None:
            t = now_ns()
            try:
                conn = writer.topics.get(topic) or writer.add_topic(
                    topic, msgtype, *self._offered_qos(topic))
                writer.write(conn, t, data)
            except (BagWriteError, OSError) as exc:
                self._fail(exc)
                return
            diag = diag_holder.diagnostics
            diag.note_input()          # count and age of the last input on /diagnostics
            diag.processed += 1        # written to the bag

        return on_message

    def _offered_qos(self, topic: str) -> tuple[str, str | None]:
        """The publishers' offered QoS (rosbag2's per-channel YAML) and the type hash
        they announce (RIHS01; ``None``: let the writer take the installed one)."""
        try:
            infos = self.get_publishers_info_by_topic(topic)
        except Exception:  # noqa: BLE001 - graph query failed: record without QoS
            return "", None
        hashes = [str(i.topic_type_hash) for i in infos]
        type_hash = next((h for h in hashes if h.startswith("RIHS01_")), None)
        return qos_list_yaml([qos_to_dict(i.qos_profile) for i in infos]), type_hash

    def _discover(self) -> None:
        for topic, types in self.get_topic_names_and_types():
            if not types:
                continue
            wanted = topic in self._fixed or (
                self.cfg.record_namespace and topic.startswith(self._prefix)
            )
            if not wanted:
                continue
            msgtype = types[0]
            try:
                infos = self.get_publishers_info_by_topic(topic)
            except Exception:  # noqa: BLE001 - graph changed under us: next round
                continue
            best_effort = bool(infos) and all(
                i.qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT for i in infos
            )
            # as rosbag2's adapt_request_to_offers: transient-local when every publisher
            # offers it (latched values are then received), else volatile (matches all)
            durable = (
                all(i.qos_profile.durability == DurabilityPolicy.TRANSIENT_LOCAL for i in infos)
                if infos
                else topic in self._durable
            )
            if topic not in self._types:
                self._subscribe(topic, msgtype, best_effort, durable)
            elif topic in self._subs and (
                (best_effort and topic not in self._best_effort)
                or (not durable and topic in self._durable)
                # to transient-local only before the first message: no duplicate
                or (durable and topic not in self._durable and topic not in self.writer.topics)
            ):
                self._subscribe(topic, self._types[topic], best_effort, durable)

    # -- durability and errors
    def _flush(self) -> None:
        try:
            self.writer.flush_if_due()
        except (BagWriteError, OSError) as exc:
            self._fail(exc)

    def _fail(self, exc: Exception) -> None:
        """A write failed (disk full, folder removed): one line, stop recording, exit 2."""
        if self.exit_code == 0:
            what = exc if isinstance(exc, SecaError) else f"cannot write the bag: {exc}"
            print(f"recorder: error: {what}", file=sys.stderr, flush=True)
            self.diagnostics.set_level(ERROR, str(what))
            self.diagnostics.publish()
            self.exit_code = 2
            for sub in self._subs.values():
                self.destroy_subscription(sub)
            self._subs.clear()
            if not self.done.done():
                self.done.set_result(True)

    def _diag_values(self) -> list[tuple[str, Any]]:
        w = self.writer
        now = time.monotonic()
        t0, _ = self._rate_mark
        dt = max(now - t0, 1e-9)
        self._rate_mark = (now, 0)
        values: list[tuple[str, Any]] = [
            ("bag", str(w.path)),
            ("files", len(w.files)),
            ("messages_written", w.message_count),
            ("bytes_written", sum(w.topic_bytes.values())),
            ("flushes", w.flushes),
            ("errors", w.errors),
            ("topics_subscribed", len(self._subs)),
        ]
        for topic, info in sorted(w.topics.items()):
            last = self._last_counts.get(topic, 0)
            self._last_counts[topic] = info.count
            values.append((f"{topic}.messages", info.count))
            values.append((f"{topic}.rate_hz", f"{(info.count - last) / dt:.1f}"))
            values.append((f"{topic}.bytes", w.topic_bytes[topic]))
        if self.exit_code == 0:
            self.diagnostics.set_level(OK, "recording")
        return values

    def close(self) -> None:
        """Close the bag (summary, metadata.yaml) before leaving the graph."""
        try:
            self.writer.close()
            note = f"closed {self.writer.path}: {self.writer.message_count} messages"
        except (BagError, OSError) as exc:
            if self.exit_code:  # the write failure was reported (one line); same cause
                return
            note = f"cannot close {self.writer.path}: {exc}"
            self.exit_code = 2
        if self.context.ok():
            self.get_logger().info(note)
        else:  # after SIGINT/SIGTERM rclpy is shut down: /rosout is gone
            print(f"[recorder] {note}", file=sys.stderr, flush=True)


def main(args: list[str] | None = None) -> int:
    """Entry point of the ``recorder`` console script (init, construct, spin, destroy,
    shutdown: :func:`seca_ros.nodes.runtime.run_node`)."""
    return run_node(RecorderNode, args, prog="recorder")


if __name__ == "__main__":
    raise SystemExit(main())
