"""Reading a bag (:class:`BagReader`): every readable message of every file.

Reading does not use ``mcap``'s reader: it stops at the first bad byte, while
we want every chunk that survived a crash, a truncated copy or a flipped bit
(:mod:`seca_ros.io.bag.scan`), every ``.mcap`` of the directory whether or not
``metadata.yaml`` lists it (:mod:`seca_ros.io.bag.layout`), and a column-wise
fast path (:meth:`BagReader.joint_states`, :mod:`seca_ros.io.bag.columns`)
that never builds a Python object per message.
"""

from __future__ import annotations

import heapq
import os
from collections.abc import Iterable, Iterator, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from seca_ros.io import cdr
from seca_ros.io.bag import columns
from seca_ros.io.bag.errors import BagError
from seca_ros.io.bag.layout import bag_files
from seca_ros.io.bag.metadata import Connection, parse_qos, qos_list_yaml
from seca_ros.io.bag.records import message_records
from seca_ros.io.bag.scan import Channel, McapFile


class BagMessage(NamedTuple):
    """One message as stored, in the argument order of
    :meth:`~seca_ros.io.bag.BagWriter.write` (``writer.write(*message)`` copies it) and
    of what rosbags' reader yields: its topic's :class:`Connection`, the log time [ns],
    the CDR bytes, the publish time [ns]."""

    connection: Connection
    log_time_ns: int
    data: bytes
    publish_time_ns: int


def count_messages(f: McapFile) -> dict[int, int]:
    """Messages per channel id of a file, by scanning its chunks."""
    counts: dict[int, int] = {}
    for chunk in f.chunks():
        for _t, cid, _s, _p, _d in message_records(chunk.records):
            counts[cid] = counts.get(cid, 0) + 1
    return counts


def new_connection(ch: Channel) -> Connection:
    """A connection for a channel's topic, no messages counted yet."""
    return Connection(ch.topic, ch.msgtype, 0, ch.qos, "cdr",
                      ch.metadata.get("topic_type_hash", ""))


def foreign_warnings(f: McapFile, counts: dict[int, int]) -> list[str]:
    """One warning per channel of ``f`` that is not ROS 2 CDR, with its message count."""
    out = []
    for cid, ch in sorted(f.channels.items()):
        if ch.foreign:
            n = counts.get(cid, 0)
            out.append(
                f"{f.path.name}: channel {ch.topic} ignored ({ch.foreign}, not ROS 2 CDR): "
                f"{n} message{'s' if n != 1 else ''} skipped"
            )
    return out


@dataclass
class ChunkColumns:
    """One MCAP chunk's columns (:meth:`BagReader.chunk_columns`): the motor topic's
    ``(log times, JointStateBatch)`` per channel that has messages there, and each
    stamped topic's
    ``(log times, stamps, values)``; ``offsets``: the motor topic's record offsets per
    channel (:meth:`motor_payloads` decodes them exactly)."""

    chunk: Any
    offsets: list[np.ndarray]
    joint_states: list[tuple[np.ndarray, cdr.JointStateBatch]] = field(default_factory=list)
    stamped: dict[str, tuple[np.ndarray, np.ndarray, np.ndarray]] = field(default_factory=dict)

    def motor_payloads(self) -> list[tuple[int, bytes]]:
        """(log time, CDR payload) of the motor topic's messages in this chunk, in record
        order: the exact (slow) path for payloads the columns marked invalid."""
        offs = [o for o in self.offsets if o.size]
        if not offs:
            return []
        return columns.payloads(self.chunk, np.sort(np.concatenate(offs)))


