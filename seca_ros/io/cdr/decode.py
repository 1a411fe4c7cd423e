"""CDR decoding: one bounds-checked :class:`Reader` walks a payload by its layout
(:mod:`.layout`); every per-message decoder and the column decoder's layout probe
(:mod:`.columns`) use it. Errors are :class:`~.layout.CdrError` (one line)."""

from __future__ import annotations

import struct
from dataclasses import dataclass
from typing import Any

from seca_ros.io.cdr.layout import (
    CLOCK,
    DOUBLES,
    FLOAT64,
    HEADER_LEN,
    JOINT_STATE,
    NS,
    OCTET,
    POINT_STAMPED,
    STRING,
    STRINGS,
    TIME,
    WRENCH_STAMPED,
    CdrError,
    Fixed,
    Seq,
    check_encapsulation,
)

Buffer = bytes | bytearray | memoryview
_U32 = struct.Struct("<I")
_TIME = struct.Struct("<iI")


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


class Reader:
    """Walks one payload by a layout. ``counts``, if a list, receives the (offset, value)
    of every length/count field read; :meth:`fields` ``spans`` the byte range of each
    field (from before its alignment to its end)."""

    __slots__ = ("counts", "data", "end", "pos")

    def __init__(self, data: Buffer, counts: list[tuple[int, int]] | None = None) -> None:
        check_encapsulation(data)
        self.data = data
        self.pos = HEADER_LEN
        self.end = len(data)
        self.counts = counts

    def _take(self, n: int, size: int) -> int:
        """Start of the next ``n`` bytes aligned to ``size``; they must be in the payload."""
        pos = self.pos
        pos += -(pos - HEADER_LEN) % size
        if pos + n > self.end:
            raise CdrError(f"CDR payload truncated at byte {pos} (needs {n} more)")
        self.pos = pos + n
        return pos

    def count(self) -> int:
        pos = self._take(4, 4)
        (n,) = _U32.unpack_from(self.data, pos)
        if self.counts is not None:
            self.counts.append((pos, n))
        return n

    def string(self) -> str:
        n = self.count()
        if n == 0:  # tolerated: some writers send 0 for an empty string
            return ""
        pos = self._take(n, 1)
        try:
            return str(self.data[pos : pos + n - 1], "utf-8")
        except UnicodeDecodeError as exc:
            raise CdrError(f"CDR string is not UTF-8 at byte {pos}") from exc

    def doubles(self, n: int) -> tuple[float, ...]:
        if n == 0:  # Fast CDR aligns a sequence's elements only when there is one
            return ()
        if n > self.end:
            raise CdrError(f"CDR sequence of {n} doubles exceeds the payload")
        return struct.unpack_from(f"<{n}d", self.data, self._take(8 * n, 8))

    def _sized(self) -> int:
        n = self.count()
        if n > self.end:  # every element takes at least one byte
            raise CdrError(f"CDR count {n} exceeds the payload")
        return n

    def fields(self, layout: tuple, spans: list[tuple[int, int]] | None = None) -> list[Any]:
        """The values of ``layout``'s fields: a stamp [ns], str, tuples of str or float,
        a byte as int, a list of lists for a sequence of structs."""
        out: list[Any] = []
        for kind in layout:
            start = self.pos
            if kind is TIME:
                sec, nsec = _TIME.unpack_from(self.data, self._take(8, 4))
                out.append(sec * NS + nsec)
            elif kind is STRING:
                out.append(self.string())
            elif kind is STRINGS:
                out.append(tuple([self.string() for _ in range(self._sized())]))
            elif kind is DOUBLES:
                out.append(self.doubles(self.count()))
            elif kind is OCTET:
                out.append(self.data[self._take(1, 1)])
            elif isinstance(kind, Fixed):
                out.append(self.doubles(kind.count))
            elif isinstance(kind, Seq):
                out.append([self.fields(kind.fields) for _ in range(self._sized())])
            else:
                raise ValueError(f"unknown CDR field kind {kind!r}")
            if spans is not None:
                spans.append((start, self.pos))
        return out


def decode_joint_state(data: Buffer) -> JointStateData:
    """Parse a serialized ``sensor_msgs/msg/JointState``; raises :class:`CdrError`."""
    return JointStateData(*Reader(data).fields(JOINT_STATE))


def decode_wrench_stamped(data: Buffer) -> WrenchStampedData:
    """Parse a serialized ``geometry_msgs/msg/WrenchStamped``; raises :class:`CdrError`."""
    stamp, frame_id, v = Reader(data).fields(WRENCH_STAMPED)
    return WrenchStampedData(stamp, frame_id, v[:3], v[3:])


def decode_point_stamped(data: Buffer) -> PointStampedData:
    """Parse a serialized ``geometry_msgs/msg/PointStamped``; raises :class:`CdrError`."""
    return PointStampedData(*Reader(data).fields(POINT_STAMPED))


def decode_stamped_doubles(data: Buffer, count: int) -> tuple[int, tuple[float, ...]]:
    """(header stamp [ns], the ``count`` doubles after the header) of a header-then-doubles
    message (WrenchStamped: 6, PointStamped: 3); raises :class:`CdrError`."""
    stamp, _frame_id, values = Reader(data).fields(
        WRENCH_STAMPED if count == 6 else POINT_STAMPED)
    return stamp, values


def decode_float64(data: Buffer) -> float:
    """Parse a serialized ``std_msgs/msg/Float64``."""
    return Reader(data).fields(FLOAT64)[0][0]


def decode_clock(data: Buffer) -> int:
    """Parse a serialized ``rosgraph_msgs/msg/Clock``; returns the time in ns."""
    return Reader(data).fields(CLOCK)[0]


def header_stamp_ns(data: Buffer) -> int:
    """The ``header.stamp`` [ns] of any message whose first field is a std_msgs/Header."""
    return Reader(data).fields(CLOCK)[0]
