"""BagWriter/BagReader against independent readers and writers (rosbags, mcap-ros2)."""

from __future__ import annotations

import errno
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from mcap.reader import make_reader
from mcap_ros2.reader import read_ros2_messages
from rosbags.rosbag2 import Reader as RosbagsReader
from rosbags.typesys import Stores, get_typestore

from seca_ros.io import cdr
from seca_ros.io.bag import BagError, BagReader, BagWriter, DiskFullError, reindex
from seca_ros.io.msgdefs import full_definition

T0 = 1_700_000_000_000_000_000
MS = 1_000_000
JS = "sensor_msgs/msg/JointState"
WS = "geometry_msgs/msg/WrenchStamped"
TYPESTORE = get_typestore(Stores.ROS2_JAZZY)


def _write_demo_bag(path: Path, n: int = 3000, **kw) -> None:
    """n samples at 1 kHz on two topics; position = k * 1e-3, torque.z = -k."""
    with BagWriter(path, **kw) as w:
        w.add_topic("/seca/motor/state", JS)
        w.add_topic("/seca/truth/clutch", WS)
        for k in range(n):
            t = T0 + k * MS
            js = cdr.encode_joint_state(t, "seca_motor", ["seca_motor"], [k * 1e-3], [1.0], [0.5])
            w.write(w.topics["/seca/motor/state"], t + 20_000, js, t)
            ws = cdr.encode_wrench_stamped(t, "seca_clutch", (0, 0, 2.0 * k), (0, 0, -k))
            w.write(w.topics["/seca/truth/clutch"], t + 30_000, ws, t)


def _rosbags_counts(path: Path) -> dict[str, list]:
    out: dict[str, list] = {}
    with RosbagsReader(path) as reader:
        for con, _t, raw in reader.messages():
            out.setdefault(con.topic, []).append(TYPESTORE.deserialize_cdr(raw, con.msgtype))
    return out


@pytest.mark.parametrize("compression", ["zstd", "lz4", "none"])
def test_written_bag_is_read_by_rosbags_mcap_ros2_and_us(tmp_path, compression):
    bag = tmp_path / "bag"
    _write_demo_bag(bag, 3000, compression=compression, chunk_size=32 * 1024)
    files = sorted(p.name for p in bag.glob("*.mcap"))
    assert files == ["bag_0.mcap"]

    by_topic = _rosbags_counts(bag)
    assert len(by_topic["/seca/motor/state"]) == 3000
    assert len(by_topic["/seca/truth/clutch"]) == 3000
    assert by_topic["/seca/motor/state"][1234].position[0] == pytest.approx(1.234)
    assert by_topic["/seca/truth/clutch"][77].wrench.torque.z == -77.0
    assert by_topic["/seca/motor/state"][5].header.frame_id == "seca_motor"

    decoded = list(read_ros2_messages(str(bag / "bag_0.mcap")))
    assert len(decoded) == 6000
    states = [m for m in decoded if m.channel.topic == "/seca/motor/state"]
    assert states[2999].ros_msg.position[0] == pytest.approx(2.999)
    assert states[0].log_time_ns == T0 + 20_000 and states[0].publish_time_ns == T0
    assert decoded[0].schema.encoding == "ros2msg"
    assert decoded[0].schema.data.decode() == full_definition(JS)
    assert decoded[0].channel.message_encoding == "cdr"
    assert "offered_qos_profiles" in decoded[0].channel.metadata

    reader = BagReader(bag)
    assert reader.warnings == []
    assert {k: (v.msgtype, v.count) for k, v in reader.topics.items()} == {
        "/seca/motor/state": (JS, 3000),
        "/seca/truth/clutch": (WS, 3000),
    }
    msgs = list(reader.messages())
    times = [m.log_time_ns for m in msgs]
    assert len(msgs) == 6000 and times == sorted(times)
    assert msgs[0].data == cdr.encode_joint_state(
        T0, "seca_motor", ["seca_motor"], [0.0], [1.0], [0.5]
    )
    batch, log_t = reader.joint_states("/seca/motor/state")
    assert batch.valid.all() and len(batch) == 3000
    np.testing.assert_allclose(batch.position, np.arange(3000) * 1e-3)
    np.testing.assert_array_equal(batch.stamp_ns, T0 + np.arange(3000) * MS)
    np.testing.assert_array_equal(log_t, T0 + np.arange(3000) * MS + 20_000)


