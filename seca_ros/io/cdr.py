"""Hand-written CDR codecs for the few message types seca_ros exchanges.

Encoding is XCDR1 little-endian ("CDR_LE"), the format rmw_fastrtps puts on the
wire and rosbag2 stores in MCAP: the 4-byte encapsulation header ``00 01 00 00``,
then the fields in declaration order, each primitive aligned to its own size
(max 8) counted from the end of the header. Strings are a uint32 length that
includes the terminating NUL, the UTF-8 bytes and the NUL; sequences are a
uint32 element count then the elements.

Why not ``rclpy.serialization``: it needs rclpy (the core and offline analysis
must not), costs ~9 µs a message to serialize and ~17 µs to deserialize, and
the batch decoder below turns a million JointState payloads into numpy arrays
in well under a second.

Padding bytes: XCDR1 leaves their value unspecified and rmw_fastrtps leaves them
uninitialised (and its ``serialize_message`` may return a few slack bytes past
the end, from its size estimate). These encoders write zeros; every byte the
format defines is identical to ``rclpy.serialization.serialize_message``
(pinned in ``test/io/test_cdr.py``), and each codec here reads rclpy's output.

Times are integer nanoseconds (``stamp_ns``) on the wire as ``builtin_interfaces/Time``
(int32 sec, uint32 nanosec); forces in N, torques in N·m, as the caller gives them.
"""

from __future__ import annotations

import struct
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from seca_ros.errors import SecaError

ENCAPSULATION = b"\x00\x01\x00\x00"
_HEADER_LEN = 4  # alignment is counted from the end of the encapsulation header
_NS = 1_000_000_000
_INT32_MIN, _INT32_MAX = -(2**31), 2**31 - 1

_U32 = struct.Struct("<I")
_TIME = struct.Struct("<iI")
_F64 = struct.Struct("<d")
_VEC3 = struct.Struct("<3d")
_VEC6 = struct.Struct("<6d")
_ZEROS = bytes(16)


class CdrError(SecaError, ValueError):
    """Malformed or unsupported CDR payload; ``str()`` is one line."""


@dataclass(frozen=True, slots=True)
class JointStateData:
    """A decoded ``sensor_msgs/msg/JointState``; stamp in ns, SI units."""

    stamp_ns: int
    frame_id: str
    names: tuple[str, ...]
    position: tuple[float, ...]
    velocity: tuple[float, ...]
    effort: tuple[float, ...]


@dataclass(frozen=True, slots=True)
class WrenchStampedData:
    """A decoded ``geometry_msgs/msg/WrenchStamped``: force [N], torque [N·m]."""

    stamp_ns: int
    frame_id: str
    force: tuple[float, float, float]
    torque: tuple[float, float, float]


@dataclass(frozen=True, slots=True)
class PointStampedData:
    """A decoded ``geometry_msgs/msg/PointStamped``: point (x, y, z) [m]."""

    stamp_ns: int
    frame_id: str
    point: tuple[float, float, float]


@dataclass(frozen=True, slots=True)
class JointStateBatch:
    """Many JointState messages as columns (one joint each).

    ``stamp_ns`` int64 [ns]; ``position`` [rad], ``velocity`` [rad/s], ``effort``
    (the actuator's effort input, V for seca) float64, NaN where a message lacks
    the joint; ``valid`` is True where the payload decoded and the joint has a
    (non-NaN) value in all three arrays.
    """

    stamp_ns: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    effort: np.ndarray
    valid: np.ndarray

    def __len__(self) -> int:
        return int(self.stamp_ns.shape[0])


# ---------------------------------------------------------------- encoding


