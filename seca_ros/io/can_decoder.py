"""The pairing/decoding core shared by the ``can_bridge`` node, ``seca can-decode``,
the CAN motor-state sources and the benchmarks (no rclpy here).

:class:`MotorFrameDecoder` turns a stream of frames into :class:`CanSample` s:
it pairs the two frames of a sample by SeqCounter, unwraps the counter and the
encoder count, differentiates position over the counter difference (so lost
samples do not corrupt the velocity) and stamps each sample with the controller's
sample time reconstructed from the counter, not with the jittery receive time.
Every frame that does not become part of a sample is counted under one reason.
The frames' bit layout and CRC are :mod:`seca_ros.io.can_codec`'s.
"""

from __future__ import annotations

import math
from collections import deque
from typing import Any, NamedTuple

from seca_ros.io.can_codec import (
    ENCODER_STRUCT,
    FAULT_BITS,
    FAULT_MASK,
    FRAME_LENGTH,
    INT32_MIN,
    INT32_SPAN,
    MotorCodec,
    crc8_frame,
)


class CanSample(NamedTuple):
    """One controller sample built from an encoder and a voltage frame of one counter.

    ``seq`` is the unwrapped sample counter (the frames carry ``seq & 0xFF``);
    ``stamp_s`` the reconstructed controller sample time [s] (receive-time clock);
    ``position_rad`` the unwrapped motor-shaft angle; ``velocity_rad_s`` the position
    difference to the previous published sample over the counter difference × period
    (0.0 for the first sample of a stream); ``voltage_v`` [V], ``current_a`` [A]; ``status`` the
    Status byte (no fault bit, else the sample would not exist); ``encoder_count`` the
    raw int32 count of the frame; ``stamp_ns`` the stamp in integer ns, exact on the
    sample grid (``stamp_s`` is it in float seconds, ~0.2 µs resolution at epoch times).
    """

    seq: int
    stamp_s: float
    position_rad: float
    velocity_rad_s: float
    voltage_v: float
    current_a: float
    status: int
    encoder_count: int
    stamp_ns: int


#: Per-frame buckets: every received frame ends in exactly one (or is still pending).
FRAME_BUCKETS: tuple[str, ...] = (
    "paired",            # part of a published sample (2 per sample)
    "bad_crc",
    "wrong_length",      # DLC or payload length != 8
    "unknown_id",        # not one of the DBC's two ids (another node, other traffic)
    "extended_id",       # 29-bit identifier
    "not_data",          # remote or error frame
    "fault",             # a Status fault bit set (reasons below)
    "partner_rejected",  # good frame whose partner of the same counter was rejected (fault)
    "duplicate",         # a second frame of the same kind and counter
    "unpaired",          # its partner never came (lost, bad CRC, wrong length) or came too late
)
#: Reasons counted on top of the buckets (a fault frame counts once per bit set).
FAULT_REASONS: tuple[str, ...] = tuple(name for _, name in FAULT_BITS)
#: Sample-level and clock counters.
SAMPLE_COUNTS: tuple[str, ...] = (
    "samples",       # published samples
    "lost_samples",  # counter values between published samples without a sample (gaps)
    "reanchors",     # stamp clock re-anchored to the receive times
    "resyncs",       # counter stream restarted (controller reset or a long backwards jump)
    "time_glitches",  # frames whose receive time jumped and that the next frames contradicted
)

#: Frames that must agree with a receive-time jump of more than 128 periods before it
#: is believed (a real outage); fewer, then contradicted: a receive-time glitch.
JUMP_CONFIRM_FRAMES = 4
# A frame whose receive time jumped but whose counter is at most this many samples
# from the newest continues the stream: its receive time was the error.
_GLITCH_MAX_STEP = 16

_ENC = 0
_VOLT = 1
_KIND_BIT = (1, 2)
_REJECTED_BIT = 4


