"""CAN codec and pairing decoder against INTERFACES.md ("CAN frames of the motor
controller"). Frames are packed here with ``struct`` and a bit-by-bit CRC written
from the contract, never with the code under test, and every published sample is
checked field by field against the truth of its counter, so a sample built from
two counters or carrying a corrupted value fails the test."""

from __future__ import annotations

import math
import random
import struct

import cantools
import pytest

from seca_ros.io import can_decoder
from seca_ros.io.can_codec import (
    INT32_MAX,
    MotorCodec,
    crc8_sae_j1850,
)
from seca_ros.io.can_decoder import MotorFrameDecoder
from seca_ros.io.can_emitter import CanEmitter, FaultPlan

ENC_ID, VOLT_ID = 0x181, 0x281
T = 1e-3
CPR = 4096


def crc_reference(data: bytes) -> int:
    """CRC-8/SAE-J1850 bit by bit, from its definition."""
    crc = 0xFF
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1D) & 0xFF if crc & 0x80 else (crc << 1) & 0xFF
    return crc ^ 0xFF


def enc_frame(count: int, ctr: int, status: int = 0) -> bytes:
    body = struct.pack("<iBBB", count, ctr & 0xFF, status, 0)
    return body + bytes([crc_reference(body)])


def volt_frame(u_raw: int, i_raw: int, ctr: int, status: int = 0) -> bytes:
    body = struct.pack("<hhBBB", u_raw, i_raw, ctr & 0xFF, status, 0)
    return body + bytes([crc_reference(body)])


# truth of sample k: a count ramp of 3 counts/sample (+ offset), voltage/current unique per k
def truth_count(k: int, offset: int = 0, step: int = 3) -> int:
    return offset + step * k


def truth_u_raw(k: int) -> int:
    return (k * 37) % 20000 - 10000


def truth_i_raw(k: int) -> int:
    return (k * 11) % 3000 - 1500


def wrap32(v: int) -> int:
    return (v + 2**31) % 2**32 - 2**31


def stream(n: int, *, t0: float = 100.0, offset: int = 0, step: int = 3, jitter: float = 0.0,
           seed: int = 1, k0: int = 0):
    """Ideal frames (id, data, dlc, extended, t) of samples k0..k0+n-1, encoder first."""
    rng = random.Random(seed)
    out = []
    for k in range(k0, k0 + n):
        t = t0 + k * T
        e = enc_frame(wrap32(truth_count(k, offset, step)), k)
        v = volt_frame(truth_u_raw(k), truth_i_raw(k), k)
        out.append([ENC_ID, e, 8, False, t + rng.uniform(-jitter, jitter)])
        out.append([VOLT_ID, v, 8, False, t + 1.35e-4 + rng.uniform(-jitter, jitter)])
    return out


def decode(frames, decoder: MotorFrameDecoder | None = None):
    d = decoder or MotorFrameDecoder()
    samples = []
    for f in frames:
        samples += d.feed(*f)
    samples += d.flush()
    return d, samples


def check_samples(samples, *, offset: int = 0, step: int = 3, k0: int = 0, seq0: int | None = None):
    """Every sample equals the truth of its own counter; counters strictly increase."""
    seq0 = samples[0].seq if seq0 is None else seq0
    prev = None
    for s in samples:
        k = s.seq - seq0 + k0
        assert s.encoder_count == wrap32(truth_count(k, offset, step))
        assert s.position_rad == pytest.approx(truth_count(k, offset, step) * 2 * math.pi / CPR,
                                               rel=1e-12)
        assert s.voltage_v == pytest.approx(truth_u_raw(k) * 0.001, abs=1e-12)
        assert s.current_a == pytest.approx(truth_i_raw(k) * 0.01, abs=1e-12)
        if prev is not None:
            assert s.seq > prev.seq
            assert s.stamp_ns > prev.stamp_ns
            assert s.velocity_rad_s == pytest.approx(step * 2 * math.pi / CPR / T, rel=1e-9)
        prev = s


