"""Damaged CAN input loses nothing that can still be read: bad lines of candump and
ASC logs, garbage and truncation in ``.blf`` files, a receive time that jumps, two
whole samples arriving swapped; over logs written by python-can's writers (and by
hand where a writer would rewrite the timestamps) and a real python-can ``virtual``
bus. Frames are built here from the contract alone (``struct`` and a bitwise CRC)."""

from __future__ import annotations

import math
import struct
import threading
import time
import uuid
from pathlib import Path

import can
import pytest

from seca_ros.cli import main
from seca_ros.io.bag import BagReader
from seca_ros.io.can_bus import BusReader
from seca_ros.io.can_decoder import FRAME_BUCKETS, MotorFrameDecoder
from seca_ros.io.can_log import read_log
from seca_ros.io.can_log_report import LogReport
from seca_ros.io.cdr import decode_joint_state

T = 1e-3
CPR = 4096
T0 = 1_700_000_000.0
STEP = 3  # encoder counts per sample


def crc8(data: bytes) -> int:
    crc = 0xFF
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1D) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc ^ 0xFF


def sample_frames(k: int, t: float) -> list[can.Message]:
    enc = struct.pack("<iBBB", STEP * k, k & 0xFF, 0, 0)
    volt = struct.pack("<hhBBB", (k * 7) % 5000 - 2500, k % 300, k & 0xFF, 0, 0)
    return [can.Message(timestamp=t, arbitration_id=0x181, is_extended_id=False,
                        data=enc + bytes([crc8(enc)]), channel=0),
            can.Message(timestamp=t + 1.5e-4, arbitration_id=0x281, is_extended_id=False,
                        data=volt + bytes([crc8(volt)]), channel=0)]


def clean(n: int) -> list[can.Message]:
    return [m for k in range(n) for m in sample_frames(k, T0 + k * T)]


def swapped(n: int, pairs: tuple[int, ...]) -> list[can.Message]:
    """Samples k and k+1 (k in ``pairs``) arrive whole, k+1 first; times increase."""
    order = list(range(n))
    for k in pairs:
        order[k], order[k + 1] = order[k + 1], order[k]
    return [m for i, k in enumerate(order) for m in sample_frames(k, T0 + i * T)]


def glitched(n: int, frame_index: int, jump_s: float) -> list[can.Message]:
    frames = clean(n)
    frames[frame_index].timestamp += jump_s
    return frames


def check_all(samples, n: int) -> None:
    """Every sample 0..n-1 once, in order, on the 1 ms grid, velocity from counts."""
    assert [s.seq - samples[0].seq for s in samples] == list(range(n))
    for i, s in enumerate(samples):
        assert s.stamp_ns - samples[0].stamp_ns == i * 1_000_000
        assert s.encoder_count == STEP * i
        assert s.voltage_v == pytest.approx(((i * 7) % 5000 - 2500) * 1e-3, abs=1e-12)
        if i:
            assert s.velocity_rad_s == pytest.approx(STEP * 2 * math.pi / CPR / T, rel=1e-9)


def feed_all(frames, decoder=None):
    d = decoder or MotorFrameDecoder()
    out = []
    for m in frames:
        out += d.feed_message(m)
    return d, out + d.flush()


def accounted(d: MotorFrameDecoder) -> bool:
    c = d.counts
    return c["frames"] == sum(c[b] for b in FRAME_BUCKETS) + d.pending_frames


# ------------------------------------------------------------------ decoder, arrival


@pytest.mark.parametrize("frame_index", [40, 41, 0, 1, 2 * 59 + 1])
@pytest.mark.parametrize("jump_s", [1.0, -1.0, 0.4])
def test_receive_time_glitch_loses_nothing(frame_index, jump_s):
    d, s = feed_all(glitched(60, frame_index, jump_s))
    check_all(s, 60)
    c = d.counts
    assert c["samples"] == 60 and c["paired"] == 120 and c["lost_samples"] == 0
    assert c["unpaired"] == 0 and c["resyncs"] == 0 and c["reanchors"] == 0
    # on the grid of the true receive times (float seconds: within a microsecond)
    assert c["time_glitches"] == 1 and abs(s[0].stamp_ns - round(T0 * 1e9)) < 1000
    assert accounted(d)


def test_glitch_of_two_frames_of_one_sample():
    frames = clean(60)
    frames[40].timestamp += 1.0
    frames[41].timestamp += 1.0
    d, s = feed_all(frames)
    check_all(s, 60)
    assert d.counts["time_glitches"] == 2 and d.counts["lost_samples"] == 0


