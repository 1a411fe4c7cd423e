"""CAN logs written by the test from the contract alone (frames packed with
``struct``, CRC computed bit by bit here, candump text written by hand; ``.asc`` and
``.blf`` through python-can's writers from the same bytes) decode, through
``read_log`` and ``seca can-decode``, to exactly the expected samples and counts."""

from __future__ import annotations

import argparse
import math
import random
import struct
from pathlib import Path

import can
import pytest

from seca_ros.cli import CommandError
from seca_ros.commands import can_decode
from seca_ros.io import can_diag
from seca_ros.io.bag import BagReader
from seca_ros.io.can_decoder import MotorFrameDecoder
from seca_ros.io.can_log import read_log
from seca_ros.io.cdr import decode_joint_state, encode_diagnostic_array

T = 1e-3
CPR = 4096
T0 = 1_700_000_000.0  # epoch-like receive times: the stamps must stay exact anyway
N = 500
OFFSET = 2**31 - 700  # the encoder count wraps at the int32 limit within the log


def crc8(data: bytes) -> int:
    crc = 0xFF
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1D) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc ^ 0xFF


def with_crc(body: bytes) -> bytes:
    return body + bytes([crc8(body)])


def count_of(k: int) -> int:
    return OFFSET + 5 * k


def u_raw(k: int) -> int:
    return (k * 53) % 24000 - 12000


def i_raw(k: int) -> int:
    return (k * 17) % 4000 - 2000


def wrap32(v: int) -> int:
    return (v + 2**31) % 2**32 - 2**31


def contract_frames() -> list[tuple[float, int, bytes, bool, bool]]:
    """(t, id, data, extended, remote) of N samples with known faults."""
    rng = random.Random(11)
    out = []
    for k in range(N):
        t = T0 + k * T + rng.uniform(-1e-3, 1e-3)
        status = 0x02 if k == 300 else 0
        enc = with_crc(struct.pack("<iBBB", wrap32(count_of(k)), k & 0xFF, status, 0))
        volt = with_crc(struct.pack("<hhBBB", u_raw(k), i_raw(k), k & 0xFF, status, 0))
        if k == 50:
            enc = enc[:7] + bytes([enc[7] ^ 0x5A])  # bad CRC
        if k == 320:
            volt = volt[:7]                         # DLC 7
        pair = [(t, 0x181, enc, False, False), (t + 1.35e-4, 0x281, volt, False, False)]
        if k == 200:
            pair.reverse()
        if k == 60:
            pair = pair[:1]                         # voltage frame lost
        if 100 <= k < 105:
            pair = []                               # burst of 5 samples lost
        if k == 210:
            pair.append(pair[0])                    # duplicate encoder frame
        out += pair
        if k == 150:
            out += [(t + 2e-4, 0x123, bytes(8), False, False),
                    (t + 3e-4, 0x182, enc, False, False),          # node id 2
                    (t + 4e-4, 0x181, enc, True, False),           # extended 0x00000181
                    (t + 5e-4, 0x181, b"", False, True)]           # remote frame
    return out


EXPECTED = {
    "frames": 2 * N - 1 - 10 + 1 + 4, "samples": N - 9, "lost_samples": 9, "paired": 2 * (N - 9),
    "bad_crc": 1, "wrong_length": 1, "unpaired": 3, "duplicate": 1, "fault": 2,
    "over_current": 2, "encoder_fault": 0, "under_voltage": 0, "partner_rejected": 0,
    "unknown_id": 2, "extended_id": 1, "not_data": 1, "reanchors": 0, "resyncs": 0,
}
MISSING = {50, 60, 100, 101, 102, 103, 104, 300, 320}


def write_candump(path: Path) -> None:
    lines = []
    for t, fid, data, ext, remote in contract_frames():
        ident = f"{fid:08X}" if ext else f"{fid:03X}"
        payload = "R" if remote else data.hex().upper()
        lines.append(f"({t:.6f}) can0 {ident}#{payload}\n")
    path.write_text("".join(lines))


def write_with(writer_cls, path: Path) -> None:
    writer = writer_cls(str(path))
    for t, fid, data, ext, remote in contract_frames():
        writer.on_message_received(can.Message(
            timestamp=t, arbitration_id=fid, is_extended_id=ext, is_remote_frame=remote,
            data=None if remote else data, dlc=8 if remote else len(data), channel=0))
    writer.stop()


WRITERS = {".log": write_candump,
           ".asc": lambda p: write_with(can.ASCWriter, p),
           ".blf": lambda p: write_with(can.BLFWriter, p)}


def check(samples, counts) -> None:
    for key, value in EXPECTED.items():
        assert counts[key] == value, key
    assert [s.seq for s in samples] == [k for k in range(N) if k not in MISSING]
    prev = None
    for s in samples:
        k = s.seq
        assert s.encoder_count == wrap32(count_of(k))
        assert s.position_rad == pytest.approx(count_of(k) * 2 * math.pi / CPR, rel=1e-12)
        assert s.voltage_v == pytest.approx(u_raw(k) * 0.001, abs=1e-12)
        assert s.current_a == pytest.approx(i_raw(k) * 0.01, abs=1e-12)
        # on the 1 ms grid despite the ±1 ms receive jitter
        assert s.stamp_ns - samples[0].stamp_ns == k * 1_000_000
        if prev is not None:
            assert s.velocity_rad_s == pytest.approx(5 * 2 * math.pi / CPR / T, rel=1e-9)
        prev = s