def accounted(d: MotorFrameDecoder) -> bool:
    c = d.counts
    return c["frames"] == sum(c[b] for b in can_decoder.FRAME_BUCKETS) + d.pending_frames


# ------------------------------------------------------------------------- CRC, DBC


def test_crc_check_value_and_reference():
    assert crc8_sae_j1850(b"123456789") == 0x4B
    assert crc_reference(b"123456789") == 0x4B
    rng = random.Random(3)
    for _ in range(500):
        data = bytes(rng.randrange(256) for _ in range(rng.randrange(0, 12)))
        assert crc8_sae_j1850(data) == crc_reference(data)


def test_dbc_matches_the_contract(config_dir):
    db = cantools.database.load_file(str(config_dir / "seca_motor.dbc"))
    enc = db.get_message_by_frame_id(0x181)
    volt = db.get_message_by_frame_id(0x281)
    assert (enc.name, volt.name) == ("MOTOR_ENCODER", "MOTOR_VOLTAGE")
    # (start bit, length, signed, scale) per INTERFACES.md; all little-endian
    expect = {
        enc: {"EncoderCount": (0, 32, True, 1), "SeqCounter": (32, 8, False, 1),
              "Status": (40, 8, False, 1), "Reserved": (48, 8, False, 1),
              "CRC": (56, 8, False, 1)},
        volt: {"Voltage": (0, 16, True, 0.001), "Current": (16, 16, True, 0.01),
               "SeqCounter": (32, 8, False, 1), "Status": (40, 8, False, 1),
               "Reserved": (48, 8, False, 1), "CRC": (56, 8, False, 1)},
    }
    for msg, signals in expect.items():
        assert msg.length == 8 and not msg.is_extended_frame
        assert {s.name for s in msg.signals} == set(signals)
        for name, (start, length, signed, scale) in signals.items():
            sig = msg.get_signal_by_name(name)
            assert (sig.start, sig.length, sig.is_signed) == (start, length, signed), name
            assert sig.byte_order == "little_endian"
            assert sig.scale == scale and sig.offset == 0
    # and cantools decodes our independently packed frames to the contract's values
    d = volt.decode(volt_frame(-1234, 250, 7, 4))
    assert d["Voltage"] == pytest.approx(-1.234) and d["Current"] == pytest.approx(2.5)
    assert (d["SeqCounter"], d["Status"]) == (7, 4)
    assert enc.decode(enc_frame(-5, 255))["EncoderCount"] == -5


def test_fast_path_equals_cantools():
    fast, slow = MotorCodec(), MotorCodec(fast=False)
    assert fast.fast and not slow.fast
    rng = random.Random(5)
    for _ in range(2000):
        data = bytes(rng.randrange(256) for _ in range(8))
        assert fast.decode_encoder(data) == slow.decode_encoder(data)
        assert fast.decode_voltage(data) == slow.decode_voltage(data)
        sc = slow.voltage.decode(data, decode_choices=False)
        u, i, ctr, status, crc = fast.decode_voltage(data)
        assert (u, i, ctr, status, crc) == (sc["Voltage"], sc["Current"], sc["SeqCounter"],
                                            sc["Status"], sc["CRC"])
    # the decoder gives identical samples on either path
    frames = stream(300)
    _, a = decode(frames, MotorFrameDecoder(fast))
    _, b = decode(frames, MotorFrameDecoder(slow))
    assert a == b and len(a) == 300


def test_encoder_frames_match_the_contract():
    codec = MotorCodec()
    assert codec.encode_encoder(-123456, 300, 2) == enc_frame(-123456, 300 & 0xFF, 2)
    assert codec.encode_encoder(INT32_MAX + 5, 1) == enc_frame(wrap32(INT32_MAX + 5), 1)
    assert codec.encode_voltage(-1.2345, 2.504, 9) == volt_frame(round(-1234.5), 250, 9)
    assert codec.encode_voltage(100.0, -1000.0, 0) == volt_frame(32767, -32768, 0)  # saturated


