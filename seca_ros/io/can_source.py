"""Motor-sample sources over CAN: a live python-can bus (:class:`BusReader`, with
reconnection) and a CAN log file (:func:`read_log`), both through the one
:class:`~seca_ros.io.can_codec.MotorFrameDecoder`. No rclpy: the ``can_bridge`` node
only wires a :class:`BusReader` to its publishers.

Listen-only. The bridge never calls ``send``. With ``listen_only=True``
:func:`open_bus` also asks the interface not to take part in the bus at all (no
ACK bits, no error frames), where python-can exposes that:

- ``socketcan``: listen-only is a property of the kernel link, not of a socket;
  an administrator sets it with ``ip link set can0 type can bitrate 1000000
  listen-only on`` (bitrate too is the link's, python-can ignores it here). The
  socket is opened with ``receive_own_messages=False``.
- ``pcan``: ``state=BusState.PASSIVE`` (PCAN_LISTEN_ONLY).
- ``kvaser``: ``driver_mode=False`` (canDRIVER_SILENT).
- ``vector``, ``slcan``: ``listen_only=True``.
- ``virtual`` (tests): no physical bus, nothing to do.
- any other interface: opened normally; listen-only then depends on its
  configuration outside python-can (the bridge still never transmits).
"""

from __future__ import annotations

import io
import re
import struct
import threading
import time
import zlib
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, BinaryIO

import can

from seca_ros import inputs
from seca_ros.errors import CanLogError  # noqa: F401 - re-exported
from seca_ros.io.can_codec import MotorFrameDecoder, MotorSample

LISTEN_ONLY_KWARGS: dict[str, dict[str, Any]] = {
    "socketcan": {},
    "pcan": {"state": can.BusState.PASSIVE},
    "kvaser": {"driver_mode": False},
    "vector": {"listen_only": True},
    "slcan": {"listen_only": True},
    "virtual": {},
}

LOG_SUFFIXES = (".log", ".asc", ".blf")


def open_bus(interface: str, channel: str, bitrate: int = 1_000_000,
             listen_only: bool = True) -> can.BusABC:
    """Open a python-can bus for receiving only (see the module docstring).

    ``bitrate`` [bit/s] is passed to the interfaces that configure it themselves.
    Raises whatever the interface raises when the device is absent.
    """
    kwargs: dict[str, Any] = {"receive_own_messages": False}
    if interface != "socketcan":
        kwargs["bitrate"] = int(bitrate)
    if listen_only:
        kwargs.update(LISTEN_ONLY_KWARGS.get(interface, {}))
    return can.Bus(interface=interface, channel=channel, **kwargs)


def listen_only_supported(interface: str) -> bool:
    """Whether :func:`open_bus` can make ``interface`` listen-only by itself."""
    return interface in LISTEN_ONLY_KWARGS and interface != "socketcan"


@dataclass(frozen=True)
class BusStatus:
    """Snapshot of a :class:`BusReader`'s connection, for diagnostics."""

    connected: bool
    state: str            # ACTIVE / PASSIVE / ERROR (python-can BusState) or DISCONNECTED
    bus_errors: int       # receive failures, failed opens and error frames
    error_frames: int
    reconnects: int       # successful opens after the first
    last_error: str
    down_since_s: float | None  # time.monotonic() when the bus went away, else None


