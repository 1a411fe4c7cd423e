"""Columnar decoding of every topic seca reads (JointState, WrenchStamped, PointStamped)
against independent readers: rosbags' deserializer over ``mcap``'s reader, and the
exact one-message-at-a-time decoders of :mod:`seca_ros.io.cdr`.

The bags are written by ``mcap``'s own writer with rosbags' serializer, as ``ros2 bag
record`` writes them (every topic interleaved in arrival order, log times out of order
across topics, frame ids of many lengths, small chunks), with zstd, lz4 or no
compression, with or without message indexes; and by seca's own writer (the
recorder's layout)."""

from __future__ import annotations

import random
import struct
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.writer import CompressionType, IndexType, Writer
from rosbags.typesys import Stores, get_typestore

from seca_ros import topics as T
from seca_ros.io import cdr
from seca_ros.io.bag import BagReader
from seca_ros.io.msgdefs import full_definition
from seca_ros.io.session import (
    _POINT_FIELDS,
    _VECTOR_INDEX,
    _WRENCH_FIELDS,
    read_run,
    write_run_bag,
)

TS = get_typestore(Stores.ROS2_JAZZY)
T0 = 1_700_000_000_000_000_000
MS = 1_000_000
WRENCHES = (*T.TRUTH_TOPICS, *T.ESTIMATE_TOPICS, *T.FUSED_TOPICS)
POINTS = T.KISS_TOPICS
COMPRESSION = {"zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4,
               "none": CompressionType.NONE}
# frame ids of many lengths (each shifts the doubles' alignment) and a non-ASCII one
FRAMES = ("", "a", "seca_motor", "seca_clutch", "x" * 7, "y" * 8, "z" * 13, "kupplung_ü")


def _header(stamp: int, frame: str):
    return TS.types["std_msgs/msg/Header"](
        stamp=TS.types["builtin_interfaces/msg/Time"](sec=stamp // 10**9,
                                                     nanosec=stamp % 10**9),
        frame_id=frame)


def _wrench(stamp: int, frame: str, v: np.ndarray) -> bytes:
    vec = TS.types["geometry_msgs/msg/Vector3"]
    msg = TS.types[T.WRENCH_STAMPED](
        header=_header(stamp, frame),
        wrench=TS.types["geometry_msgs/msg/Wrench"](force=vec(x=v[0], y=v[1], z=v[2]),
                                                   torque=vec(x=v[3], y=v[4], z=v[5])))
    return bytes(TS.serialize_cdr(msg, T.WRENCH_STAMPED))


def _point(stamp: int, frame: str, x: float) -> bytes:
    msg = TS.types[T.POINT_STAMPED](header=_header(stamp, frame),
                                    point=TS.types["geometry_msgs/msg/Point"](x=x, y=-x, z=0.5))
    return bytes(TS.serialize_cdr(msg, T.POINT_STAMPED))


def _joint(stamp: int, k: int) -> bytes:
    msg = TS.types[T.JOINT_STATE](header=_header(stamp, T.MOTOR_FRAME), name=[T.MOTOR_JOINT],
                                  position=np.array([k * 1e-3]), velocity=np.array([1.0]),
                                  effort=np.array([0.5]))
    return bytes(TS.serialize_cdr(msg, T.JOINT_STATE))


def record_like_bag(path: Path, compression: str, indexed: bool, n: int = 1500,
                    seed: int = 3, broken: bool = False) -> Path:
    """Every seca topic as ``ros2 bag record`` stores it: arrival order shuffled within a
    few ms, some samples missing or repeated (same stamp, another value), the kiss points
    latched at a few stamps. ``broken`` adds truncated payloads (no reader decodes them)."""
    rng = random.Random(seed)
    gen = np.random.default_rng(seed)
    out: list[tuple[int, str, bytes]] = []
    for k in range(n):
        stamp = T0 + k * MS
        out.append((stamp + rng.randrange(50_000), T.MOTOR_STATE, _joint(stamp, k)))
        for topic in WRENCHES:
            if rng.random() < 0.05:
                continue  # a lost sample
            for _ in range(2 if rng.random() < 0.03 else 1):  # a repeated stamp
                data = _wrench(stamp, rng.choice(FRAMES), gen.normal(size=6))
                if broken and rng.random() < 0.02:
                    data = data[: rng.randrange(4, len(data) - 1)]
                out.append((stamp + rng.randrange(3 * MS), topic, data))
        if k % 400 == 0:
            for topic in POINTS:
                out.append((stamp + rng.randrange(MS), topic,
                            _point(stamp, rng.choice(FRAMES), 1.5e-3 + k * 1e-9)))
    out.sort(key=lambda m: m[0] + rng.randrange(2 * MS))  # arrival order, not log order
    f = path.open("wb")
    w = Writer(f, chunk_size=4096, compression=COMPRESSION[compression],
               index_types=IndexType.ALL if indexed else IndexType.NONE)
    w.start("ros2", "rosbag2")
    chans = {}
    for msgtype in (T.JOINT_STATE, T.WRENCH_STAMPED, T.POINT_STAMPED):
        sid = w.register_schema(msgtype, "ros2msg", full_definition(msgtype).encode())
        for topic in ([T.MOTOR_STATE] if msgtype == T.JOINT_STATE
                      else WRENCHES if msgtype == T.WRENCH_STAMPED else POINTS):
            chans[topic] = w.register_channel(topic, "cdr", sid,
                                              {"offered_qos_profiles": ""})
    for seq, (log_t, topic, data) in enumerate(out):
        w.add_message(chans[topic], log_time=log_t, data=data, publish_time=log_t,
                      sequence=seq)
    w.finish()
    f.close()
    return path