def test_reader_yields_what_the_writer_takes(tmp_path):
    """One Connection and one argument order both ways, as rosbags: a bag copied message
    by message with ``write(connection, *rest)`` of what ``messages()`` yields is the same
    bag for rosbags (every message, log time and publish time, in order)."""
    _write_demo_bag(tmp_path / "a", 500)
    src = BagReader(tmp_path / "a")
    with BagWriter(tmp_path / "b") as w:
        conns = {c.topic: w.add_topic(c.topic, c.msgtype, c.qos, c.type_description_hash)
                 for c in src.topics.values()}
        assert w.add_topic("/seca/motor/state", JS) is conns["/seca/motor/state"]
        for m in src.messages():
            w.write(conns[m.connection.topic], *m[1:])
    got = list(BagReader(tmp_path / "b").messages())
    want = list(src.messages())
    assert len(got) == len(want) == 1000
    assert [(m.connection.topic, *m[1:]) for m in got] == [
        (m.connection.topic, *m[1:]) for m in want]
    assert {m.publish_time_ns - m.log_time_ns for m in got} == {-20_000, -30_000}
    with RosbagsReader(tmp_path / "b") as rb:
        theirs = [(c.topic, t, bytes(raw)) for c, t, raw in rb.messages()]
    assert theirs == [(m.connection.topic, m.log_time_ns, m.data) for m in want]


def test_messages_merge_overlapping_chunks_with_ties_in_file_order(tmp_path):
    """Chunks that overlap in log time (and share log times) come out stably sorted."""
    chunks = [[10, 20, 30], [20, 25], [25, 40], [40, 41], [50, 60], [70]]
    with BagWriter(tmp_path / "b") as w:
        c = w.add_topic("/t", "std_msgs/msg/Float64")
        k = 0
        for times in chunks:
            for t in times:
                w.write(c, T0 + t, cdr.encode_float64(k))
                k += 1
            w.flush()  # one chunk each
    got = [(m.log_time_ns - T0, cdr.decode_float64(m.data))
           for m in BagReader(tmp_path / "b").messages()]
    flat = [(t, float(i)) for i, t in enumerate(t for times in chunks for t in times)]
    assert got == sorted(flat, key=lambda m: m[0])


def test_record_walk_equals_mcap_stream_reader(tmp_path):
    """records.walk over a written file finds the records mcap's StreamReader reads, and
    message_records the messages mcap's reader yields, in order."""
    from mcap.records import Chunk
    from mcap.stream_reader import StreamReader, breakup_chunk

    from seca_ros.io.bag import records
    from seca_ros.io.bag.scan import decompress

    _write_demo_bag(tmp_path / "a", 3000, chunk_size=20_000)
    path = next((tmp_path / "a").glob("*.mcap"))
    data = path.read_bytes()
    ours = list(records.walk(data, len(records.MCAP_MAGIC), len(data) - len(records.MCAP_MAGIC)))
    theirs = list(StreamReader(str(path), emit_chunks=True).records)
    assert [op for op, _s, _e in ours] == [_opcode(r) for r in theirs]
    chunks = [r for r in theirs if isinstance(r, Chunk)]
    assert len(chunks) > 5
    mine = []
    for op, start, end in ours:
        if op == records.OP_CHUNK:
            c = records.parse_chunk(data[start + records.REC_LEN : end])
            mine += [(cid, seq, log_t, pub_t, d) for log_t, cid, seq, pub_t, d
                     in records.message_records(decompress(c.compression, c.data,
                                                           c.uncompressed_size))]
    ref = [(m.channel_id, m.sequence, m.log_time, m.publish_time, m.data)
           for c in chunks for m in breakup_chunk(c) if type(m).__name__ == "Message"]
    assert len(mine) == 6000 and mine == ref


def _opcode(record) -> int:
    from mcap.opcode import Opcode

    name = {"DataEnd": "DATA_END", "MessageIndex": "MESSAGE_INDEX", "ChunkIndex":
            "CHUNK_INDEX", "SummaryOffset": "SUMMARY_OFFSET", "MetadataIndex":
            "METADATA_INDEX", "AttachmentIndex": "ATTACHMENT_INDEX"}.get(
        type(record).__name__, type(record).__name__.upper())
    return int(Opcode[name])