class BusReader:
    """Receives from a bus in a thread and hands decoded samples to ``on_samples``.

    ``open_bus`` is called (again) whenever there is no bus: at start and after a
    receive error (device unplugged, interface down, bus shut down). Failed opens
    are retried with exponential backoff from ``backoff_min_s`` to ``backoff_max_s``;
    the thread never dies of a bus problem. ``on_samples`` and ``on_status`` run in
    the receive thread; ``on_status`` is called on every connect and disconnect so a
    short outage is reported even between two periodic diagnostics.
    """

    def __init__(self, open_bus: Callable[[], can.BusABC], decoder: MotorFrameDecoder,
                 on_samples: Callable[[list[MotorSample]], None], *,
                 on_status: Callable[[BusStatus], None] | None = None,
                 backoff_min_s: float = 0.1, backoff_max_s: float = 2.0,
                 recv_timeout_s: float = 0.05) -> None:
        self._open_bus = open_bus
        self.decoder = decoder
        self._on_samples = on_samples
        self._on_status = on_status
        self.backoff_min_s = backoff_min_s
        self.backoff_max_s = backoff_max_s
        self.recv_timeout_s = recv_timeout_s
        self.bus: can.BusABC | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._opens = 0
        self._bus_errors = 0
        self._error_frames = 0
        self._last_error = ""
        self._down_since: float | None = time.monotonic()
        self.lock = threading.Lock()  # held while feeding the decoder

    def start(self) -> None:
        self._thread = threading.Thread(target=self._run, name="can_rx", daemon=True)
        self._thread.start()

    def stop(self, timeout_s: float = 2.0) -> None:
        """Stop the thread (bounded wait) and shut the bus down."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout_s)
        self._close()

    def status(self) -> BusStatus:
        bus = self.bus
        if bus is None:
            state = "DISCONNECTED"
        else:
            try:
                state = bus.state.name
            except Exception:  # noqa: BLE001 - a dying bus may fail here too
                state = "UNKNOWN"
        return BusStatus(bus is not None, state, self._bus_errors, self._error_frames,
                         max(0, self._opens - 1), self._last_error, self._down_since)

    # -- thread -------------------------------------------------------------------
    def _run(self) -> None:
        backoff = self.backoff_min_s
        while not self._stop.is_set():
            if self.bus is None:
                try:
                    bus = self._open_bus()
                except Exception as exc:  # noqa: BLE001 - any driver error: retry later
                    self._fail(f"open failed: {exc}")
                    self._stop.wait(backoff)
                    backoff = min(2.0 * backoff, self.backoff_max_s)
                    continue
                with self.lock:
                    # frames before the outage share no sample with those after it
                    flushed = self.decoder.reset_stream()
                self.bus = bus
                self._opens += 1
                self._down_since = None
                backoff = self.backoff_min_s
                if flushed:
                    self._on_samples(flushed)
                self._notify()
            try:
                msg = self.bus.recv(self.recv_timeout_s)
            except Exception as exc:  # noqa: BLE001 - the bus went away under us
                self._fail(f"receive failed: {exc}")
                self._close()
                self._notify()
                continue
            if msg is None:
                continue
            if msg.is_error_frame:
                self._error_frames += 1
                self._bus_errors += 1
            with self.lock:
                samples = self.decoder.feed_message(msg)
            if samples:
                self._on_samples(samples)

    def _fail(self, message: str) -> None:
        self._bus_errors += 1
        self._last_error = message.splitlines()[0] if message else "error"
        if self._down_since is None:
            self._down_since = time.monotonic()

    def _close(self) -> None:
        bus, self.bus = self.bus, None
        if bus is not None:
            try:
                bus.shutdown()
            except Exception:  # noqa: BLE001 - already gone
                pass

    def _notify(self) -> None:
        if self._on_status is not None:
            self._on_status(self.status())


#: What python-can's text readers raise on a line they cannot parse: ``split``
#: unpacking, ``int``/``float`` of garbage, a too-short field (IndexError).
TEXT_PARSE_ERRORS: tuple[type[Exception], ...] = (ValueError, IndexError)
MAX_WARNINGS = 20  # per log; the rest are counted, not printed


@dataclass
class LogReport:
    """What :func:`read_log` had to skip in a log: ``bad_lines`` of a text log
    (``.log``, ``.asc``) that python-can could not parse, ``bad_blocks`` of a ``.blf``
    (damaged or truncated objects: the frames before the damage are kept), and one
    warning per item, ``LOG:LINE: reason`` (the first :data:`MAX_WARNINGS`)."""

    path: Path
    bad_lines: int = 0
    bad_blocks: int = 0
    warnings: list[str] = field(default_factory=list)

    def _warn(self, where: str, reason: str) -> None:
        if len(self.warnings) < MAX_WARNINGS:
            self.warnings.append(f"{self.path}:{where}: {reason}")
        elif len(self.warnings) == MAX_WARNINGS:
            self.warnings.append(f"{self.path}: further damage not listed (see the counts)")

    def bad_line(self, lineno: int, reason: Exception | str, text: str) -> None:
        self.bad_lines += 1
        shown = text.strip()
        shown = shown if len(shown) <= 60 else shown[:57] + "..."
        why = reason if isinstance(reason, str) else _one_line(reason)
        self._warn(str(lineno), f"bad line skipped ({why}): {shown!r}")

    def bad_block(self, offset: int, reason: str) -> None:
        self.bad_blocks += 1
        self._warn(f"byte {offset}", reason)

    @property
    def damaged(self) -> int:
        return self.bad_lines + self.bad_blocks


def _one_line(exc: BaseException) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


class _Lines:
    """The lines of a text log, numbered, bytes decoded leniently (a garbage byte
    makes its line a bad line, not the file unreadable). python-can's text readers
    iterate it like a file; after a bad line a new reader continues on the same
    ``_Lines`` right after it. The lines before the first frame (the header) are kept
    in ``head`` until :meth:`stop_recording`: a new ASC reader reads them again."""

    def __init__(self, f: BinaryIO, report: LogReport, watch_frames: bool = False) -> None:
        self._f = f
        self._report = report
        self._watch = watch_frames
        self.lineno = 0
        self.text = ""
        self.head: list[str] = []
        self._recording = True
        #: lines that look like frames (ASC: a Rx/Tx direction) not yet seen to yield one
        self.frame_like: dict[int, str] = {}

    def __iter__(self) -> _Lines:
        return self

    def __next__(self) -> str:
        while True:
            raw = self._f.readline()
            if not raw:
                raise StopIteration
            self.lineno += 1
            try:
                self.text = raw.decode("utf-8")
            except UnicodeDecodeError as exc:
                # binary garbage: damage, even where python-can would skip the line
                # silently as "an event it does not know" (ASC)
                self._report.bad_line(self.lineno, exc, raw.decode("utf-8", "replace"))
                continue
            if self._watch and _ASC_DIRECTION.search(self.text):
                self.frame_like[self.lineno] = self.text
            if self._recording:
                self.head.append(self.text)
            return self.text

    def stop_recording(self) -> None:
        """The first frame or bad line was just read: the lines before it are the head."""
        if self._recording:
            self._recording = False
            del self.head[-1:]

    def resumed(self) -> _Lines | _Replay:
        """The head once more, then the lines after the last one read (while the
        head is still being read: just the lines)."""
        return self if self._recording else _Replay(self.head, self)

    def close(self) -> None:  # python-can's reader closes "its file" at the end
        pass


class _Replay:
    """``head`` lines, then ``rest``: a file-like line source for a python-can reader."""

    def __init__(self, head: list[str], rest: _Lines) -> None:
        self._head = iter(head)
        self._rest = rest

    def __iter__(self) -> _Replay:
        return self

    def __next__(self) -> str:
        line = next(self._head, None)
        return line if line is not None else next(self._rest)

    def close(self) -> None:
        pass


# An ASC frame line is "<time> <channel> <id> Rx|Tx ..."; python-can skips, without a
# word, every line its message pattern does not match (comments, statistics, other
# events), so a frame line with a mangled time or channel would vanish silently.
_ASC_DIRECTION = re.compile(r"^\s*\S+\s+\S+\s+[0-9A-Fa-f]+x?\s+(?:Rx|Tx)\s", re.IGNORECASE)


def _text_reader(suffix: str, lines: _Lines) -> Iterator[can.Message]:
    """A python-can reader over ``lines``; after a bad line an ASC reader reads the
    header lines again (base, timestamps, trigger block), then goes on after the bad line."""
    if suffix == ".log":
        return iter(can.CanutilsLogReader(lines))
    return iter(can.ASCReader(lines.resumed()))


def _text_messages(path: Path, report: LogReport) -> Iterator[can.Message]:
    """Messages of a candump or ASC log; a line python-can cannot parse is counted
    and warned with its number, and reading goes on with the next line."""
    suffix = path.suffix.lower()

    def passed_over(before: int) -> None:
        # frame lines before ``before`` that python-can read and dropped silently
        if not lines.frame_like:
            return
        for number in sorted(n for n in lines.frame_like if n < before):
            report.bad_line(number, "a frame line python-can does not recognize",
                            lines.frame_like.pop(number))
        lines.frame_like.pop(before, None)

    with path.open("rb") as f:
        lines = _Lines(f, report, watch_frames=suffix == ".asc")
        it = _text_reader(suffix, lines)
        while True:
            try:
                msg = next(it)
            except StopIteration:
                passed_over(lines.lineno + 1)
                return
            except TEXT_PARSE_ERRORS as exc:
                lines.stop_recording()
                passed_over(lines.lineno)
                report.bad_line(lines.lineno, exc, lines.text)
                it = _text_reader(suffix, lines)
                continue
            lines.stop_recording()
            passed_over(lines.lineno)  # this line made ``msg``
            yield msg


# The BLF object framing (Vector's Binary Logging Format, as python-can's BLFWriter
# writes it and its BLFReader reads it): a file header ("LOGG", its size, ..., the file
# size at byte 16), then objects, each "LOBJ", header size, header version, object size,
# object type; log containers (type 10) hold the frame objects, zlib-compressed or not.
_FILE_HEADER = struct.Struct("<4sL8xQ")        # signature, header size, file size
_FILE_HEADER_MIN = 72                          # the fixed part python-can unpacks
_OBJ_HEADER = struct.Struct("<4sHHLL")
_CONTAINER = struct.Struct("<H6xL4x")          # compression method, uncompressed size
_LOG_CONTAINER = 10
_NO_COMPRESSION, _ZLIB_DEFLATE = 0, 2
_OBJ_SIGNATURE = b"LOBJ"


class _BLFSalvage:
    """The whole, readable objects of a possibly damaged ``.blf``, re-framed as a clean
    BLF stream that python-can's public :class:`can.BLFReader` parses.

    Damage is confined to where it is: a zlib stream damaged in the middle gives the
    objects decompressed before the damage; an object inside a container whose framing
    is broken is skipped up to the next object signature; an outer object without its
    ``LOBJ`` signature (garbage bytes) is skipped up to the next signature; a file
    shorter than its header says (a logger that died) is reported. Each goes to
    ``report``. Objects straddle containers: a container's unfinished last object is
    completed by the next one's first bytes, except after damage, where the next
    container is read from its first signature."""

    def __init__(self, f: BinaryIO, path: Path, report: LogReport) -> None:
        self.f = f
        self.report = report
        head = f.read(_FILE_HEADER_MIN)
        if len(head) < _FILE_HEADER_MIN or head[:4] != b"LOGG":
            raise CanLogError(f"{path}: not a readable BLF file (no BLF file header)")
        _sig, header_size, self.file_size = _FILE_HEADER.unpack_from(head)
        rest = f.read(max(0, header_size - _FILE_HEADER_MIN))
        # a header cut short is padded: python-can then reads it whole, and no object
        self.header = (head + rest).ljust(max(header_size, _FILE_HEADER_MIN), b"\0")
        self._tail = b""
        self._after_damage = False

    def stream(self) -> BinaryIO:
        """The clean BLF: the file header, then one uncompressed container per
        container of the file, holding its whole objects."""
        return io.BufferedReader(_ChunkStream(self._chunks()))

    def _chunks(self) -> Iterator[bytes]:
        yield self.header
        for objects in self._containers():
            if objects:
                size = _OBJ_HEADER.size + _CONTAINER.size + len(objects)
                yield b"".join((_OBJ_HEADER.pack(_OBJ_SIGNATURE, _OBJ_HEADER.size, 1, size,
                                                 _LOG_CONTAINER),
                                _CONTAINER.pack(_NO_COMPRESSION, len(objects)), objects,
                                bytes(size % 4)))

    def _containers(self) -> Iterator[bytes]:
        f, report = self.f, self.report
        while True:
            offset = f.tell()
            data = f.read(_OBJ_HEADER.size)
            if not data:
                return
            if len(data) < _OBJ_HEADER.size:
                report.bad_block(offset, f"truncated object header ({len(data)} bytes)")
                return
            signature, _, _, obj_size, obj_type = _OBJ_HEADER.unpack(data)
            if signature != _OBJ_SIGNATURE:
                self._after_damage = True
                skipped = self._resync(offset + 1)
                report.bad_block(offset, f"no object signature; {skipped} bytes skipped")
                continue
            want = max(0, obj_size - _OBJ_HEADER.size)
            body = f.read(want)
            f.read(obj_size % 4)  # padding
            if obj_type != _LOG_CONTAINER:
                continue
            damaged = len(body) < want
            if damaged:
                report.bad_block(offset, f"truncated container ({len(body)} of {want} "
                                 f"bytes): its readable frames kept")
            if len(body) < _CONTAINER.size:
                continue
            method, _ = _CONTAINER.unpack_from(body)
            payload = body[_CONTAINER.size:]
            if method == _NO_COMPRESSION:
                inner = payload
            elif method == _ZLIB_DEFLATE:
                inner, salvaged = self._inflate(payload, offset)
                damaged = damaged or salvaged
            else:
                report.bad_block(offset, f"unknown compression method {method}; "
                                 f"container skipped")
                continue
            yield self._whole_objects(inner, offset)
            # what follows a damaged container may start inside an object it lost
            self._after_damage = self._after_damage or damaged

    def _whole_objects(self, inner: bytes, offset: int) -> bytes:
        """The whole objects of a container's data (with the unfinished object of the
        container before); the unfinished last one is kept for the next container."""
        if self._after_damage:
            self._after_damage = False
            self._tail = b""
            start = inner.find(_OBJ_SIGNATURE)
            inner = inner[start:] if start >= 0 else b""
        data, self._tail = self._tail + inner, b""
        out, pos, end = [], 0, len(data)
        while True:
            # an object starts within 8 bytes (its padding), as python-can looks for it
            at = data.find(_OBJ_SIGNATURE, pos, pos + 8)
            if at < 0:
                if pos + 8 > end:
                    break                     # the rest continues in the next container
                nxt = data.find(_OBJ_SIGNATURE, pos + 1)
                self.report.bad_block(offset, "damaged object in container (no object "
                                      "signature): skipped to the next object")
                if nxt < 0:
                    pos = end
                    break
                pos = nxt
                continue
            if at + _OBJ_HEADER.size > end:
                pos = at
                break
            obj_size = _OBJ_HEADER.unpack_from(data, at)[3]
            if obj_size < _OBJ_HEADER.size:
                self.report.bad_block(offset, f"damaged object in container (size "
                                      f"{obj_size}): skipped to the next object")
                pos = at + 1
                continue
            if at + obj_size > end:
                pos = at
                break
            out.append(data[at:at + obj_size])
            pos = at + obj_size
        self._tail = data[pos:]
        return b"".join(out)

    def _inflate(self, payload: bytes, offset: int) -> tuple[bytes, bool]:
        """The inflated container and whether it was damaged."""
        try:
            return zlib.decompressobj().decompress(payload), False
        except zlib.error as exc:
            # salvage: what inflates before the damaged byte, in small steps
            z, out, step = zlib.decompressobj(), [], 256
            try:
                for i in range(0, len(payload), step):
                    out.append(z.decompress(payload[i:i + step]))
            except zlib.error:
                pass                          # the damaged byte: what came before is kept
            self.report.bad_block(offset, f"damaged compressed container ({_one_line(exc)}):"
                                  f" {sum(map(len, out))} bytes inflated before the damage")
            return b"".join(out), True

    def _resync(self, start: int) -> int:
        """Seek to the next ``LOBJ`` signature at or after ``start``; bytes skipped."""
        f = self.f
        f.seek(start)
        pos, carry = start, b""
        while True:
            chunk = f.read(1 << 16)
            if not chunk:
                return pos - start + len(carry)
            buf = carry + chunk
            i = buf.find(_OBJ_SIGNATURE)
            if i >= 0:
                f.seek(pos - len(carry) + i)
                return pos - len(carry) + i - start + 1
            carry = buf[-3:]
            pos += len(chunk)


class _ChunkStream(io.RawIOBase):
    """A readable binary stream over an iterator of byte strings."""

    def __init__(self, chunks: Iterator[bytes]) -> None:
        self._chunks = chunks
        self._view = memoryview(b"")

    def readable(self) -> bool:
        return True

    def readinto(self, buffer: Any) -> int:
        while not self._view:
            chunk = next(self._chunks, None)
            if chunk is None:
                return 0
            self._view = memoryview(chunk)
        n = min(len(buffer), len(self._view))
        buffer[:n] = self._view[:n]
        self._view = self._view[n:]
        return n


def _blf_messages(path: Path, report: LogReport) -> Iterator[can.Message]:
    with path.open("rb") as f:
        salvage = _BLFSalvage(f, path, report)
        size = path.stat().st_size
        if salvage.file_size and size < salvage.file_size:
            report.bad_block(size, f"file truncated: {salvage.file_size - size} of "
                             f"{salvage.file_size} bytes missing")
        yield from can.BLFReader(salvage.stream())


def read_log(path: str | Path, decoder: MotorFrameDecoder,
             report: LogReport | None = None) -> Iterator[MotorSample]:
    """Decode a CAN log (candump ``.log``, Vector ``.asc``, ``.blf``) into samples.

    The format is chosen from the suffix and parsed by python-can's readers; receive
    times are the log's timestamps. Damage is confined to where it is: a text line
    that cannot be parsed, a damaged ``.blf`` block, is skipped, counted and warned
    in ``report`` (see :class:`LogReport`), and decoding goes on. The decoder is
    flushed at the end, so its counts are final once the iterator is exhausted.
    """
    path = Path(path)
    if not path.exists():
        raise CanLogError(f"no such CAN log: {path}")
    inputs.check_file(path, "CAN log", CanLogError)    # a FIFO or a device: refused unopened
    suffix = path.suffix.lower()
    if suffix not in LOG_SUFFIXES:
        raise CanLogError(f"{path}: unknown CAN log format {path.suffix!r} "
                          f"(expected one of {', '.join(LOG_SUFFIXES)})")
    report = report if report is not None else LogReport(path)
    messages = _blf_messages(path, report) if suffix == ".blf" else _text_messages(path, report)
    for msg in messages:
        yield from decoder.feed_message(msg)
    yield from decoder.flush()
