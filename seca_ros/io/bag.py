"""rosbag2 bags (a directory with ``metadata.yaml`` and ``<name>_<i>.mcap`` files), no rclpy.

:class:`BagWriter` and :class:`BagReader` are symmetric: what one writes the
other reads back byte for byte, and ``rosbags``, ``mcap-ros2-support``,
Foxglove and ``ros2 bag`` read it too.

Writing follows rosbag2 of Jazzy with its MCAP storage plugin: MCAP profile
``ros2``, one schema per type (encoding ``ros2msg``, text from
:mod:`seca_ros.io.msgdefs`), channels with message encoding ``cdr`` and the
``offered_qos_profiles`` metadata (a YAML string), log time = receive time,
and a ``metadata.yaml`` of version 9 written on every split and on close.

Durability: chunks (``mcap.Writer``, zstd/lz4/none) are closed and handed to
the OS at least every ``flush_period_s``, so a recorder killed with SIGKILL
loses at most about that much. Such a file has no summary; :class:`BagReader`
scans it record by record, and :func:`reindex` rewrites it complete so that
tools that need the summary (``rosbags``) open it again.

Reading does not use ``mcap``'s reader: it stops at the first bad byte, while
we want every chunk that survived a crash, a truncated copy or a flipped bit,
and a column-wise fast path (:meth:`BagReader.joint_states`) that never builds
a Python object per message.
"""

from __future__ import annotations

import errno
import heapq
import itertools
import os
import struct
import time
import zlib
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml
from mcap.records import MessageIndex
from mcap.writer import CompressionType, Writer

from seca_ros import __version__
from seca_ros.errors import SecaError
from seca_ros.io import cdr
from seca_ros.io.msgdefs import full_definition, normalize_type

MCAP_MAGIC = b"\x89MCAP0\r\n"
PROFILE = "ros2"
LIBRARY = f"seca_ros {__version__} (mcap-python writer)"
METADATA_VERSION = 9
ROS_DISTRO = "jazzy"
# rmw's "infinite" duration as rosbag2 writes it: INT64_MAX ns split into sec/nsec
_INFINITE = {"sec": 9223372036, "nsec": 854775807}
_COMPRESSION = {
    "zstd": CompressionType.ZSTD,
    "lz4": CompressionType.LZ4,
    "none": CompressionType.NONE,
    "": CompressionType.NONE,
}

_U16 = struct.Struct("<H")
_U32 = struct.Struct("<I")
_U64 = struct.Struct("<Q")
_REC = struct.Struct("<BQ")  # opcode, record length
_MSG = struct.Struct("<HIQQ")  # channel id, sequence, log time, publish time
_MSG_RECORD = struct.Struct("<BQHIQQ")  # a whole Message record header: opcode .. publish time
_CHUNK = struct.Struct("<QQQI")  # start, end, uncompressed size, uncompressed crc
_FOOTER = struct.Struct("<QQI")

OP_HEADER, OP_FOOTER, OP_SCHEMA, OP_CHANNEL, OP_MESSAGE, OP_CHUNK = 1, 2, 3, 4, 5, 6
OP_MESSAGE_INDEX, OP_STATISTICS, OP_DATA_END = 7, 11, 15


class BagError(SecaError):
    """Unusable bag or bad use of the API; ``str()`` is one line. Bad input
    (:class:`seca_ros.errors.SecaError`): one line and exit 2 in the CLI and the nodes."""


class BagWriteError(BagError):
    """Writing failed; the chunks written before the failure stay readable."""


class DiskFullError(BagWriteError):
    """The file system is full (ENOSPC)."""


def qos_profile_yaml(
    *,
    reliability: str = "reliable",
    durability: str = "volatile",
    history: str = "keep_last",
    depth: int = 10,
    count: int = 1,
) -> str:
    """``offered_qos_profiles`` as rosbag2 (metadata version 9) writes it: a YAML list
    of ``count`` identical publisher profiles, policy names in lower case,
    durations as sec/nsec with rmw's infinite value."""
    profile = {
        "history": history,
        "depth": int(depth),
        "reliability": reliability,
        "durability": durability,
        "deadline": dict(_INFINITE),
        "lifespan": dict(_INFINITE),
        "liveliness": "automatic",
        "liveliness_lease_duration": dict(_INFINITE),
        "avoid_ros_namespace_conventions": False,
    }
    return qos_list_yaml([profile] * count)


def qos_list_yaml(profiles: list[dict[str, Any]]) -> str:
    """Serialize a list of QoS dicts the way yaml-cpp does (block style, no trailing newline)."""
    if not profiles:
        return ""
    return yaml.safe_dump(list(profiles), sort_keys=False, default_flow_style=False).rstrip("\n")


DEFAULT_QOS = qos_profile_yaml()


@dataclass
class TopicInfo:
    """One topic of a bag: ROS type (``pkg/msg/Type``), message count, QoS YAML string."""

    name: str
    msgtype: str
    count: int = 0
    qos: str = ""
    serialization_format: str = "cdr"
    type_description_hash: str = ""


@dataclass
class _FileStats:
    path: str
    count: int = 0
    start_ns: int | None = None
    end_ns: int | None = None

    def add(self, t: int) -> None:
        self.count += 1
        if self.start_ns is None or t < self.start_ns:
            self.start_ns = t
        if self.end_ns is None or t > self.end_ns:
            self.end_ns = t