# ------------------------------------------------------------------------- decoding


def test_clean_stream_decodes_exactly():
    d, s = decode(stream(1000))
    assert len(s) == 1000 and d.counts["samples"] == 1000
    assert d.counts["paired"] == 2000 and d.counts["lost_samples"] == 0
    assert s[0].velocity_rad_s == 0.0
    check_samples(s)
    assert accounted(d)


def test_bad_crc_wrong_dlc_rejected():
    frames = stream(100)
    frames[20][1] = frames[20][1][:7] + bytes([frames[20][1][7] ^ 0x01])   # enc of k=10
    frames[41][1] = frames[41][1][:3] + bytes([frames[41][1][3] ^ 0x10]) + frames[41][1][4:]
    frames[60][2] = 7                                                       # enc k=30, DLC 7
    frames[61][1] = frames[61][1][:6]                                       # volt k=30, 6 bytes
    frames[61][2] = 6
    d, s = decode(frames)
    c = d.counts
    assert c["bad_crc"] == 2 and c["wrong_length"] == 2
    assert c["unpaired"] == 2  # the partners of the two bad-CRC frames
    assert [x.seq for x in s if x.seq in (10, 20, 30)] == []
    assert c["lost_samples"] == 3 and len(s) == 97
    check_samples(s)
    assert accounted(d)


def test_single_and_burst_losses_keep_velocity_right():
    # the voltage frame of k=50, and both frames of the 15 samples k=100..114
    lost = {2 * 50 + 1} | set(range(2 * 100, 2 * 115))
    frames = [f for i, f in enumerate(stream(400)) if i not in lost]
    d, s = decode(frames)
    c = d.counts
    seqs = {x.seq for x in s}
    assert 50 not in seqs and not seqs & set(range(100, 115)) and 115 in seqs
    assert c["lost_samples"] == 1 + 15 and len(s) == 400 - 16
    assert c["unpaired"] == 1
    check_samples(s)  # includes velocity after each gap = position step / (gap × 1 ms)
    after = next(x for x in s if x.seq == 115)
    assert after.velocity_rad_s == pytest.approx(3 * 2 * math.pi / CPR / T, rel=1e-12)


def test_two_counters_are_never_mixed():
    # encoder of k=10 and voltage of k=11 lost: voltage 10 and encoder 11 must not pair
    frames = stream(30)
    del frames[23]  # voltage k=11
    del frames[20]  # encoder k=10
    d, s = decode(frames)
    assert {x.seq for x in s}.isdisjoint({10, 11})
    assert d.counts["unpaired"] == 2 and d.counts["lost_samples"] == 2
    check_samples(s)
    assert accounted(d)


def test_reordered_pairs_and_duplicates():
    frames = stream(200)
    for k in range(0, 200, 3):  # every third pair swapped
        frames[2 * k], frames[2 * k + 1] = frames[2 * k + 1], frames[2 * k]
    dup = [list(frames[41]), list(frames[100]), list(frames[100])]
    frames.insert(42, dup[0])          # immediate duplicate
    frames.insert(110, dup[1])         # duplicate of an already published sample
    frames.append(dup[2])              # very late duplicate
    d, s = decode(frames)
    assert len(s) == 200 and d.counts["duplicate"] == 3
    assert d.counts["unpaired"] == 0 and d.counts["lost_samples"] == 0
    check_samples(s)
    assert accounted(d)


def test_seq_counter_wrap_and_encoder_int32_wrap():
    offset = INT32_MAX - 1000
    d, s = decode(stream(1500, offset=offset, step=7))  # counter wraps 5 times, count once
    assert len(s) == 1500 and [x.seq for x in s] == list(range(1500))
    assert any(x.encoder_count < 0 for x in s) and s[0].encoder_count > 0
    check_samples(s, offset=offset, step=7)
    # backwards too
    d, s = decode(stream(600, offset=-(2**31) + 500, step=-5))
    check_samples(s, offset=-(2**31) + 500, step=-5)


