"""Writing a rosbag2 directory of MCAP files (:class:`BagWriter`).

Writing follows rosbag2 of Jazzy with its MCAP storage plugin: MCAP profile
``ros2``, one schema per type (encoding ``ros2msg``, text from
:mod:`seca_ros.io.msgdefs`), channels with message encoding ``cdr`` and the
``offered_qos_profiles`` and ``topic_type_hash`` metadata, log time = receive
time, and on every split and on close the ``rosbag2`` metadata record and a
``metadata.yaml`` of version 9 (:mod:`seca_ros.io.bag.metadata`).

Durability: chunks (zstd/lz4/none) are closed and handed to the OS at least
every ``flush_period_s``, so a process killed with SIGKILL loses at most about
that much. Such a file has no summary; :class:`~seca_ros.io.bag.reader.BagReader`
scans it record by record, and :func:`~seca_ros.io.bag.repair.reindex` rewrites
it complete so that tools that need the summary (``rosbags``, ``ros2 bag``)
open it again.

Like rosbags' rosbag2 writer, a ``with`` block closes the bag on success and
aborts it on an exception (:meth:`BagWriter.abort`: what was written stays
readable, and the caller's exception is the one that propagates).
"""

from __future__ import annotations

import errno
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mcap.writer import CompressionType, Writer

from seca_ros import __version__
from seca_ros.io.bag import metadata
from seca_ros.io.bag.errors import BagError, BagWriteError, DiskFullError
from seca_ros.io.bag.metadata import DEFAULT_QOS, Connection, FileStats
from seca_ros.io.msgdefs import full_definition, normalize_type, type_description_hash

PROFILE = "ros2"
LIBRARY = f"seca_ros {__version__} (mcap-python writer)"
COMPRESSION = {
    "zstd": CompressionType.ZSTD,
    "lz4": CompressionType.LZ4,
    "none": CompressionType.NONE,
    "": CompressionType.NONE,
}


class CountingFile:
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




def _default_opener(path: Path) -> Any:
    return open(path, "xb", buffering=0)


