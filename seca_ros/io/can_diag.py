"""Diagnostics of the CAN decoding: the decoder's counts as ``diagnostic_msgs``
key/value pairs and a health level, as a :class:`DiagStatus` that
:func:`seca_ros.io.cdr.encode_diagnostic_array` serializes, so ``seca can-decode``
can store its summary in a bag without rclpy.

The same :func:`decoder_values` feeds the bridge's live ``/diagnostics`` and the
summary that ``seca can-decode`` prints and stores: one vocabulary for both.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

from seca_ros.io.can_decoder import FAULT_REASONS, FRAME_BUCKETS, SAMPLE_COUNTS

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
