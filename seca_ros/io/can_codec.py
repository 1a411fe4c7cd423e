"""CAN codec of the SECA motor controller: the CRC and the frames' encode/decode from
the DBC (no rclpy here). Pairing the frames into samples is
:mod:`seca_ros.io.can_decoder`'s job.

The contract is INTERFACES.md, section "CAN frames of the motor controller": per
sample (1 ms) the controller sends ``MOTOR_ENCODER`` (0x181: int32 count, uint8
SeqCounter, uint8 Status, reserved, CRC) and ``MOTOR_VOLTAGE`` (0x281: int16 voltage
0.001 V/bit, int16 current 0.01 A/bit, SeqCounter, Status, reserved, CRC), both
little-endian, CRC-8/SAE-J1850 over bytes 0-6 in byte 7. The layout lives in
``config/seca_motor.dbc`` and is decoded with cantools; when the DBC has exactly
the contract's bit layout a ``struct`` fast path (same results, verified against
cantools in the tests) does the bit extraction, because the decoder runs on every
frame of a 1 Mbit/s bus.

"""

from __future__ import annotations

import math
import os
import struct
from pathlib import Path
from typing import Any

import cantools

from seca_ros import inputs
from seca_ros.errors import CanConfigError
from seca_ros.params import default_config_dir

ENCODER_MESSAGE = "MOTOR_ENCODER"
VOLTAGE_MESSAGE = "MOTOR_VOLTAGE"
FRAME_LENGTH = 8  # bytes; both frames, classical CAN

#: Status bits (both frames): bit -> reason name under which a frame is rejected.
STATUS_ENCODER_FAULT = 0x01
STATUS_OVER_CURRENT = 0x02
STATUS_UNDER_VOLTAGE = 0x04
FAULT_BITS: tuple[tuple[int, str], ...] = (
    (STATUS_ENCODER_FAULT, "encoder_fault"),
    (STATUS_OVER_CURRENT, "over_current"),
    (STATUS_UNDER_VOLTAGE, "under_voltage"),
)
FAULT_MASK = STATUS_ENCODER_FAULT | STATUS_OVER_CURRENT | STATUS_UNDER_VOLTAGE

INT32_SPAN = 1 << 32
INT32_MIN = -(1 << 31)
INT32_MAX = (1 << 31) - 1

# --------------------------------------------------------------------------- CRC


def _crc8_table(poly: int) -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = ((crc << 1) ^ poly) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
        table.append(crc)
    return tuple(table)


#: CRC-8/SAE-J1850 (poly 0x1D, MSB first: the contract's "no reflection").
CRC8_SAE_J1850_TABLE = _crc8_table(0x1D)
# Two bytes per lookup for the decoder's hot path (64 KiB of ints, built once):
# _CRC2[(crc ^ a) << 8 | b] is the CRC after bytes a, b.
_CRC2 = tuple(CRC8_SAE_J1850_TABLE[CRC8_SAE_J1850_TABLE[x >> 8] ^ (x & 0xFF)]
              for x in range(1 << 16))


def crc8_frame(d: bytes | bytearray) -> int:
    """CRC-8/SAE-J1850 of bytes 0-6 of a frame, unrolled (the decoder's hot path:
    it runs on every frame of a 1 Mbit/s bus)."""
    t2 = _CRC2
    c = t2[((0xFF ^ d[0]) << 8) | d[1]]
    c = t2[((c ^ d[2]) << 8) | d[3]]
    c = t2[((c ^ d[4]) << 8) | d[5]]
    return CRC8_SAE_J1850_TABLE[c ^ d[6]] ^ 0xFF


def crc8_sae_j1850(data: bytes | bytearray | memoryview) -> int:
    """CRC-8/SAE-J1850 of ``data``: poly 0x1D, init 0xFF, no reflection, xorout 0xFF.

    Table-driven (one lookup per byte); ``crc8_sae_j1850(b"123456789") == 0x4B``.
    """
    table = CRC8_SAE_J1850_TABLE
    crc = 0xFF
    for byte in data:
        crc = table[crc ^ byte]
    return crc ^ 0xFF


# --------------------------------------------------------------------------- DBC codec


def default_dbc_path() -> Path:
    """``seca_motor.dbc`` next to ``seca_params.yaml`` (source tree or install)."""

    return default_config_dir() / "seca_motor.dbc"