def _metadata_dict(
    topics: Iterable[TopicInfo], files: list[_FileStats], custom: dict[str, str] | None = None
) -> dict[str, Any]:
    """``metadata.yaml``'s content as rosbag2 of Jazzy writes it (version 9)."""
    starts = [f.start_ns for f in files if f.start_ns is not None]
    ends = [f.end_ns for f in files if f.end_ns is not None]
    start = min(starts) if starts else 0
    duration = max(ends) - start if ends else 0
    return {
        "rosbag2_bagfile_information": {
            "version": METADATA_VERSION,
            "storage_identifier": "mcap",
            "duration": {"nanoseconds": int(duration)},
            "starting_time": {"nanoseconds_since_epoch": int(start)},
            "message_count": int(sum(f.count for f in files)),
            "topics_with_message_count": [
                {
                    "topic_metadata": {
                        "name": t.name,
                        "type": t.msgtype,
                        "serialization_format": t.serialization_format,
                        "offered_qos_profiles": t.qos,
                        "type_description_hash": t.type_description_hash,
                    },
                    "message_count": int(t.count),
                }
                for t in topics
            ],
            "compression_format": "",
            "compression_mode": "",
            "relative_file_paths": [f.path for f in files],
            "files": [
                {
                    "path": f.path,
                    "starting_time": {"nanoseconds_since_epoch": int(f.start_ns or 0)},
                    "duration": {"nanoseconds": int((f.end_ns or 0) - (f.start_ns or 0))},
                    "message_count": int(f.count),
                }
                for f in files
            ],
            "custom_data": dict(custom) if custom else None,
            "ros_distro": ROS_DISTRO,
        }
    }


def _write_metadata_yaml(directory: Path, meta: dict[str, Any]) -> None:
    """Atomically replace ``metadata.yaml`` (a crash never leaves half a file)."""
    tmp = directory / "metadata.yaml.tmp"
    tmp.write_text(yaml.safe_dump(meta, sort_keys=False, default_flow_style=False), "utf-8")
    tmp.replace(directory / "metadata.yaml")


# ---------------------------------------------------------------------- writer


class _CountingFile:
    """Unbuffered file for ``mcap.Writer``: counts bytes (``tell``) and turns ENOSPC
    into :class:`DiskFullError`. Unbuffered because the writer already hands over
    whole chunks, and so that a flush really reaches the OS."""

    def __init__(self, raw: Any, path: Path) -> None:
        self.raw = raw
        self.path = path
        self.count = 0

    def write(self, data: bytes | bytearray | memoryview) -> int:
        view = memoryview(data)
        try:
            while view:
                n = self.raw.write(view)
                if n is None:  # non-blocking raw file: retry
                    continue
                self.count += n
                view = view[n:]
        except OSError as exc:
            if exc.errno == errno.ENOSPC:
                raise DiskFullError(
                    f"disk full writing {self.path} after {self.count} bytes; "
                    "the chunks written so far remain readable"
                ) from exc
            raise BagWriteError(f"cannot write {self.path}: {exc.strerror or exc}") from exc
        return len(data)

    def tell(self) -> int:
        return self.count

    def flush(self) -> None:
        flush = getattr(self.raw, "flush", None)
        if flush is not None:
            flush()

    def close(self) -> None:
        self.raw.close()


class _FastMessageIndex(MessageIndex):
    """A MessageIndex written with one ``struct.pack`` (mcap's: two calls per message)."""

    def write(self, stream: Any) -> None:
        n = len(self.records)
        stream.start_record(OP_MESSAGE_INDEX)
        stream.write(struct.pack(f"<HI{2 * n}Q", self.channel_id, 16 * n,
                                 *itertools.chain.from_iterable(self.records)))  # fmt: skip
        stream.finish_record()


class _FastWriter(Writer):
    """``mcap.Writer`` whose :meth:`add_message` appends a message to the open chunk
    as one packed header plus the payload.

    Why: ``mcap``'s own path builds a ``Message`` object and writes it with eight
    small writes and a seek back to patch the length: :meth:`BagWriter.write` took
    about 10 µs a message with it, 3-4 µs with this one (the recorder process: about
    25 -> 19 µs of CPU a message at 30-40k msgs/s, bench/bench_recorder.py). Same
    bytes, same message index, same statistics (a test compares the files byte for
    byte). It reaches into the writer's private state (mcap 1.x);
    :data:`_WRITER_CLASS` falls back to the plain writer when that is not there.
    """

    def add_message(
        self, channel_id: int, log_time: int, data: bytes, publish_time: int, sequence: int = 0
    ) -> None:
        st = self._Writer__statistics
        cb = self._Writer__chunk_builder
        if st.message_count == 0 or log_time < st.message_start_time:
            st.message_start_time = log_time
        if log_time > st.message_end_time:
            st.message_end_time = log_time
        st.channel_message_counts[channel_id] += 1
        st.message_count += 1
        if cb.num_messages == 0 or log_time < cb.message_start_time:
            cb.message_start_time = log_time
        if log_time > cb.message_end_time:
            cb.message_end_time = log_time
        index = cb.message_indices.get(channel_id)
        if index is None:
            index = cb.message_indices[channel_id] = _FastMessageIndex(channel_id, [])
        buf = cb.record_writer._buffer
        offset = buf.tell()
        index.records.append((log_time, offset))
        cb.num_messages += 1
        buf.write(
            _MSG_RECORD.pack(
                OP_MESSAGE, 22 + len(data), channel_id, sequence, log_time, publish_time
            )
        )
        buf.write(data)
        if offset + 31 + len(data) > self._Writer__chunk_size:
            self._Writer__maybe_finalize_chunk()


def _fast_writer_works() -> bool:
    """Whether this ``mcap`` has the private state :class:`_FastWriter` relies on."""
    import io

    try:
        w = _FastWriter(io.BytesIO(), chunk_size=1 << 20, compression=CompressionType.NONE)
        cb = w._Writer__chunk_builder
        w._Writer__statistics.channel_message_counts  # noqa: B018 - attribute probes
        w._Writer__maybe_finalize_chunk  # noqa: B018
        return (
            w._Writer__chunk_size == 1 << 20
            and hasattr(cb.record_writer._buffer, "tell")
            and isinstance(cb.message_indices, dict)
            and cb.num_messages == 0
        )
    except (AttributeError, TypeError):
        return False


_WRITER_CLASS = _FastWriter if _fast_writer_works() else Writer


def _default_opener(path: Path) -> Any:
    return open(path, "xb", buffering=0)


@dataclass
class _OpenFile:
    stats: _FileStats
    stream: _CountingFile
    writer: Writer
    channels: dict[str, int] = field(default_factory=dict)
    schemas: dict[str, int] = field(default_factory=dict)


