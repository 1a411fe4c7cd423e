"""The XCDR1 layout of the messages seca_ros exchanges, described once.

A message is a tuple of field kinds in declaration order; :mod:`.encode` packs
values by it, :mod:`.decode` reads them back by it, and :mod:`.columns` reads
many payloads at the offsets the same walk finds. Alignment is counted from the
end of the 4-byte encapsulation header (:func:`align`).
"""

from __future__ import annotations

from dataclasses import dataclass

from seca_ros.errors import SecaError

ENCAPSULATION = b"\x00\x01\x00\x00"  # CDR_LE, no options
HEADER_LEN = 4
NS = 1_000_000_000
_INT32_MIN, _INT32_MAX = -(2**31), 2**31 - 1

# field kinds
TIME = "builtin_interfaces/Time"  # int32 sec, uint32 nanosec; the value is a stamp in ns
STRING = "string"  # uint32 length including the NUL, UTF-8 bytes, NUL
STRINGS = "string[]"  # uint32 count, then the strings
DOUBLES = "float64[]"  # uint32 count, then (8-aligned, if any) the doubles
OCTET = "byte"


@dataclass(frozen=True, slots=True)
class Fixed:
    """``float64[count]`` inline (Vector3, Point: 8-aligned doubles, no count)."""

    count: int


@dataclass(frozen=True, slots=True)
class Seq:
    """A sequence of structs (uint32 count, then each struct's ``fields``)."""

    fields: tuple


HEADER = (TIME, STRING)  # std_msgs/Header: stamp, frame_id
JOINT_STATE = (*HEADER, STRINGS, DOUBLES, DOUBLES, DOUBLES)  # name, position, velocity, effort
WRENCH_STAMPED = (*HEADER, Fixed(6))  # force (x, y, z) [N], torque (x, y, z) [N·m]
POINT_STAMPED = (*HEADER, Fixed(3))  # point (x, y, z) [m]
DIAGNOSTIC_ARRAY = (
    *HEADER,
    # status[]: level, name, message, hardware_id, values[] (key, value)
    Seq((OCTET, STRING, STRING, STRING, Seq((STRING, STRING)))),
)
CLOCK = (TIME,)
FLOAT64 = (Fixed(1),)

#: The header-then-doubles types and their number of doubles (the column decoder's).
STAMPED_DOUBLES = {"geometry_msgs/msg/WrenchStamped": 6, "geometry_msgs/msg/PointStamped": 3}


class CdrError(SecaError, ValueError):
    """Malformed or unsupported CDR payload; ``str()`` is one line."""


def align(pos, n: int):  # noqa: ANN001, ANN201 - an int or a numpy array of offsets
    """``pos`` (bytes from the start of the payload) rounded up to a multiple of ``n``
    counted from the end of the encapsulation header."""
    return pos + (-(pos - HEADER_LEN) % n)


def split_stamp(stamp_ns: int) -> tuple[int, int]:
    """(sec, nanosec) of a stamp [ns], as ``builtin_interfaces/Time`` holds it; raises
    :class:`CdrError` when the seconds do not fit its int32."""
    sec, nsec = divmod(int(stamp_ns), NS)
    if not _INT32_MIN <= sec <= _INT32_MAX:
        raise CdrError(f"stamp {stamp_ns} ns does not fit builtin_interfaces/Time")
    return sec, nsec


def check_encapsulation(data: bytes | bytearray | memoryview) -> None:
    """Raise :class:`CdrError` unless ``data`` starts with a CDR_LE header."""
    if len(data) < HEADER_LEN:
        raise CdrError(f"CDR payload of {len(data)} bytes is shorter than its header")
    if data[0] != 0 or data[1] != 1:
        raise CdrError(
            f"unsupported CDR encapsulation {bytes(data[:2]).hex()} (expected 0001, CDR_LE)"
        )