@pytest.mark.parametrize("suffix", [".log", ".asc", ".blf"])
def test_log_formats_decode_to_expected_samples(tmp_path, suffix):
    path = tmp_path / f"rig{suffix}"
    WRITERS[suffix](path)
    decoder = MotorFrameDecoder()
    samples = list(read_log(path, decoder))
    check(samples, decoder.counts)


def _run(argv: list[str]) -> int:
    parser = argparse.ArgumentParser()
    can_decode.add_arguments(parser)
    return can_decode.run(parser.parse_args(argv))


def test_can_decode_writes_bag_and_summary(tmp_path, capsys):
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.serialization import deserialize_message

    log = tmp_path / "drive.log"
    write_candump(log)
    assert _run([str(log)]) == 0
    out = capsys.readouterr().out
    assert f"{N - 9} samples" in out and "bad_crc=1" in out
    bag = tmp_path / "drive_bag"  # default: next to the log
    with BagReader(bag) as reader:
        msgs = list(reader.messages())
    states = [m for m in msgs if m.connection.topic == "/seca/motor/state"]
    diags = [m for m in msgs if m.connection.topic == "/diagnostics"]
    assert len(states) == N - 9 and len(diags) == 1
    ks = [k for k in range(N) if k not in MISSING]
    first = decode_joint_state(states[0].data).stamp_ns
    for k, m in zip(ks, states, strict=True):
        js = decode_joint_state(m.data)
        assert js.names == ("seca_motor",) and js.frame_id == "seca_motor"
        assert js.stamp_ns - first == k * 1_000_000 and m.log_time_ns == js.stamp_ns
        assert js.position[0] == pytest.approx(count_of(k) * 2 * math.pi / CPR, rel=1e-12)
        assert js.effort[0] == pytest.approx(u_raw(k) * 0.001, abs=1e-12)
    arr = deserialize_message(diags[0].data, DiagnosticArray)
    values = {kv.key: kv.value for kv in arr.status[0].values}
    assert values["samples_published"] == str(N - 9)
    assert values["rejected.bad_crc"] == "1" and values["fault.over_current"] == "2"
    assert values["lost_samples"] == "9"
    assert arr.status[0].level == bytes([can_diag.WARN])


def test_diagnostic_array_cdr_equals_rclpy():
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
    from rclpy.serialization import deserialize_message, serialize_message

    st = can_diag.DiagStatus(2, "näme", "msg", "hw:0", (("a", "1"), ("bc", ""), ("", "x")))
    ours = encode_diagnostic_array(1_700_000_000_123_456_789, [st, st], "f")
    ref = DiagnosticArray()
    ref.header.stamp.sec, ref.header.stamp.nanosec = 1_700_000_000, 123_456_789
    ref.header.frame_id = "f"
    ros_st = DiagnosticStatus(level=bytes([2]), name="näme", message="msg", hardware_id="hw:0",
                              values=[KeyValue(key=k, value=v) for k, v in st.values])
    ref.status = [ros_st, ros_st]
    # padding bytes are unspecified in XCDR1 (rmw leaves them uninitialised, ours are
    # zero): compare through rclpy's deserializer, and the layout's length
    assert deserialize_message(ours, DiagnosticArray) == ref
    assert len(ours) == len(serialize_message(ref))


def test_can_decode_errors(tmp_path):
    with pytest.raises(CommandError, match="no such CAN log"):
        _run([str(tmp_path / "missing.log")])
    txt = tmp_path / "x.txt"
    txt.write_text("hello\n")
    with pytest.raises(CommandError, match="unknown CAN log format"):
        _run([str(txt)])
    other = tmp_path / "other.log"
    other.write_text("".join(f"({T0 + i * T:.6f}) can0 123#0011223344556677\n"
                             for i in range(20)))
    with pytest.raises(CommandError, match="no motor samples") as exc:
        _run([str(other)])
    assert "\n" not in str(exc.value)
    assert not (tmp_path / "other_bag").exists()
    empty = tmp_path / "empty.log"
    empty.write_text("")
    with pytest.raises(CommandError, match="no CAN frames"):
        _run([str(empty)])
    good = tmp_path / "good.log"
    write_candump(good)
    assert _run([str(good), "--out", str(tmp_path / "b")]) == 0
    with pytest.raises(CommandError, match="already exists"):
        _run([str(good), "--out", str(tmp_path / "b")])
    with pytest.raises(ValueError, match="DBC file not found"):
        _run([str(good), "--out", str(tmp_path / "c"), "--dbc", str(tmp_path / "no.dbc")])


def test_seca_cli_one_line_errors(tmp_path, capsys):
    from seca_ros.cli import main

    assert main(["can-decode", str(tmp_path / "nope.blf")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"seca: error: no such CAN log: {tmp_path / 'nope.blf'}"]
    log = tmp_path / "ok.log"
    write_candump(log)
    assert main(["can-decode", str(log), "--out", str(tmp_path / "bag")]) == 0
    assert (tmp_path / "bag" / "metadata.yaml").is_file()