def test_long_outage_unwraps_counter_from_receive_time():
    # 300 samples missing: the counter moved 300 mod 256 = 44; the receive clock says 300
    frames = stream(100) + stream(100, k0=400)
    d, s = decode(frames)
    assert [x.seq for x in s] == list(range(100)) + list(range(400, 500))
    assert d.counts["lost_samples"] == 300
    check_samples(s)


@pytest.mark.parametrize("bit,reason", [(1, "encoder_fault"), (2, "over_current"),
                                        (4, "under_voltage")])
def test_fault_bits_reject_the_sample(bit, reason):
    frames = stream(100)
    frames[40][1] = enc_frame(truth_count(20), 20, bit)                     # enc only
    frames[61][1] = volt_frame(truth_u_raw(30), truth_i_raw(30), 30, bit)   # volt only
    frames[80][1] = enc_frame(truth_count(40), 40, bit | 8)                 # both (+bit 3)
    frames[81][1] = volt_frame(truth_u_raw(40), truth_i_raw(40), 40, bit)
    d, s = decode(frames)
    c = d.counts
    assert c[reason] == 4 and c["fault"] == 4
    assert sum(c[r] for r in can_decoder.FAULT_REASONS) == 4
    assert c["partner_rejected"] == 2
    assert {x.seq for x in s}.isdisjoint({20, 30, 40}) and len(s) == 97
    assert c["lost_samples"] == 3
    check_samples(s)
    assert accounted(d)


def test_partner_rejected_after_release():
    # the fault frame comes first and is released at once; its late partner still
    # counts as partner_rejected, not as unpaired
    frames = stream(20)
    frames[10][1] = enc_frame(truth_count(5), 5, 1)
    frames.insert(14, frames.pop(11))  # voltage of k=5 arrives after k=6
    d, s = decode(frames)
    assert d.counts["partner_rejected"] == 1 and d.counts["unpaired"] == 0
    check_samples(s)


def test_unknown_other_node_extended_and_remote_frames():
    frames = stream(50)
    extra = [
        [0x182, enc_frame(1, 3), 8, False, 100.0031],   # encoder of node id 2
        [0x282, volt_frame(1, 1, 3), 8, False, 100.0032],
        [0x123, bytes(8), 8, False, 100.0033],
        [ENC_ID, enc_frame(0, 4), 8, True, 100.0041],   # 29-bit id 0x181
    ]
    for i, f in enumerate(extra):
        frames.insert(7 + 3 * i, f)
    d = MotorFrameDecoder()
    s = []
    for f in frames:
        s += d.feed(*f)
    s += d.feed(ENC_ID, b"", 0, False, 100.1, is_remote=True)
    s += d.feed(0, b"", 0, False, 100.1, is_error=True)
    s += d.flush()
    c = d.counts
    assert c["unknown_id"] == 3 and c["extended_id"] == 1 and c["not_data"] == 2
    assert len(s) == 50
    check_samples(s)
    assert accounted(d)


def test_stamps_on_grid_despite_receive_jitter():
    d, s = decode(stream(5000, jitter=1e-3, seed=9))
    assert d.counts["reanchors"] == 0
    t0 = s[0].stamp_ns
    for x in s:
        assert x.stamp_ns - t0 == (x.seq - s[0].seq) * 1_000_000
        assert x.stamp_s == pytest.approx(x.stamp_ns * 1e-9, abs=1e-12)
    # the anchor is a receive time: within the jitter of the ideal sample time
    assert abs(t0 * 1e-9 - 100.0) <= 1e-3 + 1e-9