class _Encoder:
    """Append-only CDR writer; ``pos`` counts from the end of the header."""

    __slots__ = ("buf",)

    def __init__(self) -> None:
        self.buf = bytearray(ENCAPSULATION)

    def align(self, n: int) -> None:
        pad = -(len(self.buf) - _HEADER_LEN) % n
        if pad:
            self.buf += b"\x00" * pad

    def time(self, stamp_ns: int) -> None:
        sec, nsec = divmod(int(stamp_ns), _NS)
        if not _INT32_MIN <= sec <= _INT32_MAX:
            raise CdrError(f"stamp {stamp_ns} ns does not fit builtin_interfaces/Time")
        self.align(4)
        self.buf += _TIME.pack(sec, nsec)

    def string(self, text: str) -> None:
        raw = text.encode("utf-8")
        self.align(4)
        self.buf += _U32.pack(len(raw) + 1)
        self.buf += raw
        self.buf += b"\x00"

    def doubles(self, values: Sequence[float]) -> None:
        self.align(4)
        n = len(values)
        self.buf += _U32.pack(n)
        if n:  # Fast CDR aligns only when there is an element to align
            self.align(8)
            self.buf += struct.pack(f"<{n}d", *values)

    def header(self, stamp_ns: int, frame_id: str) -> None:
        self.time(stamp_ns)
        self.string(frame_id)


# Per-layout cache for JointState: everything after the stamp except the doubles is
# fixed for a given frame_id, joint names and array lengths, so one precompiled
# Struct packs the whole variable part (padding as "x") in a single call.
_JS_CACHE: dict[tuple, tuple[bytes, struct.Struct]] = {}


def _joint_state_layout(frame_id: str, names: tuple[str, ...], lens: tuple[int, int, int]):
    fixed = bytearray()
    pos = 8  # body offset after the stamp

    def put(chunk: bytes) -> None:
        nonlocal pos
        fixed.extend(chunk)
        pos += len(chunk)

    def string(text: str) -> None:
        raw = text.encode("utf-8")
        put(_U32.pack(len(raw) + 1) + raw + b"\x00")
        put(b"\x00" * (-pos % 4))

    string(frame_id)
    put(_U32.pack(len(names)))
    for name in names:
        string(name)
    fmt = ["<"]
    for n in lens:
        fmt.append("I")
        pos += 4
        if n:  # Fast CDR aligns a sequence's elements only when there is one
            pad = -pos % 8
            fmt.append(f"{pad}x{n}d" if pad else f"{n}d")
            pos += pad + 8 * n
    return bytes(fixed), struct.Struct("".join(fmt))


def encode_joint_state(
    stamp_ns: int,
    frame_id: str,
    names: Sequence[str],
    position: Sequence[float],
    velocity: Sequence[float],
    effort: Sequence[float],
) -> bytes:
    """Serialize a ``sensor_msgs/msg/JointState``; stamp in ns since the clock's epoch."""
    lens = (len(position), len(velocity), len(effort))
    key = (frame_id, tuple(names), lens)
    entry = _JS_CACHE.get(key)
    if entry is None:
        if len(_JS_CACHE) > 256:  # bounded: layouts are few in practice
            _JS_CACHE.clear()
        entry = _JS_CACHE[key] = _joint_state_layout(frame_id, key[1], lens)
    fixed, arrays = entry
    sec, nsec = divmod(int(stamp_ns), _NS)
    if not _INT32_MIN <= sec <= _INT32_MAX:
        raise CdrError(f"stamp {stamp_ns} ns does not fit builtin_interfaces/Time")
    return b"".join(
        (
            ENCAPSULATION,
            _TIME.pack(sec, nsec),
            fixed,
            arrays.pack(lens[0], *position, lens[1], *velocity, lens[2], *effort),
        )
    )


def encode_wrench_stamped(
    stamp_ns: int,
    frame_id: str,
    force: Sequence[float] = (0.0, 0.0, 0.0),
    torque: Sequence[float] = (0.0, 0.0, 0.0),
) -> bytes:
    """Serialize a ``geometry_msgs/msg/WrenchStamped``: force (x, y, z) [N], torque [N·m]."""
    sec, nsec = divmod(int(stamp_ns), _NS)
    if not _INT32_MIN <= sec <= _INT32_MAX:
        raise CdrError(f"stamp {stamp_ns} ns does not fit builtin_interfaces/Time")
    raw = frame_id.encode("utf-8")
    pad = -(12 + len(raw) + 1) % 8  # the Vector3 doubles align to 8
    fx, fy, fz = force
    tx, ty, tz = torque
    return b"".join(
        (
            ENCAPSULATION,
            _TIME.pack(sec, nsec),
            _U32.pack(len(raw) + 1),
            raw,
            _ZEROS[: 1 + pad],
            _VEC6.pack(fx, fy, fz, tx, ty, tz),
        )
    )