class BagReader:
    """Read a rosbag2 directory (all its ``.mcap`` files, in split order) or one ``.mcap``.

    ``topics`` maps name to :class:`Connection` (ROS 2 CDR channels only);
    ``warnings`` lists what could not be read or was skipped, one line each,
    naming the file and counting what was lost; :class:`BagError` only when
    nothing is readable.
    """

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)
        found = bag_files(self.path)
        self.paths = found.files
        self.metadata: dict[str, Any] | None = found.metadata
        self.warnings: list[str] = list(found.warnings)
        self.topics: dict[str, Connection] = {}
        self.complete = True  # every file closed properly
        self._files: list[McapFile] = []
        self._pending_warnings: list[McapFile] = []
        for p in self.paths:
            try:
                f = McapFile(p)
            except BagError as exc:
                self.warnings.append(str(exc))
                self.complete = False
                continue
            if not f.has_summary:
                self.complete = False
            if not f.has_summary or f.summary_counts is None:
                f.summary_counts = count_messages(f)
                if not f.has_summary:
                    f.warnings.insert(0, f"{p.name}: no summary (writer did not close it); scanned")
            self._files.append(f)
            self._merge_topics(f)
            self._add_warnings(f.warnings)
            self._add_warnings(foreign_warnings(f, f.summary_counts))
            f.data = b""  # re-read on iteration: keep memory to one file at a time
        if not self._files:
            raise BagError(f"bag {self.path} has no readable file: {'; '.join(self.warnings)}")
        self._qos_from_metadata()
        if not self.complete and not any(t.count for t in self.topics.values()):
            raise BagError(
                f"bag {self.path} has no readable messages"
                + (f": {self.warnings[0]}" if self.warnings else "")
            )

    def _add_warnings(self, warnings: Iterable[str]) -> None:
        for w in warnings:
            if w not in self.warnings:
                self.warnings.append(w)

    def _merge_topics(self, f: McapFile) -> None:
        for cid, ch in f.channels.items():
            if not ch.foreign:
                self._connection(ch).count += (f.summary_counts or {}).get(cid, 0)

    def _connection(self, ch: Channel) -> Connection:
        """The connection of a channel's topic (one for all files and channels of it)."""
        info = self.topics.get(ch.topic)
        if info is None:
            info = self.topics[ch.topic] = new_connection(ch)
        return info

    def _qos_from_metadata(self) -> None:
        """Fill QoS and type hash missing from the channels from ``metadata.yaml``."""
        listed = (self.metadata or {}).get("topics_with_message_count")
        if not isinstance(listed, list):
            return
        for entry in listed:
            meta = entry.get("topic_metadata") if isinstance(entry, dict) else None
            info = self.topics.get(meta.get("name")) if isinstance(meta, dict) else None
            if info is None:
                continue
            if not parse_qos(info.qos):
                profiles = parse_qos(meta.get("offered_qos_profiles"))
                if profiles:
                    info.qos = qos_list_yaml(profiles)
            hash_ = meta.get("type_description_hash")
            if not info.type_description_hash and isinstance(hash_, str):
                info.type_description_hash = hash_

    def _open(self, f: McapFile) -> McapFile:
        """A fresh scan of ``f`` with its bytes loaded; what it finds unreadable
        is added to :attr:`warnings` (a corrupt chunk in a file with a summary
        shows only when read)."""
        g = McapFile(f.path)
        self._pending_warnings.append(g)
        return g

    def _collect_warnings(self) -> None:
        for g in self._pending_warnings:
            self._add_warnings(g.warnings)
        self._pending_warnings.clear()

    @property
    def message_count(self) -> int:
        return sum(t.count for t in self.topics.values())

    def messages(self, topics: Iterable[str] | None = None) -> Iterator[BagMessage]:
        """Yield every message of ``topics`` (names; all if ``None``) as
        :class:`BagMessage` ``(connection, log_time_ns, data, publish_time_ns)`` in
        log-time order (ties keep file order). Chunks are merged as they stream: a
        message is held back only while a later chunk could still start before it.
        Chunks in order (each sorted, none starting before the last one held) pass as
        a list; others are merged through a heap."""
        wanted = None if topics is None else set(topics)
        run: list[BagMessage] = []  # sorted by (log time, file order); run[:at] yielded
        at = 0
        heap: list[tuple[int, int, BagMessage]] = []  # only while chunks overlap
        push, pop = heapq.heappush, heapq.heappop
        order = 0
        for f0 in self._files:
            f = self._open(f0)
            for chunk in f.chunks():
                start = chunk.start_ns
                while at < len(run) and run[at][1] < start:
                    yield run[at]
                    at += 1
                while heap and heap[0][0] < start:
                    yield pop(heap)[2]
                # per chunk: a chunk may define channels
                conns = {cid: self._connection(ch) for cid, ch in f.channels.items()
                         if not ch.foreign and (wanted is None or ch.topic in wanted)}
                batch: list[BagMessage] = []
                in_order, last = True, -1
                for log_t, cid, _seq, pub_t, data in message_records(chunk.records):
                    conn = conns.get(cid)
                    if conn is not None:
                        in_order = in_order and log_t >= last
                        last = log_t
                        batch.append(BagMessage(conn, log_t, data, pub_t))
                if not batch:
                    continue
                if not heap and in_order and (at == len(run) or run[-1][1] <= batch[0][1]):
                    run = run[at:] + batch if at < len(run) else batch
                    at = 0
                    continue
                for m in (*run[at:], *batch):  # file order: the held run came first
                    order += 1
                    push(heap, (m[1], order, m))
                run, at = [], 0
        self._collect_warnings()
        yield from run[at:]
        while heap:
            yield pop(heap)[2]

    def joint_states(
        self, topic: str = "/seca/motor/state", joint: int | str = 0
    ) -> tuple[cdr.JointStateBatch, np.ndarray]:
        """All JointState messages of ``topic`` as columns, plus their log times [ns],
        sorted by log time (:mod:`seca_ros.io.bag.columns`)."""
        batch, log_t, _ = self.run_columns(topic, joint, {})
        return batch, log_t

    def stamped(
        self, fields: Mapping[str, Sequence[int]]
    ) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """Header-then-doubles topics (WrenchStamped, PointStamped) as columns: for each
        topic, the header stamps [ns] and the doubles at ``fields[topic]`` (indexes into
        force + torque, or into point) of every message that decodes, in log-time order
        as :meth:`messages` yields them (:func:`seca_ros.io.cdr.decode_stamped_columns`)."""
        return self.run_columns(None, 0, fields)[2]

    def run_columns(
        self, topic: str | None, joint: int | str, fields: Mapping[str, Sequence[int]]
    ) -> tuple[cdr.JointStateBatch, np.ndarray, dict[str, tuple[np.ndarray, np.ndarray]]]:
        """:meth:`joint_states` of ``topic`` (none if ``None``) and :meth:`stamped` of
        ``fields`` in one pass over the bag: each chunk is decompressed once."""
        js_parts = []
        parts: dict[str, list] = {name: [] for name in fields}
        for got in self.chunk_columns(topic, joint, fields):
            js_parts.extend(got.joint_states)
            for name, part in got.stamped.items():
                parts[name].append(part)
        batch, log_t = columns.concatenate(js_parts, joint)
        # each topic's chunk parts are let go as soon as they are joined
        return batch, log_t, {name: columns.concatenate_stamped(parts.pop(name),
                                                                len(fields[name]))
                              for name in list(parts)}

    def chunk_columns(
        self, topic: str | None, joint: int | str, fields: Mapping[str, Sequence[int]]
    ) -> Iterator[ChunkColumns]:
        """:meth:`run_columns` one MCAP chunk at a time, in file order (bounded memory:
        ``seca analyze`` of a bag of any length, :func:`seca_ros.io.session.iter_run_chunks`)."""
        if topic is not None:
            info = self.topics.get(topic)
            if info is None:
                raise BagError(f"bag {self.path} has no topic {topic}")
            if info.msgtype != "sensor_msgs/msg/JointState":
                raise BagError(
                    f"topic {topic} has type {info.msgtype}, not sensor_msgs/msg/JointState")
        counts = {}
        for name in fields:
            info = self.topics.get(name)
            if info is None:
                raise BagError(f"bag {self.path} has no topic {name}")
            if info.msgtype not in cdr.STAMPED_DOUBLES:
                raise BagError(f"topic {name} has type {info.msgtype}, not one of "
                               f"{', '.join(cdr.STAMPED_DOUBLES)}")
            counts[name] = cdr.STAMPED_DOUBLES[info.msgtype]
        # per double count: every field any topic of that count wants, decoded once
        union = {c: sorted({i for n, k in counts.items() if k == c for i in fields[n]})
                 for c in set(counts.values())}
        where = {n: [union[counts[n]].index(i) for i in fields[n]] for n in fields}
        for f0 in self._files:
            f = self._open(f0)
            for chunk in f.chunks():
                chans = {cid: ch.topic for cid, ch in f.channels.items() if not ch.foreign
                         and (ch.topic == topic or ch.topic in fields)}
                if not chans:
                    continue
                offsets = columns.channel_offsets(chunk, chans)
                mine: dict[str, list[np.ndarray]] = {}
                out = ChunkColumns(chunk, [])
                for cid, name in chans.items():
                    if name == topic:
                        out.offsets.append(offsets[cid])
                        got = columns.chunk_joint_states(chunk, offsets[cid], joint)
                        if got is not None:
                            out.joint_states.append(got)
                    else:
                        mine.setdefault(name, []).append(offsets[cid])
                by_count: dict[int, list[str]] = {}
                for name in mine:
                    by_count.setdefault(counts[name], []).append(name)
                for count, names in by_count.items():
                    # a topic's channels in record order, as messages() yields them
                    offs = [o[0] if len(o) == 1 else np.sort(np.concatenate(o))
                            for o in (mine[n] for n in names)]
                    decoded = columns.chunk_stamped(chunk, offs, count, union[count])
                    for name, got in zip(names, decoded, strict=True):
                        if got is not None:
                            out.stamped[name] = (got[0], got[1], got[2][:, where[name]])
                yield out
        self._collect_warnings()

    def __enter__(self) -> BagReader:
        return self

    def __exit__(self, *exc: object) -> None:
        pass