class BagWriter:
    """Write a rosbag2 directory of MCAP files from serialized (CDR) messages.

    Times are integer nanoseconds. ``chunk_size`` [bytes] bounds a chunk before
    compression; ``flush_period_s`` [s] bounds how long a message can sit in
    memory; ``split_duration_s`` [s of log time] and ``split_size_bytes`` start a
    new ``<name>_<i>.mcap`` file. ``opener`` (for tests) opens a file for binary
    writing.
    """

    def __init__(
        self,
        path: str | os.PathLike[str],
        compression: str = "zstd",
        chunk_size: int = 1 << 20,
        flush_period_s: float = 1.0,
        split_duration_s: float | None = None,
        split_size_bytes: int | None = None,
        opener: Any = None,
    ) -> None:
        if compression not in _COMPRESSION:
            raise BagError(f"compression {compression!r} is not one of zstd, lz4, none")
        if not chunk_size > 0:
            raise BagError(f"chunk_size {chunk_size} must be positive")
        if not flush_period_s > 0:
            raise BagError(f"flush_period_s {flush_period_s} must be positive")
        if split_duration_s is not None and not split_duration_s > 0:
            raise BagError(f"split_duration_s {split_duration_s} must be positive")
        if split_size_bytes is not None and not split_size_bytes > 0:
            raise BagError(f"split_size_bytes {split_size_bytes} must be positive")
        self.path = Path(path)
        if self.path.exists() and (
            not self.path.is_dir()
            or (self.path / "metadata.yaml").exists()
            or any(self.path.glob("*.mcap"))
        ):
            raise BagError(f"bag {self.path} already exists")
        self.path.mkdir(parents=True, exist_ok=True)
        self.compression = compression
        self.chunk_size = int(chunk_size)
        self.flush_period_s = float(flush_period_s)
        self._split_ns = None if split_duration_s is None else int(split_duration_s * 1e9)
        self._split_bytes = split_size_bytes
        self._opener = opener or _default_opener
        self.topics: dict[str, TopicInfo] = {}
        self.topic_bytes: dict[str, int] = {}
        self.files: list[_FileStats] = []
        self.flushes = 0
        self.errors = 0
        self._file: _OpenFile | None = None
        self._split_due = False
        self._failed: BagWriteError | None = None
        self._closed = False
        self._last_flush = time.monotonic()
        self._sequence: dict[str, int] = {}

    # -- files
    def _open_next(self) -> _OpenFile:
        name = f"{self.path.name}_{len(self.files)}.mcap"
        file_path = self.path / name
        stream = _CountingFile(self._opener(file_path), file_path)
        writer = _WRITER_CLASS(
            stream, chunk_size=self.chunk_size, compression=_COMPRESSION[self.compression]
        )
        stats = _FileStats(name)
        self.files.append(stats)
        self._file = _OpenFile(stats, stream, writer)
        self._guard(writer.start, PROFILE, LIBRARY)
        for info in self.topics.values():
            self._register(self._file, info)
        return self._file

    def _register(self, f: _OpenFile, info: TopicInfo) -> None:
        sid = f.schemas.get(info.msgtype)
        if sid is None:
            text = full_definition(info.msgtype).encode("utf-8")
            sid = f.schemas[info.msgtype] = self._guard(
                f.writer.register_schema, info.msgtype, "ros2msg", text
            )
        f.channels[info.name] = self._guard(
            f.writer.register_channel,
            info.name,
            "cdr",
            sid,
            {"offered_qos_profiles": info.qos, "topic_type_hash": info.type_description_hash},
        )

    def _finish_file(self) -> None:
        f, self._file = self._file, None
        if f is None:
            return
        try:
            meta = yaml.safe_dump(
                _metadata_dict(self.topics.values(), self.files)["rosbag2_bagfile_information"],
                sort_keys=False,
            )
            f.writer.add_metadata(
                "rosbag2", {"serialized_metadata": meta, "ROS_DISTRO": ROS_DISTRO}
            )
            f.writer.finish()
        finally:
            f.stream.close()
        self.flushes += 1
        self._last_flush = time.monotonic()

    def _guard(self, fn: Any, *args: Any) -> Any:
        if self._failed is not None:
            raise self._failed
        try:
            return fn(*args)
        except (BagWriteError, OSError) as exc:
            raise self._record_failure(exc) from exc

    def _record_failure(self, exc: Exception) -> BagWriteError:
        """Remember the first write failure (every later call raises it) and count it."""
        if not isinstance(exc, BagWriteError):
            exc = BagWriteError(f"cannot write bag {self.path}: {exc}")
        self._failed = exc
        self.errors += 1
        return exc

    # -- API
    def add_topic(self, topic: str, msgtype: str, qos_yaml: str | None = None) -> None:
        """Declare a topic before writing to it. ``msgtype`` is ``pkg/msg/Type``;
        ``qos_yaml`` the publishers' offered QoS (rosbag2's YAML string)."""
        if self._closed:
            raise BagError(f"bag {self.path} is closed")
        msgtype = normalize_type(msgtype)
        old = self.topics.get(topic)
        if old is not None:
            if old.msgtype != msgtype:
                raise BagError(f"topic {topic} already has type {old.msgtype}, not {msgtype}")
            return
        full_definition(msgtype)  # fail here, not at the first message, on an unknown type
        info = TopicInfo(topic, msgtype, 0, DEFAULT_QOS if qos_yaml is None else qos_yaml)
        self.topics[topic] = info
        self.topic_bytes[topic] = 0
        self._sequence[topic] = 0
        if self._file is not None:
            self._register(self._file, info)

    def write(
        self,
        topic: str,
        data: bytes,
        log_time_ns: int,
        publish_time_ns: int | None = None,
    ) -> None:
        """Append one serialized message; ``log_time_ns`` is the receive time [ns]."""
        if self._failed is not None:
            raise self._failed
        info = self.topics.get(topic)
        if info is None:
            if self._closed:
                raise BagError(f"bag {self.path} is closed")
            raise BagError(f"topic {topic} was not added to bag {self.path}")
        f = self._file
        if f is None:
            if self._closed:
                raise BagError(f"bag {self.path} is closed")
            f = self._open_next()
        elif self._split_due or (
            self._split_ns is not None
            and f.stats.start_ns is not None
            and log_time_ns - f.stats.start_ns >= self._split_ns
        ):
            self._split_due = False
            self._guard(self._finish_file)
            self._write_metadata()
            f = self._open_next()
        seq = self._sequence[topic] = self._sequence[topic] + 1
        try:  # _guard inlined: this is the per-message path
            f.writer.add_message(
                f.channels[topic],
                log_time_ns,
                data,
                log_time_ns if publish_time_ns is None else publish_time_ns,
                seq & 0xFFFFFFFF,
            )
        except (BagWriteError, OSError) as exc:  # inline, not _guard: the per-message path
            raise self._record_failure(exc) from exc
        info.count += 1
        self.topic_bytes[topic] += len(data)
        stats = f.stats
        stats.count += 1
        if stats.start_ns is None or log_time_ns < stats.start_ns:
            stats.start_ns = log_time_ns
        if stats.end_ns is None or log_time_ns > stats.end_ns:
            stats.end_ns = log_time_ns
        if self._split_bytes is not None and f.stream.count >= self._split_bytes:
            self._split_due = True  # rotate at the next message: no empty trailing file
        if time.monotonic() - self._last_flush >= self.flush_period_s:
            self.flush()

    def flush(self) -> None:
        """Close the open chunk and hand it to the OS (readable after a crash)."""
        self._last_flush = time.monotonic()
        if self._file is not None:
            self._guard(self._file.writer.flush)
            self.flushes += 1

    def flush_if_due(self) -> bool:
        """Flush when ``flush_period_s`` has passed since the last one; for a timer
        of the caller, so that data also reaches the disk when messages stop."""
        if self._file is not None and time.monotonic() - self._last_flush >= self.flush_period_s:
            self.flush()
            return True
        return False

    def _write_metadata(self) -> None:
        _write_metadata_yaml(self.path, _metadata_dict(self.topics.values(), self.files))

    def close(self) -> None:
        """Finish the open file (summary, footer) and write ``metadata.yaml``.

        After a write error the file is closed without a summary (``reindex``
        repairs it) and the error is raised again."""
        if self._closed:
            return
        self._closed = True
        failed = self._failed
        if failed is None:
            try:
                self._finish_file()
            except BagWriteError as exc:
                failed = exc
        elif self._file is not None:
            try:
                self._file.stream.close()
            except OSError:
                pass
            self._file = None
        try:
            self._write_metadata()
        except OSError as exc:
            if failed is None:
                raise BagWriteError(f"cannot write {self.path / 'metadata.yaml'}: {exc}") from exc
        if failed is not None:
            raise failed

    @property
    def message_count(self) -> int:
        return sum(t.count for t in self.topics.values())

    def __enter__(self) -> BagWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