def rosbags_reference(path: Path) -> dict[str, list[tuple[int, tuple[float, ...]]]]:
    """topic -> [(stamp, doubles)] in log-time order (ties in file order), read with
    ``mcap``'s reader and deserialized by rosbags; what rosbags cannot read is skipped."""
    msgs = []
    with path.open("rb") as f:
        for _s, ch, m in make_reader(f).iter_messages(log_time_order=False):
            msgs.append((m.log_time, ch.topic, m.data))
    msgs.sort(key=lambda m: m[0])
    out: dict[str, list] = {}
    for _log, topic, data in msgs:
        if topic == T.MOTOR_STATE:
            continue
        msgtype = T.POINT_STAMPED if topic in POINTS else T.WRENCH_STAMPED
        try:
            msg = TS.deserialize_cdr(data, msgtype)
        except Exception:  # noqa: BLE001 - any failure of the independent reader: not read
            continue
        st = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
        if msgtype == T.POINT_STAMPED:
            vals = (msg.point.x, msg.point.y, msg.point.z)
        else:
            fo, to = msg.wrench.force, msg.wrench.torque
            vals = (fo.x, fo.y, fo.z, to.x, to.y, to.z)
        out.setdefault(topic, []).append((st, vals))
    return out


def exact_reference(reader: BagReader) -> dict[str, list[tuple[int, tuple[float, ...]]]]:
    """The same from :meth:`BagReader.messages` and the one-message decoders."""
    out: dict[str, list] = {}
    for conn, _log, data, _pub in reader.messages([*WRENCHES, *POINTS]):
        topic = conn.topic
        try:
            if topic in POINTS:
                p = cdr.decode_point_stamped(data)
                st, vals = p.stamp_ns, p.point
            else:
                w = cdr.decode_wrench_stamped(data)
                st, vals = w.stamp_ns, (*w.force, *w.torque)
        except cdr.CdrError:
            continue
        out.setdefault(topic, []).append((st, vals))
    return out


def assert_columns_equal(reader: BagReader, ref: dict) -> int:
    fields = {t: list(range(6)) for t in WRENCHES if t in reader.topics} | {
        t: [0, 1, 2] for t in POINTS if t in reader.topics}
    got = reader.stamped(fields)
    total = 0
    for topic in fields:
        stamps, values = got[topic]
        want = ref.get(topic, [])
        np.testing.assert_array_equal(stamps, [s for s, _v in want], err_msg=topic)
        np.testing.assert_array_equal(values, np.array([v for _s, v in want]).reshape(
            len(want), len(fields[topic])), err_msg=topic)
        total += len(want)
    return total


def aligned_reference(motor: np.ndarray, msgs: list, index: int, hold: bool) -> np.ndarray:
    """The motor-stamp alignment in plain Python: the first message of each stamp (in
    log order); with ``hold`` the last one stamped at or before the sample."""
    out = np.full(motor.size, np.nan)
    if hold:
        for i, s in enumerate(motor.tolist()):
            best = None
            for st, v in msgs:
                if st <= s and (best is None or st >= best[0]):
                    best = (st, v[index])
            if best is not None:
                out[i] = best[1]
        return out
    first: dict[int, float] = {}
    for st, v in msgs:
        first.setdefault(st, v[index])
    for i, s in enumerate(motor.tolist()):
        if s in first:
            out[i] = first[s]
    return out