def encode_point_stamped(
    stamp_ns: int, frame_id: str, point: Sequence[float] = (0.0, 0.0, 0.0)
) -> bytes:
    """Serialize a ``geometry_msgs/msg/PointStamped``: point (x, y, z) [m] (the kiss
    point topics of INTERFACES.md: ``point.x`` = plate travel)."""
    sec, nsec = divmod(int(stamp_ns), _NS)
    if not _INT32_MIN <= sec <= _INT32_MAX:
        raise CdrError(f"stamp {stamp_ns} ns does not fit builtin_interfaces/Time")
    raw = frame_id.encode("utf-8")
    pad = -(12 + len(raw) + 1) % 8  # the Point doubles align to 8
    x, y, z = point
    return b"".join(
        (
            ENCAPSULATION,
            _TIME.pack(sec, nsec),
            _U32.pack(len(raw) + 1),
            raw,
            _ZEROS[: 1 + pad],
            _VEC3.pack(x, y, z),
        )
    )


class DiagnosticStatusLike(Protocol):
    """What :func:`encode_diagnostic_array` reads of a status (e.g.
    ``seca_ros.io.can_diag.DiagStatus``): level 0-3, texts, (key, value) pairs."""

    level: int
    name: str
    message: str
    hardware_id: str
    values: Sequence[tuple[str, str]]


def encode_diagnostic_array(
    stamp_ns: int, statuses: Sequence[DiagnosticStatusLike], frame_id: str = ""
) -> bytes:
    """Serialize a ``diagnostic_msgs/msg/DiagnosticArray`` (``level`` is a ``byte``)."""
    enc = _Encoder()
    enc.header(stamp_ns, frame_id)
    enc.align(4)
    enc.buf += _U32.pack(len(statuses))
    for st in statuses:
        enc.buf.append(int(st.level) & 0xFF)
        enc.string(st.name)
        enc.string(st.message)
        enc.string(st.hardware_id)
        enc.align(4)
        enc.buf += _U32.pack(len(st.values))
        for key, value in st.values:
            enc.string(key)
            enc.string(value)
    return bytes(enc.buf)


def encode_float64(value: float) -> bytes:
    """Serialize a ``std_msgs/msg/Float64``."""
    return ENCAPSULATION + _F64.pack(value)


def encode_clock(stamp_ns: int) -> bytes:
    """Serialize a ``rosgraph_msgs/msg/Clock`` carrying ``stamp_ns`` [ns]."""
    enc = _Encoder()
    enc.time(stamp_ns)
    return bytes(enc.buf)


# ---------------------------------------------------------------- decoding


class _Decoder:
    """Bounds-checked CDR reader over one payload."""

    __slots__ = ("data", "pos", "end")

    def __init__(self, data: bytes | bytearray | memoryview) -> None:
        if len(data) < _HEADER_LEN:
            raise CdrError(f"CDR payload of {len(data)} bytes is shorter than its header")
        if bytes(data[:2]) != b"\x00\x01":
            raise CdrError(
                f"unsupported CDR encapsulation {bytes(data[:2]).hex()} (expected 0001, CDR_LE)"
            )
        self.data = data
        self.pos = _HEADER_LEN
        self.end = len(data)

    def align(self, n: int) -> None:
        self.pos += -(self.pos - _HEADER_LEN) % n

    def need(self, n: int) -> None:
        if self.pos + n > self.end:
            raise CdrError(f"CDR payload truncated at byte {self.pos} (needs {n} more)")

    def u32(self) -> int:
        self.align(4)
        self.need(4)
        (v,) = _U32.unpack_from(self.data, self.pos)
        self.pos += 4
        return v

    def time(self) -> int:
        self.align(4)
        self.need(8)
        sec, nsec = _TIME.unpack_from(self.data, self.pos)
        self.pos += 8
        return sec * _NS + nsec

    def string(self) -> str:
        n = self.u32()
        if n == 0:  # tolerated: some writers send 0 for an empty string
            return ""
        self.need(n)
        raw = bytes(self.data[self.pos : self.pos + n - 1])
        self.pos += n
        try:
            return raw.decode("utf-8")
        except UnicodeDecodeError as exc:
            raise CdrError(f"CDR string is not UTF-8 at byte {self.pos - n}") from exc

    def doubles(self) -> tuple[float, ...]:
        n = self.u32()
        if n == 0:
            return ()
        self.align(8)
        self.need(8 * n)
        values = struct.unpack_from(f"<{n}d", self.data, self.pos)
        self.pos += 8 * n
        return values

    def vec(self, count: int) -> tuple[float, ...]:
        self.align(8)
        self.need(8 * count)
        values = struct.unpack_from(f"<{count}d", self.data, self.pos)
        self.pos += 8 * count
        return values