# The contract's bit layout: (signal, start bit, length, signed), all little-endian.
_ENCODER_LAYOUT = (
    ("EncoderCount", 0, 32, True), ("SeqCounter", 32, 8, False), ("Status", 40, 8, False),
    ("Reserved", 48, 8, False), ("CRC", 56, 8, False),
)
_VOLTAGE_LAYOUT = (
    ("Voltage", 0, 16, True), ("Current", 16, 16, True), ("SeqCounter", 32, 8, False),
    ("Status", 40, 8, False), ("Reserved", 48, 8, False), ("CRC", 56, 8, False),
)
ENCODER_STRUCT = struct.Struct("<iBBBB")   # count, counter, status, reserved, crc
VOLTAGE_STRUCT = struct.Struct("<hhBBBB")  # voltage, current, counter, status, reserved, crc


def _layout_matches(message: Any, layout: tuple[tuple[str, int, int, bool], ...]) -> bool:
    if message.length != FRAME_LENGTH or len(message.signals) != len(layout):
        return False
    for name, start, length, signed in layout:
        try:
            sig = message.get_signal_by_name(name)
        except KeyError:
            return False
        if (sig.start, sig.length, sig.byte_order, sig.is_signed, sig.is_float) != (
                start, length, "little_endian", signed, False):
            return False
    return True


class MotorCodec:
    """Encode/decode the two frames of the motor controller from a DBC file.

    ``fast`` tells whether the DBC has the contract's bit layout, in which case
    :meth:`decode_encoder`/:meth:`decode_voltage` unpack with ``struct`` (scales and
    identifiers are still the DBC's); otherwise they use cantools' ``decode``.
    Encoding always goes through cantools, then the CRC is written into byte 7.
    """

    def __init__(self, dbc_path: str | Path | None = None, *, fast: bool = True) -> None:
        path = Path(dbc_path) if dbc_path is not None else default_dbc_path()
        if not os.path.exists(path):
            raise CanConfigError(f"DBC file not found: {path}")
        # regular, at most 10 MiB, UTF-8 (DBC files are ASCII): refused before cantools
        text = inputs.read_text(path, "DBC", inputs.DBC_FILE_MAX, CanConfigError)
        try:
            self.db = cantools.database.load_string(text, database_format="dbc", strict=True)
        except Exception as exc:  # noqa: BLE001 - cantools raises many types on bad files
            raise CanConfigError(f"cannot load DBC {path}: {str(exc).splitlines()[0]}") from None
        try:
            self.encoder = self.db.get_message_by_name(ENCODER_MESSAGE)
            self.voltage = self.db.get_message_by_name(VOLTAGE_MESSAGE)
        except KeyError as exc:
            raise CanConfigError(f"DBC {path} lacks message {exc.args[0]}") from None
        for msg in (self.encoder, self.voltage):
            if msg.length != FRAME_LENGTH:
                raise CanConfigError(f"DBC {path}: {msg.name} is {msg.length} bytes, expected 8")
        self.dbc_path = path
        self.encoder_id: int = self.encoder.frame_id
        self.voltage_id: int = self.voltage.frame_id
        v = self.voltage
        self.voltage_scale = float(v.get_signal_by_name("Voltage").scale)
        self.voltage_offset = float(v.get_signal_by_name("Voltage").offset)
        self.current_scale = float(v.get_signal_by_name("Current").scale)
        self.current_offset = float(v.get_signal_by_name("Current").offset)
        self.fast = bool(fast and _layout_matches(self.encoder, _ENCODER_LAYOUT)
                         and _layout_matches(self.voltage, _VOLTAGE_LAYOUT))

    # -- decode: raw fields, CRC not checked here (the decoder does it once per frame)
    def decode_encoder(self, data: bytes) -> tuple[int, int, int, int]:
        """(EncoderCount [counts], SeqCounter, Status, CRC) of an 8-byte encoder frame."""
        if self.fast:
            count, counter, status, _reserved, crc = ENCODER_STRUCT.unpack(data)
            return count, counter, status, crc
        d = self.encoder.decode(data, decode_choices=False, scaling=False)
        return int(d["EncoderCount"]), int(d["SeqCounter"]), int(d["Status"]), int(d["CRC"])

    def decode_voltage(self, data: bytes) -> tuple[float, float, int, int, int]:
        """(Voltage [V], Current [A], SeqCounter, Status, CRC) of an 8-byte voltage frame."""
        if self.fast:
            u_raw, i_raw, counter, status, _reserved, crc = VOLTAGE_STRUCT.unpack(data)
        else:
            d = self.voltage.decode(data, decode_choices=False, scaling=False)
            u_raw, i_raw = d["Voltage"], d["Current"]
            counter, status, crc = int(d["SeqCounter"]), int(d["Status"]), int(d["CRC"])
        # the same arithmetic as cantools' LinearConversion.raw_to_scaled
        return (u_raw * self.voltage_scale + self.voltage_offset,
                i_raw * self.current_scale + self.current_offset, counter, status, crc)

    # -- encode
    def encode_encoder(self, encoder_count: int, counter: int, status: int = 0) -> bytes:
        """8-byte ``MOTOR_ENCODER`` payload with a valid CRC.

        ``encoder_count`` is wrapped into int32 (the controller's counter wraps there).
        """
        raw = {"EncoderCount": wrap_int32(encoder_count), "SeqCounter": counter & 0xFF,
               "Status": status & 0xFF, "Reserved": 0, "CRC": 0}
        return _with_crc(self.encoder.encode(raw, scaling=False, strict=True))

    def encode_voltage(self, voltage_v: float, current_a: float, counter: int,
                       status: int = 0) -> bytes:
        """8-byte ``MOTOR_VOLTAGE`` payload with a valid CRC.

        Voltage [V] and current [A] are rounded to the DBC's resolution and saturated
        at the int16 limits (±32.767 V, ±327.67 A), as the controller's firmware does.
        """
        u_raw = _saturate16(round((voltage_v - self.voltage_offset) / self.voltage_scale))
        i_raw = _saturate16(round((current_a - self.current_offset) / self.current_scale))
        raw = {"Voltage": u_raw, "Current": i_raw, "SeqCounter": counter & 0xFF,
               "Status": status & 0xFF, "Reserved": 0, "CRC": 0}
        return _with_crc(self.voltage.encode(raw, scaling=False, strict=True))