# ---------------------------------------------------------------------- reader


@dataclass
class _Channel:
    id: int
    topic: str
    msgtype: str
    qos: str
    schema_id: int
    metadata: dict[str, str]


@dataclass
class _Chunk:
    """One readable chunk: its decompressed records and, if present, message indexes."""

    start_ns: int
    end_ns: int
    records: bytes
    compression: str
    indexes: dict[int, bytes] = field(default_factory=dict)
    index_complete: bool = False  # the indexes list every message of the chunk


def _read_string(buf: bytes | memoryview, pos: int) -> tuple[str, int]:
    (n,) = _U32.unpack_from(buf, pos)
    pos += 4
    if pos + n > len(buf):
        raise ValueError("string runs past its record")
    return bytes(buf[pos : pos + n]).decode("utf-8"), pos + n


def _read_map(buf: bytes | memoryview, pos: int) -> tuple[dict[str, str], int]:
    (n,) = _U32.unpack_from(buf, pos)
    pos += 4
    end = pos + n
    out = {}
    while pos < end:
        k, pos = _read_string(buf, pos)
        v, pos = _read_string(buf, pos)
        out[k] = v
    return out, end


def _decompress(kind: str, data: bytes | memoryview, size: int) -> bytes:
    if kind == "":
        return bytes(data)
    if kind == "zstd":
        import zstandard

        return zstandard.ZstdDecompressor().decompress(bytes(data), max_output_size=size)
    if kind == "lz4":
        import lz4.frame

        return lz4.frame.decompress(bytes(data))
    raise ValueError(f"unknown chunk compression {kind!r}")


