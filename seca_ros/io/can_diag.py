"""Diagnostics of the CAN decoding: the decoder's counts as ``diagnostic_msgs``
key/value pairs, a health level, and a CDR encoder for ``DiagnosticArray`` so
``seca can-decode`` can store its summary in a bag without rclpy.

The same :func:`decoder_values` feeds the bridge's live ``/diagnostics`` and the
summary that ``seca can-decode`` prints and stores: one vocabulary for both.
"""

from __future__ import annotations

import struct
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

from seca_ros.io.can_codec import FAULT_REASONS, FRAME_BUCKETS, SAMPLE_COUNTS

OK, WARN, ERROR, STALE = 0, 1, 2, 3  # diagnostic_msgs/DiagnosticStatus levels

#: Buckets that mean "a frame was rejected" (``paired`` is the good one).
REJECTION_BUCKETS: tuple[str, ...] = tuple(b for b in FRAME_BUCKETS if b != "paired")


@dataclass(frozen=True)
class DiagStatus:
    """Plain-data ``diagnostic_msgs/DiagnosticStatus``."""

    level: int
    name: str
    message: str
    hardware_id: str
    values: tuple[tuple[str, str], ...]


def rejected_frames(counts: Mapping[str, int]) -> int:
    """Frames that did not become part of a sample (all reasons)."""
    return sum(counts[b] for b in REJECTION_BUCKETS)


def decoder_values(counts: Mapping[str, int]) -> list[tuple[str, str]]:
    """Key/value pairs of the decoder's counts, in a stable order.

    ``frames_received``, ``samples_published``, then one ``rejected.<reason>`` per
    frame bucket, ``fault.<bit>`` per Status fault bit and the sample counters.
    """
    out = [("frames_received", str(counts["frames"])),
           ("samples_published", str(counts["samples"])),
           ("frames_paired", str(counts["paired"])),
           ("frames_rejected", str(rejected_frames(counts)))]
    out += [(f"rejected.{b}", str(counts[b])) for b in REJECTION_BUCKETS]
    out += [(f"fault.{r}", str(counts[r])) for r in FAULT_REASONS]
    out += [(c, str(counts[c])) for c in SAMPLE_COUNTS if c != "samples"]
    return out


def summary_line(counts: Mapping[str, int], bad_lines: int = 0, bad_blocks: int = 0) -> str:
    """One line for a terminal: totals, then every non-zero rejection reason
    (``bad_lines``/``bad_blocks``: what a CAN log reader had to skip)."""
    parts = [f"{counts['frames']} frames", f"{counts['samples']} samples",
             f"{counts['lost_samples']} lost samples"]
    parts += [f"{n} {what}" for n, what in ((bad_lines, "bad lines"), (bad_blocks, "bad blocks"))
              if n]
    reasons = [f"{b}={counts[b]}" for b in REJECTION_BUCKETS if counts[b]]
    reasons += [f"{r}={counts[r]}" for r in FAULT_REASONS if counts[r]]
    return ", ".join(parts) + ("; rejected: " + " ".join(reasons) if reasons else
                               "; nothing rejected")


# ------------------------------------------------------------------ CDR (XCDR1 LE)

_ENCAPSULATION = b"\x00\x01\x00\x00"
_U32 = struct.Struct("<I")
_TIME = struct.Struct("<iI")


class _Cdr:
    """Minimal XCDR1 little-endian writer; alignment counted after the 4-byte header."""

    def __init__(self) -> None:
        self.buf = bytearray(_ENCAPSULATION)

    def _align(self, n: int) -> None:
        pad = -(len(self.buf) - 4) % n
        self.buf += bytes(pad)

    def u32(self, v: int) -> None:
        self._align(4)
        self.buf += _U32.pack(v)

    def u8(self, v: int) -> None:
        self.buf.append(v & 0xFF)

    def string(self, s: str) -> None:
        raw = s.encode("utf-8")
        self.u32(len(raw) + 1)
        self.buf += raw + b"\x00"


def encode_diagnostic_array(stamp_ns: int, statuses: Sequence[DiagStatus],
                            frame_id: str = "") -> bytes:
    """Serialize a ``diagnostic_msgs/msg/DiagnosticArray`` (stamp in ns)."""
    w = _Cdr()
    sec, nsec = divmod(int(stamp_ns), 1_000_000_000)
    w._align(4)
    w.buf += _TIME.pack(sec, nsec)
    w.string(frame_id)
    w.u32(len(statuses))
    for st in statuses:
        w.u8(st.level)
        w.string(st.name)
        w.string(st.message)
        w.string(st.hardware_id)
        w.u32(len(st.values))
        for key, value in st.values:
            w.string(key)
            w.string(value)
    return bytes(w.buf)
