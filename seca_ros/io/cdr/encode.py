"""CDR encoding: one compiled :class:`Shape` per message shape, one ``struct`` pack a message.

A message's shape is everything but its stamp and its doubles (frame id, joint names,
array lengths); :func:`compile_shape` walks the layout of :mod:`.layout` once for it and
turns the constant parts (strings, counts, padding) into ``s`` fields of one
``struct.Struct`` between the doubles. Padding bytes are zeros (XCDR1 leaves their value
unspecified; rmw_fastrtps leaves them uninitialised).
"""

from __future__ import annotations

import struct
from collections.abc import Sequence
from typing import Any, Protocol

from seca_ros.io.cdr.layout import (
    CLOCK,
    DIAGNOSTIC_ARRAY,
    DOUBLES,
    ENCAPSULATION,
    FLOAT64,
    HEADER_LEN,
    JOINT_STATE,
    OCTET,
    POINT_STAMPED,
    STRING,
    STRINGS,
    TIME,
    WRENCH_STAMPED,
    Fixed,
    Seq,
    align,
    split_stamp,
)

_U32 = struct.Struct("<I")


class Shape:
    """One message shape: ``pack(stamp_ns, doubles)`` serializes a message of it, where
    ``doubles`` holds one sequence per float64 field (``float64[]`` or ``Fixed``)."""

    __slots__ = ("consts", "struct", "timed")

    def __init__(self, fmt: str, consts: list[bytes], timed: bool) -> None:
        self.struct = struct.Struct(fmt)
        self.consts = consts  # the constant bytes before each float64 field, and after the last
        self.timed = timed  # the first field is the stamp

    def pack(self, stamp_ns: int | None, doubles: Sequence[Sequence[float]]) -> bytes:
        consts = self.consts
        args: list[Any] = [ENCAPSULATION, *split_stamp(stamp_ns)] if self.timed else [
            ENCAPSULATION]
        for k, values in enumerate(doubles):
            args.append(consts[k])
            args += values
        args.append(consts[-1])
        return self.struct.pack(*args)


class _Compiler:
    """Walks a layout with a message's values, collecting constant bytes between the
    float64 fields (which stay format fields)."""

    def __init__(self) -> None:
        self.fmt = [f"<{HEADER_LEN}s"]  # the encapsulation header
        self.consts: list[bytes] = []
        self.buf = bytearray()
        self.pos = HEADER_LEN  # offset in the payload
        self.timed = False

    def _pad(self, n: int) -> None:
        pad = align(self.pos, n) - self.pos
        self.buf += bytes(pad)
        self.pos += pad

    def _count(self, n: int) -> None:
        self._pad(4)
        self.buf += _U32.pack(n)
        self.pos += 4

    def _string(self, text: str) -> None:
        raw = text.encode("utf-8")
        self._count(len(raw) + 1)
        self.buf += raw + b"\x00"
        self.pos += len(raw) + 1

    def _doubles(self, n: int) -> None:
        if n:  # Fast CDR aligns a sequence's elements only when there is one
            self._pad(8)
        self._flush()
        self.fmt.append(f"{n}d")
        self.pos += 8 * n

    def _flush(self) -> None:
        self.fmt.append(f"{len(self.buf)}s")
        self.consts.append(bytes(self.buf))
        self.buf.clear()

    def fields(self, layout: tuple, values: Sequence[Any]) -> None:
        for kind, value in zip(layout, values, strict=True):
            if kind is TIME:
                if self.pos != HEADER_LEN:
                    raise ValueError("a stamp is encoded only as a message's first field")
                self.fmt.append("iI")
                self.pos += 8
                self.timed = True
            elif kind is STRING:
                self._string(value)
            elif kind is STRINGS:
                self._count(len(value))
                for text in value:
                    self._string(text)
            elif kind is DOUBLES:
                self._count(value)  # the length: the doubles come with each message
                self._doubles(value)
            elif kind is OCTET:
                self.buf.append(int(value) & 0xFF)
                self.pos += 1
            elif isinstance(kind, Fixed):
                self._doubles(kind.count)
            elif isinstance(kind, Seq):
                self._count(len(value))
                for item in value:
                    self.fields(kind.fields, item)
            else:
                raise ValueError(f"unknown CDR field kind {kind!r}")

    def shape(self) -> Shape:
        self._flush()
        return Shape("".join(self.fmt), self.consts, self.timed)


def compile_shape(layout: tuple, values: Sequence[Any]) -> Shape:
    """The :class:`Shape` of ``layout`` (:mod:`.layout`) for ``values``: one per field,
    where a ``float64[]`` field gives its length and a ``Fixed`` or ``TIME`` field
    anything (its value comes with each message)."""
    c = _Compiler()
    c.fields(layout, values)
    return c.shape()


# Shapes are few in practice (a node's frame ids and joint names): a bounded cache.
_SHAPES: dict[tuple, Shape] = {}


def _cached(key: tuple, layout: tuple, values: Sequence[Any]) -> Shape:
    shape = _SHAPES.get(key)
    if shape is None:
        if len(_SHAPES) > 256:
            _SHAPES.clear()
        shape = _SHAPES[key] = compile_shape(layout, values)
    return shape


def encode_joint_state(
    stamp_ns: int,
    frame_id: str,
    names: Sequence[str],
    position: Sequence[float],
    velocity: Sequence[float],
    effort: Sequence[float],
) -> bytes:
    """Serialize a ``sensor_msgs/msg/JointState``; stamp in ns since the clock's epoch."""
    names = tuple(names)
    lens = (len(position), len(velocity), len(effort))
    shape = _cached(("js", frame_id, names, lens), JOINT_STATE,
                    (None, frame_id, names, *lens))
    return shape.pack(stamp_ns, (position, velocity, effort))


def encode_wrench_stamped(
    stamp_ns: int,
    frame_id: str,
    force: Sequence[float] = (0.0, 0.0, 0.0),
    torque: Sequence[float] = (0.0, 0.0, 0.0),
) -> bytes:
    """Serialize a ``geometry_msgs/msg/WrenchStamped``: force (x, y, z) [N], torque [N·m]."""
    shape = _cached(("wrench", frame_id), WRENCH_STAMPED, (None, frame_id, None))
    return shape.pack(stamp_ns, ((*force, *torque),))


def encode_point_stamped(
    stamp_ns: int, frame_id: str, point: Sequence[float] = (0.0, 0.0, 0.0)
) -> bytes:
    """Serialize a ``geometry_msgs/msg/PointStamped``: point (x, y, z) [m] (the kiss
    point topics of INTERFACES.md: ``point.x`` = plate travel)."""
    shape = _cached(("point", frame_id), POINT_STAMPED, (None, frame_id, None))
    return shape.pack(stamp_ns, (point,))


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
    rows = [(st.level, st.name, st.message, st.hardware_id, st.values) for st in statuses]
    return compile_shape(DIAGNOSTIC_ARRAY, (None, frame_id, rows)).pack(stamp_ns, ())


def encode_float64(value: float) -> bytes:
    """Serialize a ``std_msgs/msg/Float64``."""
    return _cached(("float64",), FLOAT64, (None,)).pack(None, ((value,),))


def encode_clock(stamp_ns: int) -> bytes:
    """Serialize a ``rosgraph_msgs/msg/Clock`` carrying ``stamp_ns`` [ns]."""
    return _cached(("clock",), CLOCK, (None,)).pack(stamp_ns, ())