@pytest.mark.parametrize("shuffled", [True, False])
def test_messages_in_log_time_order_ties_in_file_order(tmp_path, shuffled):
    """BagReader.messages() is mcap's reader's file order sorted stably by log time,
    whether chunks overlap (arrival order, the heap merge) or come in order (a run)."""
    path = record_like_bag(tmp_path / "b.mcap", "zstd", True, n=800)
    if not shuffled:  # the same messages rewritten in log-time order
        with path.open("rb") as f:
            msgs = sorted(((m.log_time, c.topic, m.data) for _s, c, m in
                           make_reader(f).iter_messages(log_time_order=False)),
                          key=lambda m: m[0])
        path = tmp_path / "sorted.mcap"
        with path.open("wb") as f:
            w = Writer(f, chunk_size=4096)
            w.start("ros2", "rosbag2")
            chans = {}
            for msgtype, topics in ((T.JOINT_STATE, [T.MOTOR_STATE]),
                                    (T.WRENCH_STAMPED, WRENCHES), (T.POINT_STAMPED, POINTS)):
                sid = w.register_schema(msgtype, "ros2msg", full_definition(msgtype).encode())
                for topic in topics:
                    chans[topic] = w.register_channel(topic, "cdr", sid, {})
            for seq, (log_t, topic, data) in enumerate(msgs):
                w.add_message(chans[topic], log_time=log_t, data=data, publish_time=log_t,
                              sequence=seq)
            w.finish()
    with path.open("rb") as f:
        ref = [(c.topic, m.log_time, m.data) for _s, c, m in
               make_reader(f).iter_messages(log_time_order=False)]
    ref.sort(key=lambda m: m[1])  # stable: ties keep file order
    got = [(m.connection.topic, m.log_time_ns, m.data) for m in BagReader(path).messages()]
    assert len(got) == len(ref) > 5000
    assert got == ref


@pytest.mark.parametrize("compression", ["zstd", "lz4", "none"])
@pytest.mark.parametrize("indexed", [True, False])
def test_columns_equal_rosbags_on_a_record_like_bag(tmp_path, compression, indexed):
    bag = record_like_bag(tmp_path / "rec.mcap", compression, indexed)
    reader = BagReader(bag)
    ref = rosbags_reference(bag)
    n = assert_columns_equal(reader, ref)
    assert n > 8 * 1500 * 0.9  # nearly every message is compared
    assert len({len(m.data) for m in reader.messages()}) > 4  # payload lengths do mix
    # and the motor-state samples as rosbags reads them
    batch, log_t = reader.joint_states(T.MOTOR_STATE, T.MOTOR_JOINT)
    np.testing.assert_array_equal(np.rint(batch.position / 1e-3), np.arange(1500))


@pytest.mark.parametrize("compression", ["zstd", "lz4", "none"])
def test_columns_equal_the_exact_decoders_on_broken_payloads(tmp_path, compression):
    bag = record_like_bag(tmp_path / "rec.mcap", compression, indexed=compression != "lz4",
                          broken=True, seed=5)
    reader = BagReader(bag)
    ref = exact_reference(reader)
    written = sum(1 for m in reader.messages() if m.connection.topic != T.MOTOR_STATE)
    n = assert_columns_equal(reader, ref)
    assert 0.95 * written < n < written  # some payloads are cut, the rest decode
    assert n == sum(len(v) for v in rosbags_reference(bag).values())


@pytest.mark.parametrize("compression", ["zstd", "none"])
def test_read_run_aligns_as_a_plain_python_reference(tmp_path, compression):
    bag = record_like_bag(tmp_path / "rec.mcap", compression, indexed=True, n=800)
    run = read_run(bag)
    ref = rosbags_reference(bag)
    checked = 0
    for table, msgtype, hold in ((_WRENCH_FIELDS, T.WRENCH_STAMPED, False),
                                 (_POINT_FIELDS, T.POINT_STAMPED, True)):
        for topic, entries in table.items():
            if topic not in BagReader(bag).topics:    # e.g. no torque sensor on this rig
                assert all(key not in run.aligned for key, _fld in entries)
                continue
            for key, fld in entries:
                want = aligned_reference(run.stamps_ns, ref.get(topic, []),
                                         _VECTOR_INDEX[msgtype][fld], hold)
                np.testing.assert_array_equal(run.aligned[key], want, err_msg=key)
                checked += int(np.isfinite(want).sum())
    assert checked > 800 * 13 * 0.9