class _McapFile:
    """Record-level scan of one MCAP file that survives truncation and corruption."""

    def __init__(self, path: Path) -> None:
        self.path = path
        try:
            self.data = path.read_bytes()
        except OSError as exc:
            raise BagError(f"cannot read {path}: {exc.strerror or exc}") from exc
        if not self.data.startswith(MCAP_MAGIC):
            raise BagError(f"{path} is not an MCAP file")
        self.schemas: dict[int, tuple[str, str, bytes]] = {}  # id -> (name, encoding, text)
        self.channels: dict[int, _Channel] = {}
        self.profile = ""
        self.library = ""
        self.warnings: list[str] = []
        self.lost_bytes = 0
        self.summary_counts: dict[int, int] | None = None
        self.has_summary = self._read_summary()

    # -- summary (present when the writer closed the file)
    def _read_summary(self) -> bool:
        d = self.data
        tail = len(MCAP_MAGIC) + 9 + _FOOTER.size
        if len(d) < len(MCAP_MAGIC) + tail or not d.endswith(MCAP_MAGIC):
            return False
        fpos = len(d) - tail
        if d[fpos] != OP_FOOTER:
            return False
        summary_start, _, _ = _FOOTER.unpack_from(d, fpos + 9)
        if summary_start == 0:
            return True  # a complete file without summary section
        if not len(MCAP_MAGIC) <= summary_start <= fpos:
            return False
        try:
            for op, body, _ in self._records(summary_start, fpos, top=False):
                if op == OP_SCHEMA:
                    self._schema(body)
                elif op == OP_CHANNEL:
                    self._channel(body)
                elif op == OP_STATISTICS:
                    (n,) = _U32.unpack_from(body, 42)
                    counts = {}
                    for k in range(46, 46 + n, 10):
                        counts[_U16.unpack_from(body, k)[0]] = _U64.unpack_from(body, k + 2)[0]
                    self.summary_counts = counts
        except (ValueError, struct.error, UnicodeDecodeError):
            self.schemas.clear()
            self.channels.clear()
            self.summary_counts = None
            return False
        return True

    def _records(
        self, start: int, end: int, top: bool = True
    ) -> Iterator[tuple[int, memoryview, int]]:
        """Top-level records in [start, end); on a broken record, warn and resync at
        the next plausible chunk."""
        d = self.data
        mv = memoryview(d)
        pos = start
        while pos < end:
            if pos + 9 > end:
                self._lose(pos, end, "an incomplete record header")
                return
            op, ln = _REC.unpack_from(d, pos)
            body_end = pos + 9 + ln
            if body_end > end or op == 0:
                if not top:
                    raise ValueError("record runs past its section")
                nxt = self._next_chunk(pos + 1, end)
                self._lose(pos, nxt, "a truncated or corrupt record")
                pos = nxt
                continue
            yield op, mv[pos + 9 : body_end], pos
            if op == OP_DATA_END and top:
                return
            pos = body_end

    def _lose(self, start: int, end: int, what: str) -> None:
        if end > start:
            self.lost_bytes += end - start
            self.warnings.append(
                f"{self.path.name}: {end - start} bytes lost at offset {start} ({what})"
            )

    def _next_chunk(self, pos: int, end: int) -> int:
        """Offset of the next record that parses as a chunk header, else ``end``."""
        d = self.data
        while True:
            pos = d.find(b"\x06", pos, end)
            if pos < 0 or pos + 9 + 40 > end:
                return end
            ln = _U64.unpack_from(d, pos + 1)[0]
            if pos + 9 + ln <= end and ln >= 40:
                (clen,) = _U32.unpack_from(d, pos + 9 + 28)
                if clen <= 4:
                    comp = d[pos + 9 + 32 : pos + 9 + 32 + clen]
                    if comp in (b"", b"zstd", b"lz4"):
                        rlen = _U64.unpack_from(d, pos + 9 + 32 + clen)[0]
                        if rlen == ln - 40 - clen:
                            return pos
            pos += 1

    def _schema(self, body: memoryview) -> None:
        (sid,) = _U16.unpack_from(body, 0)
        name, p = _read_string(body, 2)
        enc, p = _read_string(body, p)
        (n,) = _U32.unpack_from(body, p)
        self.schemas[sid] = (name, enc, bytes(body[p + 4 : p + 4 + n]))

    def _channel(self, body: memoryview) -> None:
        cid, sid = struct.unpack_from("<HH", body, 0)
        topic, p = _read_string(body, 4)
        _enc, p = _read_string(body, p)
        meta, p = _read_map(body, p)
        msgtype = normalize_type(self.schemas[sid][0]) if sid in self.schemas else ""
        self.channels[cid] = _Channel(
            cid, topic, msgtype, meta.get("offered_qos_profiles", ""), sid, meta
        )

    # -- data section
    def chunks(self) -> Iterator[_Chunk]:
        """Every readable chunk in file order, its schemas and channels registered;
        messages outside chunks come as pseudo-chunks of up to 4096 records."""
        pending: _Chunk | None = None
        loose: list[bytes] = []
        for op, body, pos in self._records(len(MCAP_MAGIC), len(self.data)):
            try:
                if op == OP_MESSAGE_INDEX and pending is not None:
                    (cid,) = _U16.unpack_from(body, 0)
                    pending.indexes[cid] = bytes(body[2:])
                    continue
                if pending is not None:
                    self._chunk_meta(pending)
                    yield pending
                    pending = None
                if op == OP_CHUNK:
                    pending = self._chunk(body)
                elif op == OP_HEADER:
                    self.profile, p = _read_string(body, 0)
                    self.library, _ = _read_string(body, p)
                elif op == OP_SCHEMA:
                    self._schema(body)
                elif op == OP_CHANNEL:
                    self._channel(body)
                elif op == OP_MESSAGE:
                    loose.append(_REC.pack(op, len(body)) + bytes(body))
                    if len(loose) >= 4096:
                        yield self._loose_chunk(loose)
                        loose = []
            except (ValueError, struct.error, UnicodeDecodeError, KeyError) as exc:
                self._lose(pos, pos + 9 + len(body), f"an unreadable record: {exc}")
        if pending is not None:
            self._chunk_meta(pending)
            yield pending
        if loose:
            yield self._loose_chunk(loose)

    def _loose_chunk(self, records: list[bytes]) -> _Chunk:
        times = [_MSG.unpack_from(r, 9)[2] for r in records]
        return _Chunk(min(times), max(times), b"".join(records), "")

    def _chunk(self, body: memoryview) -> _Chunk:
        start, end, usize, crc = _CHUNK.unpack_from(body, 0)
        comp, p = _read_string(body, 28)
        (rlen,) = _U64.unpack_from(body, p)
        raw = body[p + 8 : p + 8 + rlen]
        try:
            records = _decompress(comp, raw, usize)
        except Exception as exc:  # noqa: BLE001 - any codec error means this chunk is lost
            raise ValueError(f"chunk does not decompress ({exc})") from None
        if len(records) != usize or (crc and zlib.crc32(records) != crc):
            raise ValueError("chunk fails its CRC")
        return _Chunk(start, end, records, comp)

    def _chunk_meta(self, chunk: _Chunk) -> None:
        """Register the schema and channel records of a chunk (they may sit anywhere
        in it: a topic added mid-chunk). With message indexes the non-message
        records are found as the gaps between indexed messages, with numpy, so
        only those few are parsed in Python."""
        buf = chunk.records
        regions: list[tuple[int, int]] | None = None
        if chunk.indexes:
            offs = [_index_offsets(idx) for idx in chunk.indexes.values()]
            if all(o is not None for o in offs):
                allo = np.sort(np.concatenate(offs)) if offs else np.zeros(0, np.int64)
                arr = np.frombuffer(buf, np.uint8)
                if allo.size and allo[-1] + 9 <= len(buf) and (arr[allo] == OP_MESSAGE).all():
                    ends = allo + 9 + _gather_u64(arr, allo + 1).astype(np.int64)
                    starts = np.concatenate(([0], ends))
                    stops = np.concatenate((allo, [len(buf)]))
                    gap = np.flatnonzero(starts < stops)
                    regions = list(zip(starts[gap].tolist(), stops[gap].tolist(), strict=True))
        indexed = regions is not None
        if regions is None:
            regions = [(0, len(buf))]
        mv = memoryview(buf)
        unindexed = 0
        for pos, stop in regions:
            while pos + 9 <= stop:
                op, ln = _REC.unpack_from(buf, pos)
                if op == OP_SCHEMA:
                    self._schema(mv[pos + 9 : pos + 9 + ln])
                elif op == OP_CHANNEL:
                    self._channel(mv[pos + 9 : pos + 9 + ln])
                elif op == OP_MESSAGE:
                    unindexed += 1
                pos += 9 + ln
        # a file cut inside the index records after a chunk leaves some channels unindexed
        chunk.index_complete = indexed and unindexed == 0