def test_clock_drift_reanchors_and_stamps_stay_increasing():
    # the controller's clock runs 0.1 % slow against the receive clock, ±1 ms jitter
    frames = stream(20000, jitter=1e-3, seed=4)
    for f in frames:
        f[4] += (f[4] - 100.0) * 1e-3
    d, s = decode(frames)
    assert d.counts["reanchors"] >= 2
    last = None
    for x in s:
        recv = 100.0 + x.seq * T * (1 + 1e-3)
        assert abs(x.stamp_s - recv) < 5e-3 + 3e-3  # threshold + jitter of run and anchor
        if last is not None:
            assert x.stamp_ns > last
        last = x.stamp_ns
    check_samples(s)


def test_late_anchor_is_corrected_without_going_backwards():
    frames = stream(300)
    frames[0][4] += 0.020  # the first encoder frame was received 20 ms late
    d, s = decode(frames)
    assert d.counts["reanchors"] >= 1
    steps = [b.stamp_ns - a.stamp_ns for a, b in zip(s, s[1:], strict=False)]
    assert min(steps) > 0
    assert s[-1].stamp_s == pytest.approx(100.0 + 299 * T, abs=1e-6)  # converged


def test_stall_backlog_does_not_shift_the_clock():
    # 80 samples delivered at once after an 80 ms stall (software receive stamps)
    frames = stream(1000)
    for f in frames[2 * 400:2 * 480]:
        f[4] = 100.0 + 480 * T
    d, s = decode(frames)
    assert d.counts["reanchors"] == 0
    assert all(x.stamp_ns - s[0].stamp_ns == x.seq * 1_000_000 for x in s)


def test_emitter_frames_decode_with_every_fault_counted():
    out = []
    plan = FaultPlan(bad_crc={(10, "encoder")}, wrong_length={(20, "voltage")},
                     drop={(30, "voltage")}, duplicate={(40, "encoder"), (41, "voltage")},
                     drop_samples=FaultPlan.burst(100, 10), swap={50, 51, 52},
                     status={60: 2, 61: 4})
    em = CanEmitter(out.append, faults=plan, count_offset=INT32_MAX - 300)
    for k in range(400):
        em.emit(k, 10.0 + k * T, 2 * math.pi * 3 * k / CPR, truth_u_raw(k) * 1e-3,
                truth_i_raw(k) * 1e-2)
    d = MotorFrameDecoder()
    s = []
    for m in out:
        s += d.feed_message(m)
    s += d.flush()
    c = d.counts
    assert (c["bad_crc"], c["wrong_length"], c["duplicate"]) == (1, 1, 2)
    assert c["unpaired"] == 3 and c["over_current"] == 2 and c["under_voltage"] == 2
    assert c["lost_samples"] == 3 + 10 + 2 and len(s) == 400 - 15
    check_samples(s, offset=INT32_MAX - 300)
    assert accounted(d)


def test_decoder_rejects_bad_parameters():
    with pytest.raises(ValueError, match="counts_per_rev"):
        MotorFrameDecoder(counts_per_rev=0)
    with pytest.raises(ValueError, match="pair_window"):
        MotorFrameDecoder(pair_window=0)
    with pytest.raises(ValueError, match="DBC file not found"):
        MotorCodec("/nonexistent/x.dbc")


def test_decoder_throughput_floor():
    """The pairing core decodes ≥ 3 × the physical bound of 1 Mbit/s CAN
    (7,400 frames/s); bench/bench_can.py measures it properly."""
    import time

    frames = stream(20000)
    best = math.inf
    for _ in range(3):
        d = MotorFrameDecoder()
        t = time.perf_counter()
        for f in frames:
            d.feed(*f)
        best = min(best, time.perf_counter() - t)
    assert len(frames) / best > 3 * 7400


def test_reset_stream_keeps_the_encoder_unwrap():
    # a bus outage while the count wraps: position continuous, velocity restarts at 0
    offset = INT32_MAX - 400
    d, s = decode(stream(100, offset=offset, step=5))
    d.reset_stream()
    _, s2 = decode(stream(100, offset=offset, step=5, k0=200, t0=130.0), d)
    assert s2[0].encoder_count < 0 and s2[0].velocity_rad_s == 0.0
    check_samples(s2, offset=offset, step=5, k0=200)