def _with_crc(payload: bytes) -> bytes:
    data = bytearray(payload)
    data[7] = crc8_sae_j1850(data[:7])
    return bytes(data)


def _saturate16(raw: int) -> int:
    return -32768 if raw < -32768 else 32767 if raw > 32767 else raw


def wrap_int32(value: int) -> int:
    """``value`` modulo 2³² in [-2³¹, 2³¹): what an int32 counter shows."""
    return ((int(value) - INT32_MIN) % INT32_SPAN) + INT32_MIN


class DbcSignal:
    """One scaled signal of one message of the codec's DBC, beside the motor frames on
    the same bus: a rig's torque sensor (``can_bridge``'s ``reference_message`` and
    ``reference_signal``). Decoded by cantools with the DBC's scale and offset, in the
    DBC's unit (N·m for a clutch torque); :class:`~seca_ros.errors.CanConfigError`
    with one line if the DBC lacks the message or the signal."""

    def __init__(self, codec: MotorCodec, message: str, signal: str) -> None:
        where = f"DBC {codec.dbc_path}"
        if message in (ENCODER_MESSAGE, VOLTAGE_MESSAGE):
            raise CanConfigError(f"{where}: {message} is a motor frame, not a sensor's")
        try:
            self.message = codec.db.get_message_by_name(message)
        except KeyError:
            raise CanConfigError(f"{where} has no message {message!r}") from None
        names = [s.name for s in self.message.signals]
        if signal not in names:
            raise CanConfigError(f"{where}: message {message} has no signal {signal!r} "
                                 f"(it has {', '.join(names) or 'none'})")
        self.signal = signal
        self.frame_id: int = self.message.frame_id
        self.is_extended: bool = bool(self.message.is_extended_frame)
        self.length: int = self.message.length

    def decode(self, data: bytes | bytearray) -> float | None:
        """The signal's value; None for a frame that does not decode (another length,
        bits cantools rejects) or a non-finite value."""
        if len(data) != self.length:
            return None
        try:
            value = self.message.decode(bytes(data), decode_choices=False)[self.signal]
        except cantools.database.DecodeError:
            return None
        value = float(value)
        return value if math.isfinite(value) else None
