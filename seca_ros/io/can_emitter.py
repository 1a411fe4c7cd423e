"""CAN emitter: the motor controller's two frames per sample, from the DBC, onto a
python-can bus or into a CAN log file, with fault injection for tests.

The plant simulator uses it to put the rig's frames on a bus; the tests and the
benchmark use it to write logs with known faults. Frames are encoded by
:class:`~seca_ros.io.can_codec.MotorCodec` (cantools, then the CRC), so they are
what the bridge's decoder expects; the tests check the decoder against frames packed
independently from the contract, not against this module.

Example::

    bus = can.Bus(interface="virtual", channel="seca")
    emitter = CanEmitter(bus, faults=FaultPlan(drop={(10, "voltage")}))
    emitter.emit(k, t0 + k * Ts, theta_m, u_volts, current_a)
"""

from __future__ import annotations

import math
import random
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import can

from seca_ros.io.can_codec import MotorCodec, wrap_int32

ENCODER = "encoder"
VOLTAGE = "voltage"
FRAME_KINDS = (ENCODER, VOLTAGE)
#: Time between the two frames of a sample in logs [s]: one worst-case 8-byte frame
#: at 1 Mbit/s (135 bits incl. interframe space).
FRAME_GAP_S = 135e-6

FrameRef = tuple[int, str]  # (sample index k, "encoder" | "voltage")


def _frames(refs: Iterable[Any], name: str) -> frozenset[FrameRef]:
    out = set()
    for ref in refs:
        k, kind = ref
        if kind not in FRAME_KINDS:
            raise ValueError(f"FaultPlan.{name}: frame kind must be one of {FRAME_KINDS}, "
                             f"got {kind!r}")
        out.add((int(k), kind))
    return frozenset(out)


@dataclass(frozen=True)
class FaultPlan:
    """Faults to inject, by sample index ``k`` (and frame kind where it matters).

    ``bad_crc``/``wrong_length``/``drop``/``duplicate``: frames ``(k, "encoder"|"voltage")``
    sent with an inverted CRC, with 7 bytes, not at all, or twice in a row.
    ``drop_samples``: samples of which neither frame is sent (bursts: ``burst(k0, n)``).
    ``swap``: samples whose voltage frame goes before the encoder frame.
    ``status``: sample -> Status bits (fault bits) set in both frames.
    ``drop_probability``: random loss of single frames (seeded by ``seed``), on top.
    """

    bad_crc: frozenset[FrameRef] = frozenset()
    wrong_length: frozenset[FrameRef] = frozenset()
    drop: frozenset[FrameRef] = frozenset()
    duplicate: frozenset[FrameRef] = frozenset()
    drop_samples: frozenset[int] = frozenset()
    swap: frozenset[int] = frozenset()
    status: Mapping[int, int] = field(default_factory=dict)
    drop_probability: float = 0.0
    seed: int = 0

    def __post_init__(self) -> None:
        for name in ("bad_crc", "wrong_length", "drop", "duplicate"):
            object.__setattr__(self, name, _frames(getattr(self, name), name))
        object.__setattr__(self, "drop_samples", frozenset(int(k) for k in self.drop_samples))
        object.__setattr__(self, "swap", frozenset(int(k) for k in self.swap))
        object.__setattr__(self, "status", {int(k): int(v) & 0xFF
                                            for k, v in dict(self.status).items()})
        if not 0.0 <= self.drop_probability <= 1.0:
            raise ValueError(f"FaultPlan.drop_probability: must be in [0, 1], got "
                             f"{self.drop_probability!r}")

    @staticmethod
    def burst(k0: int, n: int) -> frozenset[int]:
        """Samples ``k0 .. k0+n-1``, for ``drop_samples``."""
        return frozenset(range(int(k0), int(k0) + int(n)))