def test_metadata_yaml_has_jazzy_layout(tmp_path):
    bag = tmp_path / "bag"
    _write_demo_bag(bag, 500)
    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["version"] == 9
    assert info["storage_identifier"] == "mcap"
    assert info["relative_file_paths"] == ["bag_0.mcap"]
    assert info["message_count"] == 1000
    assert info["starting_time"]["nanoseconds_since_epoch"] == T0 + 20_000
    assert info["duration"]["nanoseconds"] == 499 * MS + 10_000
    assert info["files"] == [
        {
            "path": "bag_0.mcap",
            "starting_time": {"nanoseconds_since_epoch": T0 + 20_000},
            "duration": {"nanoseconds": 499 * MS + 10_000},
            "message_count": 1000,
        }
    ]
    topic = info["topics_with_message_count"][0]
    assert topic["message_count"] == 500
    meta = topic["topic_metadata"]
    assert (meta["name"], meta["type"], meta["serialization_format"]) == (
        "/seca/motor/state",
        JS,
        "cdr",
    )
    qos = meta["offered_qos_profiles"]  # version 9: a YAML sequence, not a string
    assert qos[0]["reliability"] == "reliable" and qos[0]["history"] == "keep_last"
    assert set(info) >= {"compression_format", "compression_mode", "custom_data", "ros_distro"}


def test_split_by_duration_and_size(tmp_path):
    bag = tmp_path / "split"
    _write_demo_bag(bag, 3000, split_duration_s=1.0, chunk_size=16 * 1024)
    files = sorted(bag.glob("*.mcap"))
    assert [p.name for p in files] == ["split_0.mcap", "split_1.mcap", "split_2.mcap"]
    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert [f["message_count"] for f in info["files"]] == [2000, 2000, 2000]
    by_topic = _rosbags_counts(bag)
    assert len(by_topic["/seca/motor/state"]) == 3000
    assert [m.position[0] for m in by_topic["/seca/motor/state"][998:1002]] == pytest.approx(
        [0.998, 0.999, 1.0, 1.001]
    )
    batch, _ = BagReader(bag).joint_states()
    np.testing.assert_allclose(batch.position, np.arange(3000) * 1e-3)
    for p in files:  # each file is a complete MCAP of its own
        assert len(list(read_ros2_messages(str(p)))) == 2000

    sized = tmp_path / "sized"
    _write_demo_bag(sized, 3000, split_size_bytes=40_000, chunk_size=8 * 1024, compression="none")
    n_files = len(list(sized.glob("*.mcap")))
    assert n_files >= 4
    reader = BagReader(sized)
    assert reader.message_count == 6000 and len(reader.paths) == n_files
    assert sum(1 for _ in reader.messages(["/seca/truth/clutch"])) == 3000


def test_independent_writers_are_read(tmp_path):
    # mcap-ros2-support's writer: a single .mcap
    from mcap_ros2.writer import Writer as McapRos2Writer
    from rosbags.rosbag2 import Writer as RosbagsWriter

    single = tmp_path / "other.mcap"
    with open(single, "wb") as f:
        w = McapRos2Writer(f)
        schema = w.register_msgdef(WS, full_definition(WS))
        for k in range(200):
            msg = {
                "header": {"stamp": {"sec": 1, "nanosec": k}, "frame_id": "seca_clutch"},
                "wrench": {
                    "force": {"x": 0.0, "y": 0.0, "z": 1.0},
                    "torque": {"x": 0.0, "y": 0.0, "z": float(k)},
                },
            }
            w.write_message("/seca/truth/clutch", schema, msg, log_time=T0 + k * MS)
        w.finish()
    reader = BagReader(single)
    assert reader.topics["/seca/truth/clutch"].count == 200
    got = [cdr.decode_wrench_stamped(m.data) for m in reader.messages()]
    assert [g.torque[2] for g in got] == [float(k) for k in range(200)]
    assert got[3].stamp_ns == NS_1 + 3

    # rosbags' rosbag2 writer (version 9, mcap storage)
    from rosbags.rosbag2 import StoragePlugin

    bag = tmp_path / "rosbags_bag"
    JointState = TYPESTORE.types[JS]
    Header = TYPESTORE.types["std_msgs/msg/Header"]
    Time = TYPESTORE.types["builtin_interfaces/msg/Time"]
    with RosbagsWriter(bag, version=9, storage_plugin=StoragePlugin.MCAP) as w:
        conn = w.add_connection("/seca/motor/state", JS, typestore=TYPESTORE)
        for k in range(300):
            msg = JointState(
                header=Header(stamp=Time(sec=2, nanosec=k * MS), frame_id="seca_motor"),
                name=["seca_motor"],
                position=np.array([k * 0.01]),
                velocity=np.array([1.0]),
                effort=np.array([-1.0]),
            )
            w.write(conn, T0 + k * MS, TYPESTORE.serialize_cdr(msg, JS))
    reader = BagReader(bag)
    assert reader.topics["/seca/motor/state"].count == 300
    batch, log_t = reader.joint_states()
    assert batch.valid.all()
    np.testing.assert_allclose(batch.position, np.arange(300) * 0.01)
    np.testing.assert_array_equal(batch.stamp_ns, 2 * 10**9 + np.arange(300) * MS)
    np.testing.assert_array_equal(log_t, T0 + np.arange(300) * MS)