@pytest.mark.parametrize("compression", ["zstd", "lz4", "none"])
def test_recorder_bag_columns_equal_rosbags(tmp_path, compression):
    """seca's own writer (the recorder's layout: nine topics per sample, latched kiss
    points), read column-wise and by rosbags."""
    n = 2000
    t = np.arange(n) * 1e-3

    class Run:
        theta_m, omega_m, u_volts = np.sin(t), np.cos(t), 0.1 * t
        tau_load, clutch_torque, normal_force = 0.3 * t, 100 * t, 300 * t
        kiss_point = 1.5e-3 + (t > 1.0) * 1e-5

    class Est:
        rise_load, pi_load = 0.31 * t, 0.29 * t
        rise_clutch, pi_clutch = 99 * t, 101 * t
        rise_normal_force, pi_normal_force = 299 * t, 301 * t
        fused_load, fused_clutch, fused_normal_force = 0.3 * t + 1e-4, 100.5 * t, 300.5 * t
        kiss_hat = 1.49e-3 + (t > 0.5) * 2e-5

    bag = tmp_path / "bag"
    stamps = T0 + np.arange(n, dtype=np.int64) * MS
    written = write_run_bag(bag, stamps, Run, Est, compression=compression)
    assert written == 9 * n + 4
    reader = BagReader(bag)
    assert assert_columns_equal(reader, rosbags_reference(next(bag.glob("*.mcap")))) == 8 * n + 4
    run = read_run(bag)
    np.testing.assert_array_equal(run.aligned["fused_clutch"], Est.fused_clutch)
    np.testing.assert_array_equal(run.aligned["truth_normal_force"], Run.normal_force)
    np.testing.assert_array_equal(run.aligned["kiss_hat"], Est.kiss_hat)
    np.testing.assert_array_equal(run.aligned["truth_kiss"], Run.kiss_point)


def test_stamped_decoder_on_every_short_or_odd_payload():
    """Every prefix of a WrenchStamped and a PointStamped payload, with frame ids of
    each length 0-17 and a non-UTF-8 and a non-ASCII UTF-8 one: the columnar decoder
    decodes exactly what :func:`cdr.decode_wrench_stamped` / :func:`cdr.decode_point_stamped`
    decode, to the same values."""
    payloads = []
    for count, enc in ((6, lambda s, f: cdr.encode_wrench_stamped(s, f, (1, 2, 3), (4, 5, 6))),
                       (3, lambda s, f: cdr.encode_point_stamped(s, f, (7, 8, 9)))):
        for frame in [*("f" * k for k in range(18)), "é", "ü" * 5]:
            full = enc(-5 * 10**9 + 7, frame)
            for cut in range(len(full) + 9):
                data = (full + bytes(range(8)))[:cut]
                payloads.append((count, data))
            bad = bytearray(full)
            if len(frame) > 1:
                bad[17] = 0xFF  # not UTF-8
            payloads.append((count, bytes(bad)))
            payloads.append((count, b"\x01\x00" + full[2:]))  # big-endian encapsulation
    for count in (6, 3):
        group = [d for c, d in payloads if c == count]
        fields = list(range(count))
        stamp = np.zeros(len(group), np.int64)
        values = np.zeros((len(group), count))
        ok = np.zeros(len(group), bool)
        for length in {len(d) for d in group}:
            rows = [i for i, d in enumerate(group) if len(d) == length]
            matrix = np.frombuffer(b"".join(group[i] for i in rows), np.uint8).reshape(
                len(rows), length)
            stamp[rows], values[rows], ok[rows] = cdr.decode_stamped_columns(
                matrix, count, fields)
        decoded = 0
        for i, data in enumerate(group):
            one = cdr.decode_wrench_stamped if count == 6 else cdr.decode_point_stamped
            try:
                msg = one(data)
            except cdr.CdrError:
                assert not ok[i], data
                continue
            want_stamp = msg.stamp_ns
            want = (*msg.force, *msg.torque) if count == 6 else msg.point
            decoded += 1
            assert ok[i], data
            assert stamp[i] == want_stamp
            np.testing.assert_array_equal(values[i], want)
        assert 0 < decoded < len(group)


@pytest.mark.parametrize("bad", ["out_of_range", "another_channel"])
def test_unsound_message_index_falls_back_to_the_records(tmp_path, bad):
    """A chunk whose message index for a WrenchStamped channel points out of the chunk or
    at another channel's message is read record by record: every message still comes
    once, as the exact decoders read them."""
    bag = record_like_bag(tmp_path / "rec.mcap", "none", indexed=True, n=600, seed=9)
    with bag.open("rb") as f:
        summary = make_reader(f).get_summary()
    wrench_cids = {c for c, ch in summary.channels.items() if ch.topic in WRENCHES}
    victim = summary.chunk_indexes[3]
    cid = next(c for c in victim.message_index_offsets if c in wrench_cids)
    at = victim.message_index_offsets[cid] + 9 + 2 + 4 + 16 * 2 + 8  # 3rd entry's offset
    other = next(c for c in victim.message_index_offsets if c != cid)
    other_at = victim.message_index_offsets[other] + 9 + 2 + 4 + 8  # its 1st entry's offset
    data = bytearray(bag.read_bytes())
    data[at : at + 8] = (struct.pack("<Q", 10**9) if bad == "out_of_range"
                         else data[other_at : other_at + 8])
    bag.write_bytes(bytes(data))
    reader = BagReader(bag)
    n = assert_columns_equal(reader, exact_reference(reader))
    assert n == sum(len(v) for v in rosbags_reference(bag).values())
    assert any("message index" in w and "nothing skipped" in w for w in reader.warnings)