def test_real_outage_is_still_unwrapped_from_the_receive_time():
    # 300 samples really missing: the counter moved 300 mod 256; the clock decides
    frames = clean(100) + [m for k in range(400, 500) for m in sample_frames(k, T0 + k * T)]
    d, s = feed_all(frames)
    assert [x.seq for x in s] == list(range(100)) + list(range(400, 500))
    assert d.counts["lost_samples"] == 300 and d.counts["time_glitches"] == 0
    assert s[100].stamp_ns - s[0].stamp_ns == 400 * 1_000_000


@pytest.mark.parametrize("pairs", [(40,), (10, 30, 32, 51), (58,)])
def test_two_whole_samples_swapped_lose_nothing(pairs):
    d, s = feed_all(swapped(60, pairs))
    check_all(s, 60)
    c = d.counts
    assert c["samples"] == 60 and c["unpaired"] == 0 and c["lost_samples"] == 0
    assert accounted(d)


def test_a_really_lost_sample_is_still_counted_after_waiting():
    frames = [m for m in clean(60) if not (m.data[4] == 20)]
    d, s = feed_all(frames)
    assert [x.seq for x in s] == [k for k in range(60) if k != 20]
    assert d.counts["lost_samples"] == 1 and d.counts["unpaired"] == 0
    # the wait for sample 20 ends at the pair window (2): 21 is out once 22 arrives
    d2 = MotorFrameDecoder()
    out = []
    for m in frames:
        got = d2.feed_message(m)
        if any(x.seq == 21 for x in got):
            assert m.data[4] == 22
        out += got


# ------------------------------------------------------------------ a real virtual bus


def test_virtual_bus_glitch_and_swap_lose_nothing():
    channel = f"caneco-{uuid.uuid4().hex}"
    got: list = []
    done = threading.Event()
    frames = swapped(300, (50, 120))
    frames[2 * 200].timestamp += 1.0  # encoder frame of sample 200 (arrival order) glitched

    def on_samples(samples):
        got.extend(samples)
        if len(got) >= 300:
            done.set()

    decoder = MotorFrameDecoder()
    reader = BusReader(lambda: can.Bus(interface="virtual", channel=channel), decoder,
                       on_samples, recv_timeout_s=0.01)
    reader.start()
    tx = can.Bus(interface="virtual", channel=channel, preserve_timestamps=True,
                 receive_own_messages=False)
    try:
        deadline = time.monotonic() + 10.0
        while reader.bus is None and time.monotonic() < deadline:
            time.sleep(0.01)
        assert reader.bus is not None
        for m in frames:
            tx.send(m)
        # two more samples release the window; they are not checked
        for m in sample_frames(300, T0 + 300 * T) + sample_frames(301, T0 + 301 * T):
            tx.send(m)
        assert done.wait(10.0), len(got)
    finally:
        tx.shutdown()
        reader.stop()
    check_all(got[:300], 300)
    c = decoder.counts
    assert c["unpaired"] == 0 and c["lost_samples"] == 0 and c["time_glitches"] == 1


# ------------------------------------------------------------------ logs


def write_log(path: Path, frames) -> None:
    writer = can.Logger(str(path))
    for m in frames:
        writer.on_message_received(m)
    writer.stop()


@pytest.mark.parametrize("suffix", [".log", ".asc", ".blf"])
def test_swapped_samples_in_logs_written_by_python_can(tmp_path, suffix):
    path = tmp_path / f"swap{suffix}"
    write_log(path, swapped(400, (7, 100, 250, 398)))
    decoder = MotorFrameDecoder()
    samples = list(read_log(path, decoder))
    check_all(samples, 400)
    assert decoder.counts["unpaired"] == 0 and decoder.counts["lost_samples"] == 0


def test_glitch_in_blf_and_in_a_candump_log(tmp_path):
    frames = glitched(400, 2 * 150, 1.0)
    blf = tmp_path / "glitch.blf"
    write_log(blf, frames)  # python-can's BLF writer keeps the times as given
    # candump records receive times as they are; python-can's text writers would
    # clamp every later time to the glitch, so this one is written here
    log = tmp_path / "glitch.log"
    log.write_text("".join(f"({m.timestamp:.6f}) can0 {m.arbitration_id:03X}#{m.data.hex()}\n"
                           for m in frames))
    for path in (blf, log):
        decoder = MotorFrameDecoder()
        samples = list(read_log(path, decoder))
        check_all(samples, 400)
        assert decoder.counts["time_glitches"] == 1 and decoder.counts["lost_samples"] == 0