_IDX_DTYPE = np.dtype([("t", "<u8"), ("o", "<u8")])


def _index_offsets(idx: bytes) -> np.ndarray | None:
    """Record offsets listed in a MessageIndex body (after the channel id)."""
    if len(idx) < 4:
        return None
    (n,) = _U32.unpack_from(idx, 0)
    if n % 16 or 4 + n > len(idx):
        return None
    return np.frombuffer(idx, _IDX_DTYPE, n // 16, 4)["o"].astype(np.int64)


def _rows(arr: np.ndarray, offs: np.ndarray, width: int) -> np.ndarray:
    """``arr[o : o + width]`` for every offset, as one (n, width) uint8 array.
    A sliding-window view indexed on its first axis copies whole rows; an
    (n, width) fancy index would first build n * width int64 indices."""
    windows = np.lib.stride_tricks.as_strided(
        arr, shape=(arr.size - width + 1, width), strides=(1, 1), writeable=False
    )
    return windows[offs]


def _gather_u64(arr: np.ndarray, offs: np.ndarray) -> np.ndarray:
    """Little-endian uint64 at each byte offset of ``arr`` (unaligned gather)."""
    return _rows(arr, offs, 8).view("<u8")[:, 0]


def _chunk_messages(chunk: _Chunk) -> Iterator[tuple[int, int, int, int, bytes]]:
    """(log time, channel id, sequence, publish time, data) of every message record."""
    buf = chunk.records
    n = len(buf)
    pos = 0
    rec = _REC.unpack_from
    msg = _MSG.unpack_from
    while pos + 9 <= n:
        op, ln = rec(buf, pos)
        end = pos + 9 + ln
        if end > n:
            return
        if op == OP_MESSAGE:
            cid, seq, log_t, pub_t = msg(buf, pos + 9)
            yield log_t, cid, seq, pub_t, buf[pos + 31 : end]
        pos = end


def _find_bag_files(path: Path) -> tuple[list[Path], dict[str, Any] | None]:
    if not path.exists():
        raise BagError(f"bag {path} does not exist")
    if path.is_file():
        if path.suffix != ".mcap":
            raise BagError(f"{path} is not a bag (expected a rosbag2 directory or an .mcap file)")
        return [path], None
    meta = None
    meta_path = path / "metadata.yaml"
    if meta_path.exists():
        try:
            meta = yaml.safe_load(meta_path.read_text("utf-8"))["rosbag2_bagfile_information"]
            storage = meta.get("storage_identifier", "")
            if storage != "mcap":
                raise BagError(f"bag {path} uses storage {storage!r}, not mcap")
            files = [path / Path(p).name for p in meta["relative_file_paths"]]
        except (yaml.YAMLError, KeyError, TypeError) as exc:
            raise BagError(f"bag {path} has an unreadable metadata.yaml ({exc})") from exc
        missing = [f.name for f in files if not f.exists()]
        if missing and all(not f.exists() for f in files):
            raise BagError(f"bag {path}: none of its files exist ({', '.join(missing)})")
        files = [f for f in files if f.exists()]
        if files:
            return files, meta
    files = sorted(path.glob("*.mcap"), key=_split_index)
    if not files:
        raise BagError(f"{path} is not a bag (no metadata.yaml and no .mcap files)")
    return files, meta


def _split_index(p: Path) -> tuple[int, str]:
    stem = p.stem
    tail = stem.rsplit("_", 1)[-1]
    return (int(tail) if tail.isdigit() else -1, stem)


@dataclass(frozen=True, slots=True)
class BagMessage:
    """One message as stored: CDR bytes and times in ns."""

    topic: str
    msgtype: str
    data: bytes
    log_time_ns: int
    publish_time_ns: int


class BagReader:
    """Read a rosbag2 directory (its ``.mcap`` files in order) or a single ``.mcap``.

    ``topics`` maps name to :class:`TopicInfo`; ``warnings`` lists what could
    not be read (truncated or corrupt parts, with the bytes lost);
    :class:`BagError` only when nothing is readable.
    """

    def __init__(self, path: str | os.PathLike[str]) -> None:
        self.path = Path(path)
        self.paths, self.metadata = _find_bag_files(self.path)
        self.warnings: list[str] = []
        self.topics: dict[str, TopicInfo] = {}
        self.complete = True  # every file closed properly
        self._files: list[_McapFile] = []
        self._pending_warnings: list[_McapFile] = []
        for p in self.paths:
            try:
                f = _McapFile(p)
            except BagError as exc:
                self.warnings.append(str(exc))
                self.complete = False
                continue
            if not f.has_summary:
                self.complete = False
            if not f.has_summary or f.summary_counts is None:
                self._scan_counts(f)
            self._files.append(f)
            self._merge_topics(f)
            self.warnings.extend(f.warnings)
            f.data = b""  # re-read on iteration: keep memory to one file at a time
        if not self._files:
            raise BagError(f"bag {self.path} has no readable file: {'; '.join(self.warnings)}")
        if not self.complete and not any(t.count for t in self.topics.values()):
            raise BagError(
                f"bag {self.path} has no readable messages"
                + (f": {self.warnings[0]}" if self.warnings else "")
            )

    def _scan_counts(self, f: _McapFile) -> None:
        counts: dict[int, int] = {}
        for chunk in f.chunks():
            for _t, cid, _s, _p, _d in _chunk_messages(chunk):
                counts[cid] = counts.get(cid, 0) + 1
        f.summary_counts = counts
        if not f.has_summary:
            f.warnings.insert(0, f"{f.path.name}: no summary (writer did not close it); scanned")

    def _merge_topics(self, f: _McapFile) -> None:
        for cid, ch in f.channels.items():
            info = self.topics.get(ch.topic)
            if info is None:
                info = self.topics[ch.topic] = TopicInfo(
                    ch.topic, ch.msgtype, 0, ch.qos, "cdr", ch.metadata.get("topic_type_hash", "")
                )
            info.count += (f.summary_counts or {}).get(cid, 0)

    def _open(self, f: _McapFile) -> _McapFile:
        """A fresh scan of ``f`` with its bytes loaded; what it finds unreadable
        is added to :attr:`warnings` (a corrupt chunk in a file with a summary
        shows only when read)."""
        g = _McapFile(f.path)
        self._pending_warnings.append(g)
        return g

    def _collect_warnings(self) -> None:
        for g in self._pending_warnings:
            for w in g.warnings:
                if w not in self.warnings:
                    self.warnings.append(w)
        self._pending_warnings.clear()

    @property
    def message_count(self) -> int:
        return sum(t.count for t in self.topics.values())

    def messages(
        self, topics: Iterable[str] | None = None
    ) -> Iterator[tuple[str, str, bytes, int, int]]:
        """Yield ``(topic, msgtype, data, log_time_ns, publish_time_ns)`` in log-time
        order (ties keep file order). Chunks are merged as they stream: a message is
        held back only while a later chunk could still start before it."""
        wanted = None if topics is None else set(topics)
        heap: list[tuple[int, int, str, str, bytes, int]] = []
        order = 0
        for f0 in self._files:
            f = self._open(f0)
            for chunk in f.chunks():
                while heap and heap[0][0] < chunk.start_ns:
                    t, _, topic, msgtype, data, pub = heapq.heappop(heap)
                    yield topic, msgtype, data, t, pub
                chans = f.channels
                for log_t, cid, _seq, pub_t, data in _chunk_messages(chunk):
                    ch = chans.get(cid)
                    if ch is None or (wanted is not None and ch.topic not in wanted):
                        continue
                    order += 1
                    heapq.heappush(heap, (log_t, order, ch.topic, ch.msgtype, bytes(data), pub_t))
        self._collect_warnings()
        while heap:
            t, _, topic, msgtype, data, pub = heapq.heappop(heap)
            yield topic, msgtype, data, t, pub

    def read_messages(self, topics: Iterable[str] | None = None) -> Iterator[BagMessage]:
        """:meth:`messages` as :class:`BagMessage` objects."""
        for m in self.messages(topics):
            yield BagMessage(*m)

    def joint_states(
        self, topic: str = "/seca/motor/state", joint: int | str = 0
    ) -> tuple[cdr.JointStateBatch, np.ndarray]:
        """All JointState messages of ``topic`` as columns, plus their log times [ns].

        The fast path for offline analysis: per chunk, message offsets come from
        the chunk's message index (or one pass over its records), payloads are
        gathered into a uint8 matrix with numpy and decoded by
        :func:`seca_ros.io.cdr.decode_matrix_into`; sorted by log time."""
        info = self.topics.get(topic)
        if info is None:
            raise BagError(f"bag {self.path} has no topic {topic}")
        if info.msgtype != "sensor_msgs/msg/JointState":
            raise BagError(f"topic {topic} has type {info.msgtype}, not sensor_msgs/msg/JointState")
        parts: list[tuple[np.ndarray, cdr.JointStateBatch]] = []
        for f0 in self._files:
            f = self._open(f0)
            for chunk in f.chunks():
                cids = [c for c, ch in f.channels.items() if ch.topic == topic]
                for cid in cids:
                    got = _chunk_joint_states(chunk, cid, joint)
                    if got is not None:
                        parts.append(got)
        self._collect_warnings()
        if not parts:
            empty = cdr.decode_joint_states_batch([], joint)
            return empty, np.zeros(0, np.int64)
        log_t = np.concatenate([p[0] for p in parts])
        batch = cdr.JointStateBatch(
            *(np.concatenate([getattr(p[1], k) for p in parts]) for k in _BATCH_FIELDS)
        )
        if log_t.size > 1 and (np.diff(log_t.astype(np.int64)) < 0).any():
            order = np.argsort(log_t, kind="stable")
            log_t = log_t[order]
            batch = cdr.JointStateBatch(*(getattr(batch, k)[order] for k in _BATCH_FIELDS))
        return batch, log_t.astype(np.int64)

    def __enter__(self) -> BagReader:
        return self

    def __exit__(self, *exc: object) -> None:
        pass


_BATCH_FIELDS = ("stamp_ns", "position", "velocity", "effort", "valid")


def _chunk_offsets(chunk: _Chunk, cid: int) -> np.ndarray:
    """Record offsets of channel ``cid``'s messages in the chunk, from its message
    index when present and consistent, else from one pass over the records."""
    buf = chunk.records
    idx = chunk.indexes.get(cid)
    offs = None if idx is None else _index_offsets(idx)
    if offs is not None:
        if offs.size == 0:
            return offs
        arr = np.frombuffer(buf, np.uint8)
        if offs.max() + 31 <= len(buf):
            ok = (arr[offs] == OP_MESSAGE) & (
                (arr[offs + 9].astype(np.int64) | (arr[offs + 10].astype(np.int64) << 8)) == cid
            )
            if ok.all():
                return offs
    elif idx is None and chunk.index_complete:
        return np.zeros(0, np.int64)  # indexed chunk without this channel: none here
    out = []
    pos = 0
    n = len(buf)
    rec = _REC.unpack_from
    while pos + 9 <= n:
        op, ln = rec(buf, pos)
        if op == OP_MESSAGE and _U16.unpack_from(buf, pos + 9)[0] == cid:
            out.append(pos)
        pos += 9 + ln
    return np.asarray(out, np.int64)


def _chunk_joint_states(
    chunk: _Chunk, cid: int, joint: int | str
) -> tuple[np.ndarray, cdr.JointStateBatch] | None:
    offs = _chunk_offsets(chunk, cid)
    if offs.size == 0:
        return None
    arr = np.frombuffer(chunk.records, np.uint8)
    lens = _gather_u64(arr, offs + 1).astype(np.int64)
    ends = offs + 9 + lens
    keep = ends <= arr.size
    offs, lens = offs[keep], lens[keep]
    log_t = _gather_u64(arr, offs + 15)
    dlen = lens - 22
    n = offs.size
    out = cdr.JointStateBatch(
        np.zeros(n, np.int64), np.full(n, np.nan), np.full(n, np.nan), np.full(n, np.nan),
        np.zeros(n, bool),
    )  # fmt: skip
    groups = [int(dlen[0])] if (dlen == dlen[0]).all() else [int(x) for x in np.unique(dlen)]
    for L in groups:
        rows = np.arange(n) if len(groups) == 1 else np.flatnonzero(dlen == L)
        if L < 4:
            continue  # too short for a CDR header: stays invalid
        matrix = _rows(arr, offs[rows] + 31, L)
        cdr.decode_matrix_into(matrix, L, rows, joint, out)
    return log_t, out


# ---------------------------------------------------------------------- reindex


@dataclass
class ReindexResult:
    """What :func:`reindex` did: files rewritten, messages kept, bytes lost."""

    files: list[str]
    rewritten: list[str]
    messages: int
    lost_bytes: int
    warnings: list[str]


def _rewrite_file(src: _McapFile, dst: Path) -> tuple[_FileStats, dict[int, int], int]:
    """Copy every readable message of ``src`` into a complete MCAP at ``dst``."""
    chunks = list(src.chunks())
    compression = next((c.compression for c in chunks if c.compression), "")
    stats = _FileStats(src.path.name)
    counts: dict[int, int] = {}
    with open(dst, "wb") as out:
        w = Writer(out, compression=_COMPRESSION[compression or "none"])
        w.start(src.profile or PROFILE, src.library or LIBRARY)
        schema_ids: dict[int, int] = {}
        chan_ids: dict[int, int] = {}

        def channel(cid: int) -> int | None:
            if cid in chan_ids:
                return chan_ids[cid]
            ch = src.channels.get(cid)
            if ch is None:
                return None
            if ch.schema_id not in schema_ids and ch.schema_id in src.schemas:
                name, enc, text = src.schemas[ch.schema_id]
                schema_ids[ch.schema_id] = w.register_schema(name, enc, text)
            chan_ids[cid] = w.register_channel(
                ch.topic, "cdr", schema_ids.get(ch.schema_id, 0), ch.metadata
            )
            return chan_ids[cid]

        for cid in sorted(src.channels):
            channel(cid)
        for chunk in chunks:
            for log_t, cid, seq, pub_t, data in _chunk_messages(chunk):
                new = channel(cid)
                if new is None:
                    src.warnings.append(f"{src.path.name}: a message of unknown channel {cid}")
                    continue
                w.add_message(new, log_t, bytes(data), pub_t, seq)
                stats.add(log_t)
                counts[cid] = counts.get(cid, 0) + 1
        w.finish()
    return stats, counts, src.lost_bytes


def reindex(path: str | os.PathLike[str]) -> ReindexResult:
    """Rebuild the MCAP summary of every file that lacks one (rewriting it from
    its readable chunks) and ``metadata.yaml`` of a bag whose recorder died."""
    path = Path(path)
    files, _meta = _find_bag_files(path)
    topics: dict[str, TopicInfo] = {}
    all_stats: list[_FileStats] = []
    rewritten: list[str] = []
    warnings: list[str] = []
    lost = 0
    for p in files:
        try:
            f = _McapFile(p)
        except BagError as exc:
            warnings.append(str(exc))
            continue
        if f.has_summary:
            counts: dict[int, int] = {}
            stats = _FileStats(p.name)
            for chunk in f.chunks():
                for log_t, cid, _s, _p, _d in _chunk_messages(chunk):
                    stats.add(log_t)
                    counts[cid] = counts.get(cid, 0) + 1
        else:
            tmp = p.with_name(p.name + ".reindex")
            stats, counts, nlost = _rewrite_file(f, tmp)
            tmp.replace(p)
            rewritten.append(p.name)
            lost += nlost
        warnings.extend(f.warnings)
        all_stats.append(stats)
        for cid, ch in f.channels.items():
            info = topics.setdefault(
                ch.topic,
                TopicInfo(
                    ch.topic, ch.msgtype, 0, ch.qos, "cdr", ch.metadata.get("topic_type_hash", "")
                ),
            )
            info.count += counts.get(cid, 0)
    if not all_stats:
        raise BagError(f"bag {path} has no readable file: {'; '.join(warnings)}")
    if path.is_dir():
        _write_metadata_yaml(path, _metadata_dict(topics.values(), all_stats))
    return ReindexResult(
        [s.path for s in all_stats], rewritten, sum(s.count for s in all_stats), lost, warnings
    )