class _Slot:
    """Frames of one counter waiting for their partner."""

    __slots__ = ("enc", "volt", "seen", "rejected")

    def __init__(self) -> None:
        self.enc: tuple[int, int] | None = None               # (count, status)
        self.volt: tuple[float, float, int] | None = None     # (voltage, current, status)
        self.seen = 0        # bitmask of kinds received (duplicate detection)
        self.rejected = False


class MotorFrameDecoder:
    """Pairs and decodes the controller's frames into :class:`CanSample` s.

    Parameters: ``counts_per_rev`` of the encoder (``sensor.encoder_counts``);
    ``sample_period_s`` of the controller (``sensor.sample_period``, 1 ms);
    ``reanchor_threshold_s``: when the encoder frames' receive times and the
    reconstructed stamps drift apart by more than this, the stamp clock is
    re-anchored (a few ms: well above the ±1 ms receive jitter, so jitter never
    enters the stamps); ``reanchor_frames``: a positive drift (frames late) must
    persist over this many encoder frames (and over half as many periods of receive
    time) before re-anchoring, so a scheduling stall that delivers a backlog late
    does not shift the clock, while a genuine clock drift does (a negative drift,
    frames earlier than the clock allows, means the anchor itself was late and is
    corrected at once); ``pair_window``: a frame
    waits for its partner until a frame this many samples newer arrives (2: tolerates
    a swapped pair and one interleaved sample; costs one sample of latency only
    while a frame is missing). Samples are released strictly in counter order.
    """

    def __init__(self, codec: MotorCodec | None = None, *, counts_per_rev: int = 4096,
                 sample_period_s: float = 1e-3, reanchor_threshold_s: float = 5e-3,
                 reanchor_frames: int = 50, pair_window: int = 2) -> None:
        if counts_per_rev <= 0:
            raise ValueError(f"counts_per_rev: must be positive, got {counts_per_rev!r}")
        if not sample_period_s > 0.0:
            raise ValueError(f"sample_period_s: must be positive, got {sample_period_s!r}")
        if not reanchor_threshold_s > 0.0:
            raise ValueError(f"reanchor_threshold_s: must be positive, got "
                             f"{reanchor_threshold_s!r}")
        if reanchor_frames < 1:
            raise ValueError(f"reanchor_frames: must be >= 1, got {reanchor_frames!r}")
        if not 1 <= pair_window <= 64:
            raise ValueError(f"pair_window: must be in [1, 64], got {pair_window!r}")
        self.codec = codec if codec is not None else MotorCodec()
        self.counts_per_rev = int(counts_per_rev)
        self.sample_period_s = float(sample_period_s)
        self.reanchor_threshold_s = float(reanchor_threshold_s)
        self.reanchor_frames = int(reanchor_frames)
        self.pair_window = int(pair_window)
        self._rad_per_count = 2.0 * math.pi / self.counts_per_rev
        self._period_ns = round(self.sample_period_s * 1e9)
        self._enc_id = self.codec.encoder_id
        self._fast = self.codec.fast
        self._volt_id = self.codec.voltage_id
        self.counts: dict[str, int] = dict.fromkeys(
            ("frames",) + FRAME_BUCKETS + FAULT_REASONS + SAMPLE_COUNTS, 0)
        self.last_receive_time_s: float | None = None
        # the encoder unwrap survives stream resets (bus outage, counter restart): the
        # shaft cannot turn 2^31 counts (half a million revolutions) during one, and
        # the observers see a continuous position
        self._last_raw_count: int | None = None
        self._last_count = 0
        self._reset_stream()

    # -- public -----------------------------------------------------------------
    def feed(self, arbitration_id: int, data: bytes | bytearray, dlc: int,
             is_extended: bool, receive_time_s: float,
             is_remote: bool = False, is_error: bool = False) -> list[CanSample]:
        """Take one received frame; return the samples it completes (usually 0 or 1).

        ``receive_time_s`` [s] only serves the counter unwrap across long gaps and
        the stamp clock; it never becomes a stamp itself.
        """
        counts = self.counts
        counts["frames"] += 1
        if is_error or is_remote:
            counts["not_data"] += 1
            return []
        if is_extended:
            counts["extended_id"] += 1
            return []
        if arbitration_id == self._enc_id:
            kind = _ENC
        elif arbitration_id == self._volt_id:
            kind = _VOLT
        else:
            counts["unknown_id"] += 1
            return []
        if dlc != FRAME_LENGTH or len(data) != FRAME_LENGTH:
            counts["wrong_length"] += 1
            return []
        if crc8_frame(data) != data[7]:
            counts["bad_crc"] += 1
            return []
        if kind == _ENC:
            if self._fast:
                count, counter, status, _, _ = ENCODER_STRUCT.unpack(data)
            else:
                count, counter, status, _ = self.codec.decode_encoder(data)
            payload: tuple = (count,)
        else:
            voltage, current, counter, status, _ = self.codec.decode_voltage(data)
            payload = (voltage, current)
        frame = (kind, counter, status, payload, receive_time_s)
        if self._held or self._newest is None or self._is_time_jump(counter, receive_time_s):
            return self._hold(frame)
        self.last_receive_time_s = receive_time_s
        return self._accept(frame, self._unwrap_counter(counter, receive_time_s), True)

    def _is_time_jump(self, counter: int, t: float) -> bool:
        """Whether the receive clock puts this frame more than 128 periods away from
        the newest one (then the counter is unwrapped from the clock, if confirmed)."""
        return (self._newest is not None
                and abs(t - self._newest_time) > 128.0 * self.sample_period_s)

    def _hold(self, frame: tuple) -> list[CanSample]:
        """Hold frames behind a receive-time jump until the next frames tell whether it
        is real (an outage: they agree with the new time) or a glitch of the receive
        time (they agree with the old one). A glitch must not unwrap the counter from
        the clock nor move the stamp clock: that would drop the samples around it."""
        held = self._held
        if self._newest is None:
            # the start of a stream: no frame yet to judge a receive time by
            held.append(frame)
            return self._release_start() if len(held) >= JUMP_CONFIRM_FRAMES else []
        t_jump = held[0][4] if held else frame[4]
        if held and abs(frame[4] - t_jump) > 128.0 * self.sample_period_s:
            # this frame contradicts the jump: the held frames' receive times were wrong
            self._held = []
            out = self._accept_unconfirmed(held)
            if self._is_time_jump(frame[1], frame[4]):
                return out + self._hold(frame)
            self.last_receive_time_s = frame[4]
            return out + self._accept(frame, self._unwrap_counter(frame[1], frame[4]), True)
        held.append(frame)
        if len(held) < JUMP_CONFIRM_FRAMES:
            return []
        # confirmed: the frames after the jump agree with each other (a real outage)
        self._held = []
        out = []
        for f in held:
            self.last_receive_time_s = f[4]
            out += self._accept(f, self._unwrap_counter(f[1], f[4]), True)
        return out

    def _release_start(self) -> list[CanSample]:
        """The first frames of a stream: the receive time that most of them agree with
        (the earliest such frame) starts the stream; a frame that disagrees is judged
        as one behind an unconfirmed jump. Without this a glitch of the very first
        frame would become the reference every later frame seems to jump from."""
        held, self._held = self._held, []
        window = 128.0 * self.sample_period_s

        def agree(a: tuple, b: tuple) -> bool:
            return abs(a[4] - b[4]) <= window

        ref = max(held, key=lambda f: sum(agree(f, g) for g in held))  # first of the best
        self._newest, self._newest_time = ref[1], ref[4]
        for f in held:
            if f[0] == _ENC and agree(f, ref):
                # anchor the stamp clock on a trusted encoder frame before any sample
                # completes (the first frame may be the glitched one)
                step = (f[1] - ref[1]) & 0xFF
                self._update_clock(ref[1] + (step - 256 if step >= 128 else step), f[4])
                break
        out: list[CanSample] = []
        for f in held:
            if agree(f, ref):
                self.last_receive_time_s = f[4]
                out += self._accept(f, self._unwrap_counter(f[1], f[4]), True)
            else:
                out += self._accept_unconfirmed([f])
        return out

    def _accept_unconfirmed(self, held: list[tuple]) -> list[CanSample]:
        """Frames behind a jump that the next frames (or the end) did not confirm.

        Either the receive time was wrong (a glitch: the counter then continues the
        stream, a small step from the newest) or the frame is a very late one (its
        counter lies far behind, where its receive time puts it)."""
        out: list[CanSample] = []
        for f in held:
            step = (f[1] - self._newest) & 0xFF  # type: ignore[operator]
            step = step - 256 if step >= 128 else step
            if abs(step) <= _GLITCH_MAX_STEP:
                self.counts["time_glitches"] += 1
                out += self._accept(f, self._unwrap_counter(f[1], None), False)
            else:
                out += self._accept(f, self._unwrap_counter(f[1], f[4]), True)
        return out

    def _accept(self, frame: tuple, seq: int, clock: bool) -> list[CanSample]:
        """Pair one decoded frame (``seq`` its unwrapped counter) into its slot;
        ``clock``: whether its receive time may steer the stamp clock."""
        kind, _counter, status, payload, receive_time_s = frame
        counts = self.counts
        bit = _KIND_BIT[kind]
        slot = self._pending.get(seq)
        if slot is None:
            if seq <= self._released:
                # its sample was already resolved: a repeat, or a partner too late
                seen = self._resolved.get(seq, 0)
                if seen & bit:
                    counts["duplicate"] += 1
                elif seen & _REJECTED_BIT and not status & FAULT_MASK:
                    counts["partner_rejected"] += 1
                elif status & FAULT_MASK:
                    self._count_fault(status)
                else:
                    counts["unpaired"] += 1
                if seq in self._resolved:
                    self._resolved[seq] = seen | bit
                return []
            slot = self._pending[seq] = _Slot()
        elif slot.seen & bit:
            counts["duplicate"] += 1
            return []
        slot.seen |= bit
        if kind == _ENC and clock:
            self._update_clock(seq, receive_time_s)

        if status & FAULT_MASK:
            self._count_fault(status)
            if not slot.rejected:
                slot.rejected = True
                if slot.enc is not None or slot.volt is not None:
                    counts["partner_rejected"] += 1
                    slot.enc = slot.volt = None
        elif slot.rejected:
            counts["partner_rejected"] += 1
        elif kind == _ENC:
            slot.enc = (payload[0], status)
        else:
            slot.volt = (payload[0], payload[1], status)
        if slot.rejected or len(self._pending) > 1 or (
                slot.enc is not None and slot.volt is not None):
            return self._release(self._newest)  # type: ignore[arg-type]
        return []  # the common case: first frame of a pair, nothing else waiting

    def _count_fault(self, status: int) -> None:
        counts = self.counts
        counts["fault"] += 1
        for bit, name in FAULT_BITS:
            if status & bit:
                counts[name] += 1

    def feed_message(self, msg: Any) -> list[CanSample]:
        """:meth:`feed` for a ``can.Message`` (duck-typed: no python-can import here)."""
        return self.feed(msg.arbitration_id, msg.data, msg.dlc, msg.is_extended_id,
                         msg.timestamp, msg.is_remote_frame, msg.is_error_frame)

    def flush(self) -> list[CanSample]:
        """End of stream: release complete samples, count frames still waiting.

        Frames still held behind an unconfirmed receive-time jump are paired by their
        counter alone (nothing confirmed the jump)."""
        if self._held and self._newest is None:
            carried = self._release_start()
        else:
            held, self._held = self._held, []
            carried = self._accept_unconfirmed(held) if held else []
        if carried:
            self._carry = carried + self._carry
        if self._newest is None:
            out, self._carry = self._carry, []
            return out
        return self._release(self._newest + self.pair_window)

    @property
    def pending_frames(self) -> int:
        """Frames held waiting for their partner (not yet in a bucket)."""
        return (sum(bin(s.seen).count("1") for s in self._pending.values())
                + len(self._held))

    def reset_stream(self) -> list[CanSample]:
        """Forget the stream (counter, clock, velocity history); keep the counts and
        the encoder unwrap.

        Returns the samples still complete in the window. The bridge calls it when
        it reconnects to a bus: frames before and after an outage belong to no common
        sample and share no velocity difference.
        """
        out = self.flush()
        self._reset_stream()
        return out

    # -- internals --------------------------------------------------------------
    def _reset_stream(self) -> None:
        self._newest: int | None = None     # newest unwrapped counter seen
        self._newest_time = 0.0
        self._pending: dict[int, _Slot] = {}
        self._held: list[tuple] = []         # frames behind an unconfirmed time jump
        self._carry: list[CanSample] = []  # samples flushed by a resync, not yet returned
        self._released = -(1 << 62)         # every counter <= this is resolved
        self._resolved: dict[int, int] = {}  # resolved counter -> kinds seen
        self._resolved_order: deque[int] = deque()
        self._stale_streak = 0
        self._last_seq: int | None = None   # last published sample of this stream
        self._last_stamp_ns = 0
        self._anchor_seq: int | None = None
        self._anchor_time = 0.0
        self._anchor_ns = 0
        self._late_frames = 0
        self._late_first_t = 0.0
        self._late_min_drift = 0.0
        self._late_min_at: tuple[int, float] = (0, 0.0)

    def _unwrap_counter(self, counter: int, t: float | None) -> int:
        """Unwrapped sample index of a uint8 SeqCounter.

        Normally the step to the newest counter seen is taken in [-128, 127]. When
        the receive clock says more than 128 periods lie between this frame and the
        newest (a long outage, or a very late repeat), the number of 256-wraps is
        chosen so that the step is closest to what the clock says: a 300 ms outage
        unwraps right, not as a 44-sample gap. (Within ±128 periods the clock is not
        trusted: a backlog delivered at once carries one receive time.) ``t=None``: a
        frame whose receive time is known to be wrong, unwrapped by the counter alone
        (its time then moves nothing).
        """
        newest = self._newest
        if newest is None:
            self._newest, self._newest_time = counter, (t if t is not None else 0.0)
            return counter
        step = (counter - newest) & 0xFF
        elapsed = 0.0 if t is None else (t - self._newest_time) / self.sample_period_s
        if abs(elapsed) > 128.0:
            step += 256 * round((elapsed - step) / 256.0)
        elif step >= 128:
            step -= 256
        seq = newest + step
        if step > 0:
            self._newest = seq
            # a wrong receive time keeps the newest time; one period per sample instead
            self._newest_time = (t if t is not None
                                 else self._newest_time + step * self.sample_period_s)
            self._stale_streak = 0
        elif seq < newest - 2 * self.pair_window - 2:
            # far behind: a stray old frame, or the controller restarted its counter
            self._stale_streak += 1
            if self._stale_streak >= 8:
                carry = self.flush()
                self._reset_stream()
                self._carry = carry
                self.counts["resyncs"] += 1
                self._newest = counter
                self._newest_time = t if t is not None else self._newest_time
                return counter
        return seq

    def _update_clock(self, seq: int, t: float) -> None:
        """Keep the stamp clock (anchor + counter × period) near the receive times."""
        if self._anchor_seq is None:
            self._anchor_seq, self._anchor_time, self._anchor_ns = seq, t, round(t * 1e9)
            return
        drift = t - (self._anchor_time + (seq - self._anchor_seq) * self.sample_period_s)
        thr = self.reanchor_threshold_s
        if drift < -thr:
            # earlier than the clock allows: the anchor frame itself was late
            self._reanchor(seq, t)
        elif drift > thr:
            if self._late_frames == 0:
                self._late_first_t = t
            if self._late_frames == 0 or drift < self._late_min_drift:
                self._late_min_drift, self._late_min_at = drift, (seq, t)
            self._late_frames += 1
            span = t - self._late_first_t
            if (self._late_frames >= self.reanchor_frames
                    and span >= 0.5 * self.reanchor_frames * self.sample_period_s):
                # persistently late, over receive time too (a backlog delivered at once
                # spans none): the controller clock drifted; the least-late frame of
                # the run is the best estimate of the new offset
                self._reanchor(*self._late_min_at)
        else:
            self._late_frames = 0

    def _reanchor(self, seq: int, t: float) -> None:
        self._anchor_seq, self._anchor_time, self._anchor_ns = seq, t, round(t * 1e9)
        self._late_frames = 0
        self.counts["reanchors"] += 1

    def _release(self, newest: int) -> list[CanSample]:
        """Publish complete slots in counter order; expire those out of the window."""
        out, self._carry = self._carry, []
        pending = self._pending
        while pending:
            seq = min(pending)
            slot = pending[seq]
            complete = slot.enc is not None and slot.volt is not None
            if not complete and not slot.rejected and seq > newest - self.pair_window:
                break  # still waiting for its partner
            missing = self._released + 1
            if seq > missing > newest - self.pair_window:
                # an earlier counter may still come (two whole samples swapped on the
                # bus): publishing this one now would make that sample unpublishable
                break
            del pending[seq]
            if complete:
                out.append(self._make_sample(seq, slot))
                seen = slot.seen
            elif slot.rejected:
                seen = slot.seen | _REJECTED_BIT
            else:
                self.counts["unpaired"] += 1  # exactly one kind was seen
                seen = slot.seen
            self._mark_resolved(seq, seen)
        return out

    def _mark_resolved(self, seq: int, seen: int) -> None:
        self._released = seq
        self._resolved[seq] = seen
        order = self._resolved_order
        order.append(seq)
        if len(order) > 256:
            del self._resolved[order.popleft()]

    def _make_sample(self, seq: int, slot: _Slot) -> CanSample:
        raw_count, status = slot.enc  # type: ignore[misc]
        voltage, current, _ = slot.volt  # type: ignore[misc]
        counts = self.counts
        counts["paired"] += 2
        counts["samples"] += 1
        period = self.sample_period_s
        if self._anchor_seq is None:
            # no encoder receive time to trust yet (all glitched): the newest frame's
            self._update_clock(seq, self._newest_time - (self._newest - seq) * period)  # type: ignore[operator]
        # integer ns: the grid stays exact however far from the anchor
        stamp_ns = self._anchor_ns + (seq - self._anchor_seq) * self._period_ns  # type: ignore[operator]
        last_seq = self._last_seq
        if self._last_raw_count is None:
            d = 0
            count = raw_count
        else:
            d = ((raw_count - self._last_raw_count - INT32_MIN) % INT32_SPAN) + INT32_MIN
            count = self._last_count + d
        if last_seq is None:
            velocity = 0.0  # first sample of a stream: no counter difference to divide by
        else:
            gap = seq - last_seq
            counts["lost_samples"] += gap - 1
            velocity = d * self._rad_per_count / (gap * period)
            floor = self._last_stamp_ns + gap * self._period_ns // 2
            if stamp_ns < floor:
                # a backwards re-anchor: slew at half rate, stamps stay increasing
                stamp_ns = floor
        self._last_seq, self._last_raw_count, self._last_count = seq, raw_count, count
        self._last_stamp_ns = stamp_ns
        return CanSample(seq, stamp_ns * 1e-9, count * self._rad_per_count, velocity,
                           voltage, current, status, raw_count, stamp_ns)