def damage_text(path: Path, lines: dict[int, bytes]) -> None:
    """Replace the given 1-based lines of a text log with raw bytes."""
    raw = path.read_bytes().split(b"\n")
    for number, text in lines.items():
        raw[number - 1] = text
    path.write_bytes(b"\n".join(raw))


def frame_line_numbers(path: Path) -> dict[tuple[int, int], int]:
    """(id, counter) -> line number of that frame in a text log written by python-can."""
    out = {}
    for number, line in enumerate(path.read_text().splitlines(), 1):
        parts = line.split()
        if path.suffix == ".log" and len(parts) in (3, 4):
            ident, data = parts[2].split("#")
            out[(int(ident, 16), bytes.fromhex(data)[4])] = number
        elif path.suffix == ".asc" and len(parts) >= 14 and parts[2] in ("181", "281"):
            out[(int(parts[2], 16), int(parts[10], 16))] = number
    return out


@pytest.mark.parametrize("suffix", [".log", ".asc"])
def test_bad_lines_are_counted_warned_and_skipped(tmp_path, suffix, capsys):
    path = tmp_path / f"drive{suffix}"
    write_log(path, clean(250))  # no counter wraps: (id, counter) names one line
    where = frame_line_numbers(path)
    if suffix == ".log":
        bad_hex, cut = b"(1700000000.010000) can0 181#0a00zz", b"(1700000000.3)"
    else:
        bad_hex = b"   0.010000 1  181             Rx   d 8 1E 00 00 00 zz 00 00 00"
        cut = b"   0.300000 1  181  Rx"
    bad = {where[(0x181, 10)]: bad_hex, where[(0x281, 77)]: b"\xff\xfe\x00garbage\x80",
           where[(0x181, 200)]: cut}
    damage_text(path, bad)
    report = LogReport(path)
    decoder = MotorFrameDecoder()
    samples = list(read_log(path, decoder, report))
    assert report.bad_lines == 3 and report.bad_blocks == 0
    assert [w.split(": ")[0] for w in report.warnings] == [f"{path}:{n}" for n in sorted(bad)]
    lost = {10, 77, 200}
    assert [s.seq for s in samples] == [k for k in range(250) if k not in lost]
    assert decoder.counts["unpaired"] == 3 and decoder.counts["lost_samples"] == 3

    out = tmp_path / "bag"
    assert main(["can-decode", str(path), "--out", str(out)]) == 0
    captured = capsys.readouterr()
    warnings = [ln for ln in captured.err.splitlines() if ln.startswith("seca: warning: ")]
    assert [w.split(": ")[2] for w in warnings] == [f"{path}:{n}" for n in sorted(bad)]
    assert "3 bad lines" in captured.out
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.serialization import deserialize_message

    with BagReader(out) as reader:
        msgs = list(reader.messages())
    states = [m for m in msgs if m.connection.topic == "/seca/motor/state"]
    assert len(states) == 247
    assert decode_joint_state(states[-1].data).position[0] == pytest.approx(
        249 * STEP * 2 * math.pi / CPR, rel=1e-12)
    diag = deserialize_message([m for m in msgs if m.connection.topic == "/diagnostics"][0].data,
                               DiagnosticArray)
    values = {kv.key: kv.value for kv in diag.status[0].values}
    assert values["bad_lines"] == "3" and values["bad_blocks"] == "0"


def test_asc_frame_line_python_can_would_skip_silently_is_a_bad_line(tmp_path):
    path = tmp_path / "drive.asc"
    write_log(path, clean(100))
    where = frame_line_numbers(path)
    n = where[(0x181, 40)]
    raw = path.read_bytes().split(b"\n")
    assert b" Rx " in raw[n - 1]
    raw[n - 1] = b"   0.0x0000 1  181             Rx   d 8 78 00 00 00 28 00 00 F1"
    # a comment, a statistic and a J1939 event: none is a CAN frame, none is damage
    raw.insert(5, b"// a comment")
    raw.insert(6, b"   0.000500 1  Statistic: D 0 R 0 XD 0 XR 0 E 0 O 0 B 0.00%")
    raw.insert(7, b"   0.000600 1  J1939TP FEECp 6 0 Rx d 8 00 00 00 00 00 00 00 00")
    path.write_bytes(b"\n".join(raw))
    report = LogReport(path)
    decoder = MotorFrameDecoder()
    samples = list(read_log(path, decoder, report))
    assert report.bad_lines == 1, report.warnings
    assert report.warnings[0].startswith(f"{path}:{n + 3}: bad line skipped (a frame line")
    assert [s.seq for s in samples] == [k for k in range(100) if k != 40]