def _check_header(data: bytes | bytearray | memoryview) -> None:
    if len(data) < _HEADER_LEN:
        raise CdrError(f"CDR payload of {len(data)} bytes is shorter than its header")
    if data[0] != 0 or data[1] != 1:
        raise CdrError(
            f"unsupported CDR encapsulation {bytes(data[:2]).hex()} (expected 0001, CDR_LE)"
        )


def _string_at(data: bytes | bytearray | memoryview, pos: int) -> tuple[str, int]:
    """The string whose length field is at the 4-aligned ``pos``; returns (text, end)."""
    (n,) = _U32.unpack_from(data, pos)
    pos += 4
    end = pos + n
    if end > len(data):
        raise CdrError(f"CDR string of {n} bytes at byte {pos} runs past the payload")
    text = bytes(data[pos : end - 1]).decode("utf-8") if n else ""
    return text, end


def _doubles_at(data: bytes | bytearray | memoryview, pos: int) -> tuple[tuple[float, ...], int]:
    """The float64 sequence whose count is at ``pos`` (4-aligned); returns (values, end)."""
    pos += -(pos - _HEADER_LEN) % 4
    (n,) = _U32.unpack_from(data, pos)
    pos += 4
    if n == 0:
        return (), pos
    pos += -(pos - _HEADER_LEN) % 8
    if pos + 8 * n > len(data):
        raise CdrError(f"CDR sequence of {n} doubles at byte {pos} runs past the payload")
    return struct.unpack_from(f"<{n}d", data, pos), pos + 8 * n


def decode_joint_state(data: bytes | bytearray | memoryview) -> JointStateData:
    """Parse a serialized ``sensor_msgs/msg/JointState``; raises :class:`CdrError`."""
    _check_header(data)
    try:
        sec, nsec = _TIME.unpack_from(data, 4)
        frame_id, pos = _string_at(data, 12)
        pos += -(pos - _HEADER_LEN) % 4
        (count,) = _U32.unpack_from(data, pos)
        pos += 4
        if count > len(data):
            raise CdrError(f"CDR name count {count} exceeds the payload")
        names = []
        for _ in range(count):
            name, pos = _string_at(data, pos)
            names.append(name)
            pos += -(pos - _HEADER_LEN) % 4
        position, pos = _doubles_at(data, pos)
        velocity, pos = _doubles_at(data, pos)
        effort, pos = _doubles_at(data, pos)
    except struct.error as exc:
        raise CdrError(f"CDR JointState payload of {len(data)} bytes is truncated") from exc
    except UnicodeDecodeError as exc:
        raise CdrError("CDR JointState string is not UTF-8") from exc
    return JointStateData(sec * _NS + nsec, frame_id, tuple(names), position, velocity, effort)


def decode_wrench_stamped(data: bytes | bytearray | memoryview) -> WrenchStampedData:
    """Parse a serialized ``geometry_msgs/msg/WrenchStamped``; raises :class:`CdrError`."""
    _check_header(data)
    try:
        sec, nsec = _TIME.unpack_from(data, 4)
        frame_id, pos = _string_at(data, 12)
        pos += -(pos - _HEADER_LEN) % 8
        fx, fy, fz, tx, ty, tz = _VEC6.unpack_from(data, pos)
    except struct.error as exc:
        raise CdrError(f"CDR WrenchStamped payload of {len(data)} bytes is truncated") from exc
    except UnicodeDecodeError as exc:
        raise CdrError("CDR WrenchStamped string is not UTF-8") from exc
    return WrenchStampedData(sec * _NS + nsec, frame_id, (fx, fy, fz), (tx, ty, tz))