NS_1 = 1_000_000_000


def test_truncated_file_yields_valid_chunks_and_reindex_repairs(tmp_path):
    bag = tmp_path / "cut"
    _write_demo_bag(bag, 5000, chunk_size=16 * 1024)
    mcap = bag / "cut_0.mcap"
    data = mcap.read_bytes()
    mcap.write_bytes(data[: int(len(data) * 0.6)])  # drop the summary and the tail chunks
    (bag / "metadata.yaml").unlink()

    reader = BagReader(bag)
    assert reader.complete is False
    assert any("bytes skipped at offset" in w for w in reader.warnings)
    assert any("no summary" in w for w in reader.warnings)
    batch, _ = reader.joint_states()
    n = len(batch)
    assert 2800 < n < 5000  # the first 60 % survives, the cut chunk's decodable prefix too
    np.testing.assert_allclose(batch.position, np.arange(n) * 1e-3)  # a gap-free prefix
    assert sum(1 for _ in reader.messages()) == reader.message_count

    with pytest.raises(Exception):  # noqa: B017 - rosbags refuses a file without summary
        RosbagsReader(bag).open()

    result = reindex(bag)
    assert result.rewritten == ["cut_0.mcap"] and result.lost_bytes > 0
    by_topic = _rosbags_counts(bag)
    assert len(by_topic["/seca/motor/state"]) == n
    info = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert info["message_count"] == result.messages == reader.message_count
    assert BagReader(bag).warnings == []


def test_corrupt_chunk_in_the_middle_is_skipped(tmp_path):
    bag = tmp_path / "flip"
    _write_demo_bag(bag, 4000, chunk_size=16 * 1024)
    mcap = bag / "flip_0.mcap"
    with open(mcap, "rb") as f:
        chunks = make_reader(f).get_summary().chunk_indexes
    assert len(chunks) > 10
    victim = chunks[len(chunks) // 3]
    data = bytearray(mcap.read_bytes())
    mid = victim.chunk_start_offset + victim.chunk_length // 2
    data[mid : mid + 64] = b"\xa5" * 64  # inside the compressed records
    mcap.write_bytes(bytes(data))
    reader = BagReader(bag)
    batch, _ = reader.joint_states()
    assert any("chunk at offset" in w and "skipped" in w for w in reader.warnings)
    assert 2500 < len(batch) < 4000
    assert batch.position[-1] == pytest.approx(3.999)  # chunks after the damage are read


def test_disk_full_gives_one_line_error_and_keeps_written_chunks(tmp_path):
    limit = 150_000

    class TinyDisk:
        def __init__(self, path: Path) -> None:
            self.f = open(path, "xb", buffering=0)
            self.left = limit

        def write(self, data) -> int:
            if self.left <= 0:
                raise OSError(errno.ENOSPC, "No space left on device")
            n = min(len(data), self.left)
            self.f.write(bytes(data[:n]))
            self.left -= n
            return n

        def close(self) -> None:
            self.f.close()

    bag = tmp_path / "full"
    w = BagWriter(bag, chunk_size=16 * 1024, compression="none", opener=TinyDisk)
    w.add_topic("/seca/motor/state", JS)
    with pytest.raises(DiskFullError) as err:
        for k in range(100_000):
            t = T0 + k * MS
            w.write(w.topics["/seca/motor/state"], t,
                    cdr.encode_joint_state(t, "m", ["m"], [k], [0], [0]))
    msg = str(err.value)
    assert "\n" not in msg and "disk full" in msg
    with pytest.raises(DiskFullError):
        w.write(w.topics["/seca/motor/state"], T0, b"\x00\x01\x00\x00")
    with pytest.raises(DiskFullError):
        w.close()
    batch, _ = BagReader(bag).joint_states()
    assert len(batch) > 1000
    np.testing.assert_array_equal(batch.position, np.arange(len(batch)))


def test_flush_period_makes_data_readable_before_close(tmp_path):
    bag = tmp_path / "live"
    w = BagWriter(bag, flush_period_s=0.1)
    w.add_topic("/seca/motor/state", JS)
    for k in range(50):
        t = T0 + k * MS
        w.write(w.topics["/seca/motor/state"], t,
                cdr.encode_joint_state(t, "m", ["m"], [k], [0], [0]))
    time.sleep(0.15)
    assert w.flush_if_due() is True
    assert BagReader(bag).topics["/seca/motor/state"].count == 50  # no summary yet, scanned
    w.close()
    assert BagReader(bag).complete


def test_clear_errors(tmp_path):
    with pytest.raises(BagError, match="does not exist"):
        BagReader(tmp_path / "missing")
    (tmp_path / "empty").mkdir()
    with pytest.raises(BagError, match="not a bag"):
        BagReader(tmp_path / "empty")
    text = tmp_path / "notes.txt"
    text.write_text("hello")
    with pytest.raises(BagError, match="not a bag"):
        BagReader(text)
    fake = tmp_path / "fake.mcap"
    fake.write_bytes(b"not an mcap file at all")
    with pytest.raises(BagError, match="not an MCAP file"):
        BagReader(fake)
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"\x89MCAP0\r\n" + b"\x07" * 100)
    with pytest.raises(BagError, match="no readable messages"):
        BagReader(junk)
    _write_demo_bag(tmp_path / "exists", 10)
    with pytest.raises(BagError, match="already exists"):
        BagWriter(tmp_path / "exists")
    with pytest.raises(BagError, match="compression"):
        BagWriter(tmp_path / "x", compression="gzip")
    w = BagWriter(tmp_path / "y")
    other = BagWriter(tmp_path / "z").add_topic("/nope", "std_msgs/msg/Float64")
    with pytest.raises(BagError, match="not added"):
        w.write(other, 0, b"")  # another bag's connection
    w.close()