def test_nothing_usable_is_one_line_exit_2(tmp_path, capsys):
    path = tmp_path / "junk.log"
    path.write_bytes(b"garbage\n\x00\x01\x02\n(1.0) can0\n")
    assert main(["can-decode", str(path), "--out", str(tmp_path / "b")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("seca: error: ")
    assert "3 bad lines" in err[0] and f"{path}:1:" in err[0]
    assert not (tmp_path / "b").exists()
    blf = tmp_path / "head.blf"
    write_log(blf, clean(10))
    whole = blf.read_bytes()
    blf.write_bytes(whole[:40])  # inside the file header
    assert main(["can-decode", str(blf), "--out", str(tmp_path / "c")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "not a readable BLF file" in err[0]
    blf.write_bytes(whole[:100])  # a header, no object
    assert main(["can-decode", str(blf), "--out", str(tmp_path / "c")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "no CAN frames" in err[0] and "file truncated" in err[0]


def write_blf(path: Path, frames, container: int = 4096) -> None:
    writer = can.BLFWriter(str(path), max_container_size=container)
    for m in frames:
        writer.on_message_received(m)
    writer.stop()


def container_offsets(data: bytes) -> list[tuple[int, int]]:
    """(offset, size) of the top-level objects of a BLF (header size at byte 4)."""
    pos, out = struct.unpack_from("<I", data, 4)[0], []
    while pos + 16 <= len(data):
        sig, _, _, size, _ = struct.unpack_from("<4sHHII", data, pos)
        assert sig == b"LOBJ"
        out.append((pos, size))
        pos += size + size % 4
    return out


def test_truncated_blf_keeps_every_complete_frame(tmp_path):
    path = tmp_path / "rig.blf"
    write_blf(path, clean(2000))
    data = path.read_bytes()
    for cut in (len(data) // 2, len(data) - 7, len(data) * 3 // 4 + 5):
        part = tmp_path / f"cut{cut}.blf"
        part.write_bytes(data[:cut])
        # python-can's own reader is the reference for what a truncated file holds
        reference = MotorFrameDecoder()
        expected = [s.seq for m in can.BLFReader(str(part)) for s in reference.feed_message(m)]
        expected += [s.seq for s in reference.flush()]
        report = LogReport(part)
        decoder = MotorFrameDecoder()
        samples = list(read_log(part, decoder, report))
        assert [s.seq for s in samples] == expected and len(expected) > 500
        assert report.bad_blocks >= 1
        assert any("file truncated" in w for w in report.warnings)


def test_garbage_inside_a_blf_loses_only_the_damaged_container(tmp_path, capsys):
    path = tmp_path / "rig.blf"
    write_blf(path, clean(2000))
    data = bytearray(path.read_bytes())
    objects = container_offsets(bytes(data))
    assert len(objects) > 10
    off, size = objects[5]
    data[off + 40: off + 60] = b"\xa5" * 20                 # deflate stream damaged
    off2, _ = objects[9]
    data[off2: off2 + 4] = b"JUNK"                          # an object signature destroyed
    path.write_bytes(bytes(data))
    report = LogReport(path)
    decoder = MotorFrameDecoder()
    samples = list(read_log(path, decoder, report))
    seqs = [s.seq for s in samples]
    assert report.bad_blocks == 2, report.warnings
    missing = sorted(set(range(2000)) - set(seqs))
    # about two containers' worth (4 KiB of 48-byte objects, two per sample) lost, no more
    assert 0 < len(missing) <= 2 * (4096 // 48 // 2 + 2), len(missing)
    assert seqs[-1] == 1999 and seqs[:10] == list(range(10))
    with pytest.raises(Exception):  # noqa: B017, PT011 - python-can itself gives up here
        list(can.BLFReader(str(path)))
    assert main(["can-decode", str(path), "--out", str(tmp_path / "bag")]) == 0
    err = capsys.readouterr().err
    assert err.count("seca: warning: ") == 2 and f"{path}:byte {off}:" in err