@dataclass
class _OpenFile:
    stats: FileStats
    stream: CountingFile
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
        custom_data: dict[str, str] | None = None,
    ) -> None:
        if compression not in COMPRESSION:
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
        try:
            if self.path.exists() and (
                not self.path.is_dir()
                or (self.path / "metadata.yaml").exists()
                or any(self.path.glob("*.mcap"))
            ):
                raise BagError(f"bag {self.path} already exists")
            self.path.mkdir(parents=True, exist_ok=True)
        except OSError as exc:  # under a file, in /proc, no permission: one line
            raise BagWriteError(f"cannot create bag {self.path}: {exc.strerror or exc}") from exc
        self.compression = compression
        self.chunk_size = int(chunk_size)
        self.flush_period_s = float(flush_period_s)
        self._split_ns = None if split_duration_s is None else int(split_duration_s * 1e9)
        self._split_bytes = split_size_bytes
        self._opener = opener or _default_opener
        self.topics: dict[str, Connection] = {}
        self.topic_bytes: dict[str, int] = {}
        self.files: list[FileStats] = []
        self.flushes = 0
        self.errors = 0
        self._file: _OpenFile | None = None
        self._split_due = False
        self._failed: BagWriteError | None = None
        self._closed = False
        self._last_flush = time.monotonic()
        self._sequence: dict[str, int] = {}
        self.custom_data = {str(k): str(v) for k, v in (custom_data or {}).items()}

    # -- files
    def _open_next(self) -> _OpenFile:
        name = f"{self.path.name}_{len(self.files)}.mcap"
        file_path = self.path / name
        try:
            stream = CountingFile(self._opener(file_path), file_path)
        except OSError as exc:  # e.g. the output folder was removed under us
            raise self._record_failure(
                BagWriteError(f"cannot create {file_path}: {exc.strerror or exc}")
            ) from exc
        writer = Writer(
            stream, chunk_size=self.chunk_size, compression=COMPRESSION[self.compression]
        )
        stats = FileStats(name)
        self.files.append(stats)
        self._file = _OpenFile(stats, stream, writer)
        self._guard(writer.start, PROFILE, LIBRARY)
        for info in self.topics.values():
            self._register(self._file, info)
        return self._file

    def _register(self, f: _OpenFile, info: Connection) -> None:
        sid = f.schemas.get(info.msgtype)
        if sid is None:
            text = full_definition(info.msgtype).encode("utf-8")
            sid = f.schemas[info.msgtype] = self._guard(
                f.writer.register_schema, info.msgtype, "ros2msg", text
            )
        f.channels[info.topic] = self._guard(
            f.writer.register_channel,
            info.topic,
            "cdr",
            sid,
            {"offered_qos_profiles": info.qos, "topic_type_hash": info.type_description_hash},
        )

    def _finish_file(self) -> None:
        f, self._file = self._file, None
        if f is None:
            return
        try:
            # what rosbag2_storage_mcap's update_metadata writes: the whole bag's
            # metadata so far, QoS as YAML sequences (version 9), one key
            serialized = metadata.dump(self._metadata())
            f.writer.add_metadata("rosbag2", {"serialized_metadata": serialized})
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
    def add_topic(
        self,
        topic: str,
        msgtype: str,
        qos_yaml: str | None = None,
        type_hash: str | None = None,
    ) -> Connection:
        """Declare a topic before writing to it; returns its :class:`Connection`, what
        :meth:`write` takes (the same one again for a topic added before with the same
        type). ``msgtype`` is ``pkg/msg/Type``;
        ``qos_yaml`` the publishers' offered QoS (the per-channel YAML string of
        :func:`~seca_ros.io.bag.metadata.qos_list_yaml`; default: one reliable,
        volatile keep-last-10 publisher); ``type_hash`` the type's RIHS01 hash as
        the publishers announce it (default: the installed package's)."""
        if self._closed:
            raise BagError(f"bag {self.path} is closed")
        msgtype = normalize_type(msgtype)
        old = self.topics.get(topic)
        if old is not None:
            if old.msgtype != msgtype:
                raise BagError(f"topic {topic} already has type {old.msgtype}, not {msgtype}")
            return old
        full_definition(msgtype)  # fail here, not at the first message, on an unknown type
        info = Connection(
            topic,
            msgtype,
            0,
            DEFAULT_QOS if qos_yaml is None else qos_yaml,
            "cdr",
            type_description_hash(msgtype) if not type_hash else type_hash,
        )
        self.topics[topic] = info
        self.topic_bytes[topic] = 0
        self._sequence[topic] = 0
        if self._file is not None:
            self._register(self._file, info)
        return info

    def write(
        self,
        connection: Connection,
        log_time_ns: int,
        data: bytes,
        publish_time_ns: int | None = None,
    ) -> None:
        """Append one serialized message of ``connection`` (:meth:`add_topic`), in the
        order of rosbags' ``write`` and of what :meth:`BagReader.messages` yields;
        ``log_time_ns`` is the receive time [ns], ``publish_time_ns`` defaults to it."""
        if self._failed is not None:
            raise self._failed
        topic = connection.topic
        info = self.topics.get(topic)
        if info is not connection:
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
        metadata.write_metadata_yaml(self.path, self._metadata())

    def _metadata(self) -> dict[str, Any]:
        return metadata.metadata_dict(self.topics.values(), self.files, self.custom_data)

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

    def abort(self) -> None:
        """Close after the caller failed: what was written stays readable (the open
        file is finished, ``metadata.yaml`` written when possible), and an error
        while closing is swallowed, so that the caller's exception propagates."""
        try:
            self.close()
        except (BagError, OSError):
            pass

    def __exit__(self, exc_type: type[BaseException] | None, *exc: object) -> None:
        if exc_type is None:
            self.close()
        else:
            self.abort()