class CanEmitter:
    """Encodes one controller sample into its two frames and sends or logs them.

    ``sink``: a python-can bus (anything with ``send(msg)``), a python-can
    ``Listener``/``Logger`` (called with each message), or a log file path
    (``.log`` candump, ``.asc``, ``.blf``: opened with ``can.Logger``; :meth:`close`
    or the context manager finishes the file). ``counts_per_rev``: encoder counts per
    motor revolution (``sensor.encoder_counts``); ``count_offset``: counts added to
    every sample (tests start near the int32 limit to exercise the wrap).
    """

    def __init__(self, sink: Any, *, faults: FaultPlan | None = None,
                 counts_per_rev: int = 4096, count_offset: int = 0,
                 codec: MotorCodec | None = None, channel: str | int | None = None) -> None:
        if counts_per_rev <= 0:
            raise ValueError(f"counts_per_rev: must be positive, got {counts_per_rev!r}")
        self._owned = None
        if isinstance(sink, (str, Path)):
            sink = self._owned = can.Logger(str(sink))
        if hasattr(sink, "send"):
            self._put = sink.send
        elif callable(sink):
            self._put = sink
        else:
            raise TypeError(f"sink must be a python-can bus, a Listener or a path, got "
                            f"{type(sink).__name__}")
        self.faults = faults if faults is not None else FaultPlan()
        self.codec = codec if codec is not None else MotorCodec()
        self.counts_per_rev = int(counts_per_rev)
        self.count_offset = int(count_offset)
        self.channel = channel
        self.frames_sent = 0
        self._rng = random.Random(self.faults.seed)

    def angle_to_count(self, theta_m_rad: float) -> int:
        """Encoder count (int32, wrapped) of the motor angle θm [rad]."""
        return wrap_int32(round(theta_m_rad * self.counts_per_rev / (2.0 * math.pi))
                          + self.count_offset)

    def frames(self, k: int, t_s: float, theta_m_rad: float, u_volts: float,
               current_a: float = 0.0, status: int = 0) -> list[can.Message]:
        """The messages of sample ``k`` at time ``t_s`` [s], faults applied, in send order."""
        f = self.faults
        if k in f.drop_samples:
            return []
        status = (status | f.status.get(k, 0)) & 0xFF
        payload = {
            ENCODER: (self.codec.encoder_id,
                      self.codec.encode_encoder(self.angle_to_count(theta_m_rad), k, status)),
            VOLTAGE: (self.codec.voltage_id,
                      self.codec.encode_voltage(u_volts, current_a, k, status)),
        }
        order = (VOLTAGE, ENCODER) if k in f.swap else (ENCODER, VOLTAGE)
        out = []
        for i, kind in enumerate(order):
            ref = (k, kind)
            if ref in f.drop or (f.drop_probability and self._rng.random() < f.drop_probability):
                continue
            frame_id, data = payload[kind]
            if ref in f.bad_crc:
                data = data[:7] + bytes([data[7] ^ 0xFF])
            if ref in f.wrong_length:
                data = data[:7]
            msg = can.Message(timestamp=t_s + i * FRAME_GAP_S, arbitration_id=frame_id,
                              is_extended_id=False, data=data, channel=self.channel)
            out.append(msg)
            if ref in f.duplicate:
                out.append(can.Message(timestamp=t_s + (i + 0.5) * FRAME_GAP_S,
                                       arbitration_id=frame_id, is_extended_id=False,
                                       data=data, channel=self.channel))
        return out

    def emit(self, k: int, t_s: float, theta_m_rad: float, u_volts: float,
             current_a: float = 0.0, status: int = 0) -> int:
        """Encode sample ``k`` (SeqCounter = k mod 256) and send/log its frames.

        ``t_s`` [s] is the sample time written to logs (a bus stamps on receive);
        θm [rad] becomes counts, ``u_volts`` [V] and ``current_a`` [A] are quantized
        to the DBC's resolution. Returns the number of frames put out.
        """
        msgs = self.frames(k, t_s, theta_m_rad, u_volts, current_a, status)
        for msg in msgs:
            self._put(msg)
        self.frames_sent += len(msgs)
        return len(msgs)

    def close(self) -> None:
        """Finish a log file opened by this emitter (a bus is the caller's to shut down)."""
        if self._owned is not None:
            self._owned.stop()
            self._owned = None

    def __enter__(self) -> CanEmitter:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
