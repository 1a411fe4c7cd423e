"""The motor controller on CAN as a motor-state source: a CAN log file
(:class:`CanLogSource`: candump ``.log``, Vector ``.asc``, ``.blf``) or a live
python-can bus (:class:`CanBusSource`), both through the one
:class:`~seca_ros.io.can_decoder.MotorFrameDecoder` that ``can_bridge`` and
``seca can-decode`` use, so a log gives the samples the bridge would have published.

The decoder's :class:`~seca_ros.io.can_decoder.CanSample` (counter, status, current,
raw count) stays the CAN layer's record; what leaves these sources is a
:class:`~seca_ros.sources.base.MotorChunk` (position, velocity, voltage and the
reconstructed stamp, as ``/seca/motor/state`` carries them).
"""

from __future__ import annotations

import queue
import time
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path

import can
import numpy as np

from seca_ros.errors import CanLogError, one_line
from seca_ros.io.can_bus import BusReader
from seca_ros.io.can_codec import MotorCodec
from seca_ros.io.can_decoder import CanSample, MotorFrameDecoder
from seca_ros.io.can_diag import summary_line
from seca_ros.io.can_log import read_log
from seca_ros.io.can_log_report import LogReport
from seca_ros.io.session import SKIP_WORDS, RunData
from seca_ros.params import SensorParams
from seca_ros.sources.base import CHUNK_SAMPLES, MotorChunk, MotorStateSource

_POLL_S = 0.05   # the consumer checks close() and the idle timeout this often [s]


def make_decoder(sensor: SensorParams | None = None,
                 dbc: str | Path | None = None) -> MotorFrameDecoder:
    """The decoder of ``seca can-decode``: the DBC (default: the shipped one), the
    encoder counts and sample period of ``sensor`` (default: the decoder's own)."""
    codec = MotorCodec(dbc)
    if sensor is None:
        return MotorFrameDecoder(codec)
    return MotorFrameDecoder(codec, counts_per_rev=sensor.encoder_counts,
                             sample_period_s=sensor.sample_period)


def chunk_of(samples: list[CanSample]) -> MotorChunk:
    """Decoded samples as one chunk of the motor-state columns."""
    return MotorChunk(np.array([s.stamp_ns for s in samples], dtype=np.int64),
                      np.array([s.position_rad for s in samples], dtype=float),
                      np.array([s.velocity_rad_s for s in samples], dtype=float),
                      np.array([s.voltage_v for s in samples], dtype=float))


def _blocks(samples: Iterable[CanSample], size: int) -> Iterator[MotorChunk]:
    if size < 1:
        raise ValueError(f"size: must be at least 1, got {size!r}")
    block: list[CanSample] = []
    for s in samples:
        block.append(s)
        if len(block) == size:
            yield chunk_of(block)
            block = []
    if block:
        yield chunk_of(block)