def test_seca_reindex_command_errors(tmp_path):
    seca = [sys.executable, "-c", "import sys; from seca_ros.cli import main; sys.exit(main())"]
    proc = subprocess.run(
        [*seca, "reindex", str(tmp_path / "nothing")], capture_output=True, text=True, timeout=60
    )
    assert proc.returncode == 2
    assert proc.stderr.strip().count("\n") == 0 and "does not exist" in proc.stderr


@pytest.mark.parametrize(("folders", "expected"), [
    (["ros_kilted_rclpy-9.1.2.dist-info"], "kilted"),
    (["ROS_Kilted_rclpy-9.1.2.dist-info"], "kilted"),            # case-blind, as the names
    (["ros_kilted_rclpy-9.1.2-py3.11.egg-info"], "kilted"),
    (["ros_rclpy-7.1.6.dist-info", "rclpy-7.1.5-py3.11.egg-info"], None),   # not a distro's
])
def test_ros_distro_by_the_first_rclpy_wheel_on_the_path(tmp_path, monkeypatch, folders,
                                                          expected):
    """ROS_DISTRO unset: the first distribution on sys.path whose metadata Name is
    ros-<distro>-rclpy names the distribution (one earlier on the path wins over the
    venv's own wheel); a name that is not a distribution's rclpy is passed over."""
    import contextlib
    import sys

    from seca_ros.io.bag import metadata

    # The importlib_metadata backport (colcon imports it) adds its finder to sys.meta_path,
    # and its distributions raise on a folder without metadata, where the standard
    # library's give an empty one: with it loaded, as in the whole suite, both are met.
    with contextlib.suppress(ImportError):
        import importlib_metadata  # noqa: F401

    for name in folders:        # each with its metadata, as pip leaves it
        (tmp_path / name).mkdir()
        project = name.split("-", 1)[0].replace("_", "-")
        meta = "METADATA" if name.endswith(".dist-info") else "PKG-INFO"
        (tmp_path / name / meta).write_text(f"Metadata-Version: 2.1\nName: {project}\n")
    (tmp_path / "broken-1.0.dist-info").mkdir()          # one without: skipped, not fatal
    monkeypatch.delenv("ROS_DISTRO", raising=False)
    monkeypatch.setattr(sys, "path", [str(tmp_path), *sys.path])
    metadata.ros_distro.cache_clear()
    try:
        found = metadata.ros_distro()
        if expected is not None:
            assert found == expected
        else:     # the venv's own wheel
            from importlib import metadata as importlib_metadata

            names = set()
            for d in importlib_metadata.distributions():
                with contextlib.suppress(OSError):     # the folder without metadata
                    names.add((d.metadata["Name"] or "").lower())
            assert f"ros-{found}-rclpy" in names
        monkeypatch.setattr(sys, "path", [str(tmp_path)])          # nothing but the folders
        metadata.ros_distro.cache_clear()
        if expected is None:      # no rclpy wheel at all: what rosbag2 stores then
            assert metadata.ros_distro() == ""
    finally:
        metadata.ros_distro.cache_clear()
