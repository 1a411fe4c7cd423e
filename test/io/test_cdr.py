"""The hand-written CDR codecs against rclpy's own serializer (rmw_fastrtps)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from builtin_interfaces.msg import Time
from geometry_msgs.msg import PointStamped, WrenchStamped
from rclpy.serialization import deserialize_message, serialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64

from seca_ros.io import cdr

NS = 1_000_000_000

JOINT_CASES = [
    # (stamp_ns, frame_id, names, position, velocity, effort)
    (0, "", [], [], [], []),
    (1_700_000_000_123_456_789, "seca_motor", ["seca_motor"], [1.5], [-2.25], [3.0]),
    (5 * NS + 7, "abc", ["a", "bc", "def", "ghij", "klmno"], [1, 2, 3, 4, 5], [], [0.5]),
    (-3 * NS + 1, "x", ["j1", "j2"], [], [1e-300, -1e300], []),
    (42, "αβγ", ["ü"], [math.pi], [math.e], [-0.0]),
    (123, "abcd", [], [1.0, 2.0, 3.0], [4.0], [5.0, 6.0]),
]


def _js_msg(stamp_ns, frame_id, names, position, velocity, effort) -> JointState:
    sec, nsec = divmod(stamp_ns, NS)
    m = JointState()
    m.header.stamp = Time(sec=sec, nanosec=nsec)
    m.header.frame_id = frame_id
    m.name = list(names)
    m.position = [float(v) for v in position]
    m.velocity = [float(v) for v in velocity]
    m.effort = [float(v) for v in effort]
    return m


class _Pad:
    """Independent XCDR1 walker that records which bytes are alignment padding
    (their value is unspecified: rmw_fastrtps leaves them uninitialised)."""

    def __init__(self) -> None:
        self.pos = 4
        self.pads: set[int] = set()

    def align(self, n: int) -> None:
        while (self.pos - 4) % n:
            self.pads.add(self.pos)
            self.pos += 1

    def prim(self, size: int, count: int = 1) -> None:
        if count:
            self.align(size)
        self.pos += size * count

    def string(self, s: str) -> None:
        self.prim(4)
        self.pos += len(s.encode()) + 1

    def seq_f64(self, n: int) -> None:
        self.prim(4)
        self.prim(8, n)


def _joint_pads(frame_id, names, position, velocity, effort) -> set[int]:
    w = _Pad()
    w.prim(4, 2)
    w.string(frame_id)
    w.prim(4)
    for n in names:
        w.string(n)
    for arr in (position, velocity, effort):
        w.seq_f64(len(arr))
    return w.pads


def _same_except(mine: bytes, theirs: bytes, pads: set[int]) -> list[int]:
    """Offsets where the bytes differ outside padding."""
    return [i for i in range(len(mine)) if i not in pads and mine[i] != theirs[i]]


@pytest.mark.parametrize("case", JOINT_CASES, ids=lambda c: f"names{len(c[2])}-{c[1]!r}")
def test_joint_state_matches_rclpy(case):
    mine = cdr.encode_joint_state(*case)
    theirs = bytes(serialize_message(_js_msg(*case)))
    pads = _joint_pads(*case[1:])
    # rmw sizes its buffer from an estimate: at most a few slack bytes past the end
    assert len(mine) <= len(theirs) <= len(mine) + 8
    assert _same_except(mine, theirs, pads) == []
    assert all(mine[i] == 0 for i in pads)
    # each side reads the other's bytes
    back = deserialize_message(mine, JointState)
    assert back == _js_msg(*case)
    got = cdr.decode_joint_state(theirs)
    stamp, frame, names, pos, vel, eff = case
    assert got.stamp_ns == stamp
    assert got.frame_id == frame
    assert got.names == tuple(names)
    assert got.position == tuple(float(v) for v in pos)
    assert got.velocity == tuple(float(v) for v in vel)
    assert got.effort == tuple(float(v) for v in eff)


@pytest.mark.parametrize("frame_id", ["", "a", "ab", "abc", "abcd", "seca_clutch", "abcdefgh"])
def test_wrench_stamped_matches_rclpy(frame_id):
    stamp = 1_234 * NS + 987_654_321
    force, torque = (1.0, -2.0, 3.5), (0.125, 1e-9, -7.0)
    mine = cdr.encode_wrench_stamped(stamp, frame_id, force, torque)
    m = WrenchStamped()
    m.header.stamp = Time(sec=1234, nanosec=987_654_321)
    m.header.frame_id = frame_id
    m.wrench.force.x, m.wrench.force.y, m.wrench.force.z = force
    m.wrench.torque.x, m.wrench.torque.y, m.wrench.torque.z = torque
    theirs = bytes(serialize_message(m))
    w = _Pad()
    w.prim(4, 2)
    w.string(frame_id)
    w.prim(8, 6)
    assert len(mine) == len(theirs) == w.pos
    assert _same_except(mine, theirs, w.pads) == []
    assert deserialize_message(mine, WrenchStamped) == m
    got = cdr.decode_wrench_stamped(theirs)
    assert (got.stamp_ns, got.frame_id, got.force, got.torque) == (stamp, frame_id, force, torque)


@pytest.mark.parametrize("frame_id", ["", "a", "abc", "abcd", "seca_clutch", "abcdefgh", "αβ"])
def test_point_stamped_matches_rclpy(frame_id):
    stamp = 1_700_000_000 * NS + 5
    point = (0.0015, -2.5e-9, 1e300)
    mine = cdr.encode_point_stamped(stamp, frame_id, point)
    m = PointStamped()
    m.header.stamp = Time(sec=1_700_000_000, nanosec=5)
    m.header.frame_id = frame_id
    m.point.x, m.point.y, m.point.z = point
    theirs = bytes(serialize_message(m))
    w = _Pad()
    w.prim(4, 2)
    w.string(frame_id)
    w.prim(8, 3)
    assert len(mine) == len(theirs) == w.pos
    assert _same_except(mine, theirs, w.pads) == []
    assert deserialize_message(mine, PointStamped) == m
    got = cdr.decode_point_stamped(theirs)
    assert (got.stamp_ns, got.frame_id, got.point) == (stamp, frame_id, point)


def test_truncated_point_stamped_is_an_error():
    full = cdr.encode_point_stamped(1, "seca_clutch", (1.0, 2.0, 3.0))
    for cut in range(0, len(full)):
        with pytest.raises(cdr.CdrError):
            cdr.decode_point_stamped(full[:cut])
    with pytest.raises(cdr.CdrError):
        cdr.encode_point_stamped(2**31 * NS, "x")


def test_diagnostic_array_matches_rclpy():
    from dataclasses import dataclass

    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

    @dataclass
    class Status:
        level: int
        name: str
        message: str
        hardware_id: str
        values: tuple

    statuses = [Status(0, "recorder: bag", "ok", "seca", (("a", "1"), ("bc", ""))),
                Status(2, "x", "", "rig2", ()), Status(1, "αβ", "warn", "", (("k", "v" * 7),))]
    mine = cdr.encode_diagnostic_array(1_700_000_000 * NS + 3, statuses, "frame")
    ref = DiagnosticArray()
    ref.header.stamp = Time(sec=1_700_000_000, nanosec=3)
    ref.header.frame_id = "frame"
    for st in statuses:
        ref.status.append(DiagnosticStatus(
            level=bytes([st.level]), name=st.name, message=st.message,
            hardware_id=st.hardware_id,
            values=[KeyValue(key=k, value=v) for k, v in st.values]))  # fmt: skip
    theirs = bytes(serialize_message(ref))
    assert len(mine) == len(theirs)
    assert deserialize_message(mine, DiagnosticArray) == ref
    empty = cdr.encode_diagnostic_array(0, [])
    assert len(empty) == 4 + 8 + 4 + 1 + 3 + 4  # header, stamp, "" + pad, count
    assert deserialize_message(empty, DiagnosticArray) == DiagnosticArray()


@pytest.mark.parametrize("value", [0.0, -1.5, 1e308, float("inf")])
def test_float64_matches_rclpy(value):
    mine = cdr.encode_float64(value)
    assert mine == bytes(serialize_message(Float64(data=value)))
    assert cdr.decode_float64(mine) == value


@pytest.mark.parametrize("stamp", [0, 1, 1_700_000_000 * NS + 999_999_999, -NS + 5])
def test_clock_matches_rclpy(stamp):
    sec, nsec = divmod(stamp, NS)
    theirs = bytes(serialize_message(Clock(clock=Time(sec=sec, nanosec=nsec))))
    assert cdr.encode_clock(stamp) == theirs
    assert cdr.decode_clock(theirs) == stamp


@pytest.mark.parametrize(
    "data",
    [b"", b"\x00\x01", b"\x00\x00\x00\x00" + bytes(40), b"\x00\x01\x00\x00" + b"\xff" * 12],
)
def test_malformed_payloads_raise_cdr_error(data):
    with pytest.raises(cdr.CdrError):
        cdr.decode_joint_state(data)
    with pytest.raises(cdr.CdrError):
        cdr.decode_wrench_stamped(data[:20])


def test_truncated_joint_state_is_an_error():
    full = cdr.encode_joint_state(1, "seca_motor", ["seca_motor"], [1.0], [2.0], [3.0])
    for cut in range(4, len(full)):
        with pytest.raises(cdr.CdrError):
            cdr.decode_joint_state(full[:cut])


def test_batch_decoder_equals_exact_path_on_mixed_input():
    rng = np.random.default_rng(1)
    payloads = []
    for i in range(3000):
        p, v, e = rng.normal(size=3)
        payloads.append(
            cdr.encode_joint_state(i * 1_000_000, "seca_motor", ["seca_motor"], [p], [v], [e])
        )
    # other layouts mixed in: longer frame id, two joints, empty effort, garbage
    payloads[10] = cdr.encode_joint_state(7, "other_frame", ["seca_motor"], [1.0], [2.0], [3.0])
    payloads[11] = cdr.encode_joint_state(
        8, "seca_motor", ["a", "seca_motor"], [1, 9], [2, 8], [3, 7]
    )
    payloads[12] = cdr.encode_joint_state(9, "seca_motor", ["seca_motor"], [1.0], [2.0], [])
    payloads[13] = b"\x00\x01\x00\x00garbage"
    # same length as the common layout but different counts: must not take the fast path
    same_len = cdr.encode_joint_state(10, "seca_motor", ["seca_motor"], [1.0, 2.0], [], [3.0])
    payloads[14] = same_len + bytes(len(payloads[0]) - len(same_len))
    batch = cdr.decode_joint_states_batch(payloads)
    assert len(batch) == 3000
    for i in [0, 1, 10, 11, 12, 14, 2999]:
        js = cdr.decode_joint_state(payloads[i])
        assert batch.stamp_ns[i] == js.stamp_ns
        assert batch.position[i] == js.position[0]
    assert batch.valid.sum() == 3000 - 3  # garbage, missing effort, missing velocity
    assert not batch.valid[[12, 13, 14]].any()
    assert batch.position[11] == 1.0  # index 0
    by_name = cdr.decode_joint_states_batch(payloads, joint="seca_motor")
    assert by_name.position[11] == 9.0 and by_name.effort[11] == 7.0
    assert by_name.valid.sum() == 3000 - 3
    exact = np.array([cdr.decode_joint_state(p).position[0] for p in payloads[15:]])
    np.testing.assert_array_equal(batch.position[15:], exact)


def test_batch_decoder_reads_rclpy_bytes():
    msgs = [
        _js_msg(i * 1_000_000, "seca_motor", ["seca_motor"], [i * 0.5], [-i], [2 * i])
        for i in range(50)
    ]
    batch = cdr.decode_joint_states_batch([bytes(serialize_message(m)) for m in msgs])
    assert batch.valid.all()
    np.testing.assert_array_equal(batch.position, np.arange(50) * 0.5)
    np.testing.assert_array_equal(batch.effort, np.arange(50) * 2.0)
    np.testing.assert_array_equal(batch.stamp_ns, np.arange(50) * 1_000_000)


def test_one_layout_for_encoder_and_decoder_on_rclpy_bytes():
    """The layout description read back by the one Reader: a DiagnosticArray serialized
    by rclpy decodes field by field, and every cut of every message type raises
    CdrError (never a struct error or a wrong value)."""
    from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue

    from seca_ros.io.cdr import layout
    from seca_ros.io.cdr.decode import Reader

    ref = DiagnosticArray()
    ref.header.stamp = Time(sec=12, nanosec=34)
    ref.header.frame_id = "f"
    ref.status = [DiagnosticStatus(level=b"\x02", name="αβ", message="m", hardware_id="hw",
                                   values=[KeyValue(key="k", value="v"), KeyValue(key="x")]),
                  DiagnosticStatus(level=b"\x00", name="n")]
    theirs = bytes(serialize_message(ref))
    stamp, frame, statuses = Reader(theirs).fields(layout.DIAGNOSTIC_ARRAY)
    assert (stamp, frame) == (12 * NS + 34, "f")
    assert statuses == [[2, "αβ", "m", "hw", [["k", "v"], ["x", ""]]], [0, "n", "", "", []]]
    cases = [
        (layout.DIAGNOSTIC_ARRAY, theirs),
        (layout.JOINT_STATE, cdr.encode_joint_state(5, "ab", ["j", "k"], [1, 2], [3], [])),
        (layout.WRENCH_STAMPED, cdr.encode_wrench_stamped(5, "abc", (1, 2, 3), (4, 5, 6))),
        (layout.POINT_STAMPED, cdr.encode_point_stamped(5, "", (1, 2, 3))),
        (layout.CLOCK, cdr.encode_clock(5)),
        (layout.FLOAT64, cdr.encode_float64(2.5)),
    ]
    for lay, full in cases:
        Reader(full).fields(lay)
        for cut in range(len(full)):
            with pytest.raises(cdr.CdrError):
                Reader(full[:cut]).fields(lay)