class CanLogSource(MotorStateSource):
    """The samples of a CAN log. After the last chunk, ``decoder.counts`` are final and
    ``report`` holds what was skipped (bad lines, damaged blocks; see
    :class:`~seca_ros.io.can_log_report.LogReport`)."""

    def __init__(self, path: str | Path, *, sensor: SensorParams | None = None,
                 dbc: str | Path | None = None,
                 decoder: MotorFrameDecoder | None = None) -> None:
        self.path = Path(path)
        self.decoder = decoder if decoder is not None else make_decoder(sensor, dbc)
        self.report = LogReport(self.path)

    def chunks(self, size: int = CHUNK_SAMPLES) -> Iterator[MotorChunk]:
        return _blocks(read_log(self.path, self.decoder, self.report), size)

    # After the chunks, what a bag's chunked reading (io.session) also tells: messages
    # that gave no sample (none: a log's frames that give none are the decoder's counts),
    # by reason, the samples read, and the warnings (damage skipped).
    invalid = 0

    @property
    def skipped(self) -> dict[str, int]:
        return dict.fromkeys(SKIP_WORDS, 0)

    @property
    def messages(self) -> int:
        return self.decoder.counts["samples"]

    @property
    def warnings(self) -> list[str]:
        return list(self.report.warnings)

    def summary(self) -> str:
        """The decoder's counts and the damage skipped, in one line (as can-decode prints)."""
        return summary_line(self.decoder.counts, self.report.bad_lines, self.report.bad_blocks)

    def no_samples(self) -> str:
        """Why a log that was read gave no sample: the error line of can-decode and analyze."""
        counts, codec = self.decoder.counts, self.decoder.codec
        what = ("no CAN frames" if not counts["frames"] else
                f"no motor samples (ids 0x{codec.encoder_id:X}/0x{codec.voltage_id:X}) "
                f"among {counts['frames']} frames")
        first = f" (first: {self.report.warnings[0]})" if self.report.warnings else ""
        return f"{self.path}: {what}; {self.summary()}{first}"

    def run_data(self, size: int = CHUNK_SAMPLES) -> RunData:
        """The whole log as :class:`~seca_ros.io.session.RunData`, exactly what
        ``seca analyze`` reads from the bag ``seca can-decode`` writes of it: the same
        columns, in header-stamp order, log time = the stamp, no other topic; the
        report's warnings as the run's. No sample at all is one line
        (:class:`~seca_ros.errors.CanLogError`)."""
        try:
            parts = list(self.chunks(size))
        except OSError as exc:       # a read error of the file is bad input, as in can-decode
            raise CanLogError(f"{self.path}: cannot read CAN log: {one_line(exc)}") from None
        if not self.decoder.counts["samples"]:
            raise CanLogError(self.no_samples())
        stamps, theta, omega, u = (np.concatenate([getattr(c, name) for c in parts])
                                   for name in ("stamps_ns", "theta_m", "omega_m", "u_volts"))
        del parts
        if np.any(stamps[1:] < stamps[:-1]):
            # the bag's reader orders by header stamp (a counter restart in the log)
            order = np.argsort(stamps, kind="stable")
            stamps, theta, omega, u = (a[order] for a in (stamps, theta, omega, u))
        return RunData(stamps, theta, omega, u, self.invalid,
                       warnings=self.warnings, skipped=self.skipped)


class CanBusSource(MotorStateSource):
    """The samples arriving on a live bus, received by a
    :class:`~seca_ros.io.can_bus.BusReader` (its thread, its reconnection with
    backoff) and handed over through a bounded queue.

    ``open_bus``: a callable that opens the bus (called again after a bus failure).
    A chunk is yielded when ``size`` samples are in, or ``flush_s`` after its first
    sample; iteration ends after ``idle_timeout_s`` without a sample (None: never) or
    on :meth:`close`. Samples the consumer did not take in time (``max_queued``
    blocks waiting) are dropped and counted in ``dropped``.
    """

    def __init__(self, open_bus: Callable[[], can.BusABC], *,
                 sensor: SensorParams | None = None, dbc: str | Path | None = None,
                 decoder: MotorFrameDecoder | None = None, flush_s: float = 0.05,
                 idle_timeout_s: float | None = None, max_queued: int = 1024) -> None:
        self.decoder = decoder if decoder is not None else make_decoder(sensor, dbc)
        self.flush_s = flush_s
        self.idle_timeout_s = idle_timeout_s
        self.dropped = 0
        self._queue: queue.Queue[list[CanSample]] = queue.Queue(max_queued)
        self._closed = False
        self.reader = BusReader(open_bus, self.decoder, self._put)
        self.reader.start()

    def _put(self, samples: list[CanSample]) -> None:   # the receive thread
        try:
            self._queue.put_nowait(samples)
        except queue.Full:
            self.dropped += len(samples)

    def chunks(self, size: int = CHUNK_SAMPLES) -> Iterator[MotorChunk]:
        if size < 1:
            raise ValueError(f"size: must be at least 1, got {size!r}")
        block: list[CanSample] = []
        first_at = last_at = time.monotonic()
        while not self._closed:
            try:
                got = self._queue.get(timeout=_POLL_S)
            except queue.Empty:
                got = None
            now = time.monotonic()
            if got:
                if not block:
                    first_at = now
                block.extend(got)
                last_at = now
            while len(block) >= size:
                yield chunk_of(block[:size])
                block, first_at = block[size:], now
            if block and now - first_at >= self.flush_s:
                yield chunk_of(block)
                block = []
            if (got is None and self.idle_timeout_s is not None
                    and now - last_at >= self.idle_timeout_s):
                break
        if block:
            yield chunk_of(block)

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self.reader.stop()