def decode_point_stamped(data: bytes | bytearray | memoryview) -> PointStampedData:
    """Parse a serialized ``geometry_msgs/msg/PointStamped``; raises :class:`CdrError`."""
    _check_header(data)
    try:
        sec, nsec = _TIME.unpack_from(data, 4)
        frame_id, pos = _string_at(data, 12)
        pos += -(pos - _HEADER_LEN) % 8
        x, y, z = _VEC3.unpack_from(data, pos)
    except struct.error as exc:
        raise CdrError(f"CDR PointStamped payload of {len(data)} bytes is truncated") from exc
    except UnicodeDecodeError as exc:
        raise CdrError("CDR PointStamped string is not UTF-8") from exc
    return PointStampedData(sec * _NS + nsec, frame_id, (x, y, z))


def decode_float64(data: bytes | bytearray | memoryview) -> float:
    """Parse a serialized ``std_msgs/msg/Float64``."""
    dec = _Decoder(data)
    return dec.vec(1)[0]


def decode_clock(data: bytes | bytearray | memoryview) -> int:
    """Parse a serialized ``rosgraph_msgs/msg/Clock``; returns the time in ns."""
    return _Decoder(data).time()


def header_stamp_ns(data: bytes | bytearray | memoryview) -> int:
    """The ``header.stamp`` [ns] of any message whose first field is a std_msgs/Header."""
    return _Decoder(data).time()


# ---------------------------------------------------------------- batch decoding


@dataclass(frozen=True, slots=True)
class _Layout:
    """Where one JointState payload keeps its fields; identical for every payload
    of the same length whose length/count fields hold the same values."""

    checks: tuple[tuple[int, int], ...]  # (offset, expected uint32) of every length/count
    names_span: tuple[int, int]  # byte range of the name sequence (count .. last NUL)
    joint: int  # index of the selected joint, -1 if absent
    position: int  # offset of the selected double, -1 if absent
    velocity: int
    effort: int


def _layout(data: bytes, joint: int | str) -> _Layout:
    dec = _Decoder(data)
    checks: list[tuple[int, int]] = []

    def count() -> int:
        dec.align(4)
        off = dec.pos
        n = dec.u32()
        checks.append((off, n))
        return n

    dec.time()
    flen = count()
    dec.need(flen)
    dec.pos += flen
    n_names = count()
    names_start = checks[-1][0]
    names = []
    for _ in range(n_names):
        slen = count()
        dec.need(slen)
        names.append(bytes(data[dec.pos : dec.pos + max(slen - 1, 0)]).decode("utf-8", "replace"))
        dec.pos += slen
    names_span = (names_start, dec.pos)
    if isinstance(joint, str):
        idx = names.index(joint) if joint in names else -1
    else:
        idx = joint
    offsets = []
    for _ in range(3):
        n = count()
        if n:
            dec.align(8)
            dec.need(8 * n)
        offsets.append(dec.pos + 8 * idx if 0 <= idx < n else -1)
        dec.pos += 8 * n
    return _Layout(tuple(checks), names_span, idx, *offsets)


def _column(matrix: np.ndarray, offset: int) -> np.ndarray:
    if offset < 0:
        return np.full(matrix.shape[0], np.nan)
    return matrix[:, offset : offset + 8].view("<f8")[:, 0]


def _decode_group(
    matrix: np.ndarray, first: bytes, joint: int | str
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Vectorised decode of equal-length payloads stacked as rows of ``matrix``
    (uint8, shape (n, L)). Returns the four columns and a mask of the rows that
    share ``first``'s layout (the others must take the exact path)."""
    lay = _layout(first, joint)
    ok = (matrix[:, 0] == 0) & (matrix[:, 1] == 1)
    for off, val in lay.checks:
        ok &= matrix[:, off : off + 4].view("<u4")[:, 0] == val
    if isinstance(joint, str):
        a, b = lay.names_span
        ref = np.frombuffer(first, np.uint8, b - a, a)
        ok &= (matrix[:, a:b] == ref).all(axis=1)
    sec = matrix[:, 4:8].view("<i4")[:, 0].astype(np.int64)
    nsec = matrix[:, 8:12].view("<u4")[:, 0].astype(np.int64)
    stamp = sec * _NS + nsec
    return (
        stamp,
        _column(matrix, lay.position),
        _column(matrix, lay.velocity),
        _column(matrix, lay.effort),
        ok,
    )


def _pick(values: tuple[float, ...], idx: int) -> float:
    return values[idx] if 0 <= idx < len(values) else float("nan")


def _decode_rows_exact(
    payloads: Sequence[bytes], rows: np.ndarray, joint: int | str, out: JointStateBatch
) -> None:
    """The slow, exact path: ``payloads[k]`` goes to row ``rows[k]`` of ``out``."""
    for data, i in zip(payloads, rows.tolist(), strict=True):
        try:
            js = decode_joint_state(data)
        except CdrError:
            out.valid[i] = False
            continue
        if isinstance(joint, str):
            idx = js.names.index(joint) if joint in js.names else -1
        else:
            idx = joint
        p, v, e = _pick(js.position, idx), _pick(js.velocity, idx), _pick(js.effort, idx)
        out.stamp_ns[i] = js.stamp_ns
        out.position[i], out.velocity[i], out.effort[i] = p, v, e
        out.valid[i] = not (p != p or v != v or e != e)  # NaN marks a missing value


def decode_joint_states_batch(payloads: Sequence[bytes], joint: int | str = 0) -> JointStateBatch:
    """Decode many serialized JointState messages into columns for one joint.

    ``joint`` is an index into the arrays or a joint name. Payloads are grouped
    by length; each group is stacked into one uint8 matrix and its fields read
    as numpy views at the offsets of the group's first message, after checking
    that every row has the same length/count fields (hence the same layout).
    Rows that differ, and malformed payloads, take the exact decoder; malformed
    ones come back with ``valid`` False.
    """
    n = len(payloads)
    out = JointStateBatch(
        stamp_ns=np.zeros(n, np.int64),
        position=np.full(n, np.nan),
        velocity=np.full(n, np.nan),
        effort=np.full(n, np.nan),
        valid=np.zeros(n, bool),
    )
    if n == 0:
        return out
    lengths = np.fromiter(map(len, payloads), np.int64, n)
    groups: list[tuple[int, np.ndarray | None]]
    if (lengths == lengths[0]).all():
        groups = [(int(lengths[0]), None)]
    else:
        groups = [(int(L), np.flatnonzero(lengths == L)) for L in np.unique(lengths)]
    for L, rows in groups:
        members = payloads if rows is None else [payloads[i] for i in rows.tolist()]
        idx = np.arange(n) if rows is None else rows
        decode_matrix_into(members, L, idx, joint, out)
    return out


def decode_matrix_into(
    members: Sequence[bytes] | np.ndarray,
    length: int,
    rows: np.ndarray,
    joint: int | str,
    out: JointStateBatch,
) -> None:
    """Decode equal-length payloads into ``out`` at ``rows``.

    ``members`` is either the payloads or an already stacked uint8 matrix of
    shape (len(rows), length): the bag reader gathers one straight from a
    decompressed chunk without creating a bytes object per message."""
    if isinstance(members, np.ndarray):
        matrix = members
    else:
        matrix = np.frombuffer(b"".join(members), np.uint8).reshape(len(members), length)
    try:
        stamp, pos, vel, eff, ok = _decode_group(matrix, matrix[0].tobytes(), joint)
    except CdrError:  # the first payload is malformed: every row takes the exact path
        ok = np.zeros(matrix.shape[0], bool)
    else:
        sel = rows[ok]
        out.stamp_ns[sel] = stamp[ok]
        out.position[sel] = pos[ok]
        out.velocity[sel] = vel[ok]
        out.effort[sel] = eff[ok]
        out.valid[sel] = ~(np.isnan(pos[ok]) | np.isnan(vel[ok]) | np.isnan(eff[ok]))
    bad = np.flatnonzero(~ok)
    if bad.size:
        _decode_rows_exact([matrix[i].tobytes() for i in bad.tolist()], rows[bad], joint, out)
