"""Our bags as rosbag2 Jazzy reads them, checked with a decoder written from its sources.

The decoder (``rosbag2_jazzy.py`` beside this file) re-implements, from ros2/rosbag2
branch ``jazzy``: ``rosbag2_storage/include/rosbag2_storage/yaml.hpp``
(``convert<BagMetadata>``, ``convert<TopicMetadata>``, ``convert<FileInformation>``),
``rosbag2_storage/include/rosbag2_storage/qos.hpp`` (``decode_for_version``),
``rosbag2_storage/src/rosbag2_storage/qos.cpp`` (``convert<rclcpp::QoS>``,
``to_rclcpp_qos_vector``), ``rosbag2_storage/src/rosbag2_storage/metadata_io.cpp``
(``read_metadata``) and ``rosbag2_storage_mcap/src/mcap_storage.cpp``
(``read_metadata``, ``update_metadata``). It is first checked against bags rosbag2
itself wrote (``data/rosbag2_jazzy``, copied from that branch), then run on our
bags: ``seca simulate``'s (``session.write_run_bag``), ``seca can-decode``'s and a
reindexed one. Type hashes are compared with rosbags' own RIHS01 computation.
"""

from __future__ import annotations

import contextlib
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import rosbag2_jazzy as jazzy
import yaml
from rosbags.typesys import Stores, get_typestore

from seca_ros.io import cdr
from seca_ros.io.bag import BagReader, BagWriter, parse_qos, qos_profile_yaml, reindex
from seca_ros.io.session import write_run_bag

HERE = Path(__file__).resolve().parent
SAMPLES = HERE / "data" / "rosbag2_jazzy"
TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
SECA = [sys.executable, "-c", "import sys; from seca_ros.cli import main; sys.exit(main())"]
T0 = 1_700_000_000_000_000_000
MS = 1_000_000


def _expected_distro() -> str:
    """The distribution of this venv, found independently of the writer (which goes by
    the wheel's folder name): the environment, else the ``Name`` in the metadata of the
    installed ros-<distro>-rclpy distribution, as importlib reads it."""
    if os.environ.get("ROS_DISTRO"):
        return os.environ["ROS_DISTRO"]
    from importlib import metadata

    names = set()
    for d in metadata.distributions():
        with contextlib.suppress(OSError):        # a folder without metadata
            names.add((d.metadata["Name"] or "").lower().replace("_", "-"))
    distros = sorted(n.split("-")[1] for n in names
                     if re.fullmatch(r"ros-[a-z]+-rclpy", n))
    assert len(distros) == 1, f"not one ros-<distro>-rclpy installed: {distros}"
    return distros[0]


def check_bag(bag: Path, mcap_files: int | None = None) -> jazzy.BagMetadata:
    """Everything ``ros2 bag info``/``play`` on Jazzy decodes, for one of our bags."""
    meta = jazzy.read_metadata_yaml((bag / "metadata.yaml").read_bytes())
    assert meta.version == 9
    assert meta.storage_identifier == "mcap"
    assert meta.ros_distro == _expected_distro()
    assert meta.relative_file_paths == [f.path for f in meta.files]
    if mcap_files is not None:
        assert len(meta.files) == mcap_files
    assert sorted(meta.relative_file_paths) == sorted(p.name for p in bag.glob("*.mcap"))
    assert meta.message_count == sum(f.message_count for f in meta.files)
    assert meta.message_count == sum(n for _t, n in meta.topics)
    assert meta.starting_time_ns == min(f.starting_time_ns for f in meta.files if f.message_count)
    for topic, _n in meta.topics:
        assert topic.serialization_format == "cdr"
        assert topic.type_description_hash == TYPESTORE.hash_rihs01(topic.type), topic.name
        assert topic.offered_qos_profiles, f"{topic.name}: no QoS profile"
        for q in topic.offered_qos_profiles:
            # history is "unknown" in a publisher's endpoint info (DDS does not share
            # it), and rosbag2 records it so; what playback uses must be known
            for policy in (q.reliability, q.durability, q.liveliness):
                assert policy != jazzy.UNKNOWN, topic.name
    total = 0
    for info in meta.files:
        record, channels = jazzy.read_mcap_metadata(bag / info.path)
        assert record is not None, f"{info.path}: no rosbag2 metadata record"
        assert record.version == 9 and record.ros_distro == meta.ros_distro
        by_name = {t.name: t for t, _ in meta.topics}
        for topic, count in channels:
            assert topic.type_description_hash == by_name[topic.name].type_description_hash
            assert topic.offered_qos_profiles == by_name[topic.name].offered_qos_profiles
            total += count
        assert sum(c for _t, c in channels) == info.message_count
    assert total == meta.message_count
    return meta


# ------------------------------------------------------------- the decoder itself


def test_decoder_reads_what_rosbag2_jazzy_wrote():
    """The re-implementation accepts rosbag2's own bags (versions 8 and 4)."""
    meta = jazzy.read_metadata_yaml(
        (SAMPLES / "bag_with_topics_and_service_events" / "metadata.yaml").read_bytes()
    )
    assert (meta.version, meta.message_count, meta.custom_data, meta.ros_distro) == (8, 10, {}, "")
    names = {t.name: (t, n) for t, n in meta.topics}
    event = names["/test_service1/_service_event"][0]
    assert event.offered_qos_profiles[0].durability == jazzy.DURABILITY["transient_local"]
    assert event.type_description_hash.startswith("RIHS01_")
    old = jazzy.read_metadata_yaml((SAMPLES / "talker" / "metadata.yaml").read_bytes())
    assert old.version == 4 and len(old.topics) == 3 and old.files == []
    _record, channels = jazzy.read_mcap_metadata(
        SAMPLES / "bag_with_topics_and_service_events" / "bag_with_topics_and_service_events.mcap"
    )
    assert {t.name for t, _ in channels} == set(names)


def test_decoder_refuses_what_rosbag2_jazzy_refuses():
    """Version 9 with QoS as a string (our 0.1 bags) is the conversion error
    ``ros2 bag info`` stopped with; so are a null string, a negative time, a
    missing key."""
    good = {
        "version": 9, "storage_identifier": "mcap", "duration": {"nanoseconds": 5},
        "starting_time": {"nanoseconds_since_epoch": 7}, "message_count": 0,
        "topics_with_message_count": [{"topic_metadata": {
            "name": "/a", "type": "std_msgs/msg/Float64", "serialization_format": "cdr",
            "offered_qos_profiles": yaml.safe_load(qos_profile_yaml()),
            "type_description_hash": ""}, "message_count": 0}],
        "compression_format": "", "compression_mode": "", "relative_file_paths": [],
        "files": [], "custom_data": None, "ros_distro": "jazzy",
    }  # fmt: skip

    def decode(info):
        return jazzy.read_metadata_yaml(yaml.safe_dump({"rosbag2_bagfile_information": info}))

    assert decode(good).topics[0][0].offered_qos_profiles[0].depth == 10
    as_string = yaml.safe_load(yaml.safe_dump(good))
    as_string["topics_with_message_count"][0]["topic_metadata"]["offered_qos_profiles"] = (
        qos_profile_yaml()
    )
    with pytest.raises(jazzy.BadConversion, match="offered_qos_profiles"):
        decode(as_string)
    for key, value in (("ros_distro", None), ("duration", {"nanoseconds": -1}),
                       ("custom_data", [1]), ("files", {})):  # fmt: skip
        bad = dict(good, **{key: value})
        with pytest.raises(jazzy.BadConversion):
            decode(bad)
    missing = {k: v for k, v in good.items() if k != "custom_data"}
    with pytest.raises(jazzy.BadConversion, match="custom_data"):
        decode(missing)


# ------------------------------------------------------------- our bags


def _run(n: int = 400):
    k = np.arange(n)
    return SimpleNamespace(
        theta_m=k * 1e-3, omega_m=np.ones(n), u_volts=np.full(n, 0.5), tau_load=-k * 1.0,
        clutch_torque=k * 2.0, normal_force=k * 3.0,
    )  # fmt: skip


def test_simulate_bag_is_what_rosbag2_jazzy_reads(tmp_path):
    bag = tmp_path / "sim"
    n = write_run_bag(bag, T0 + np.arange(400) * MS, _run(400))
    meta = check_bag(bag, mcap_files=1)
    assert meta.message_count == n == 1200
    assert {t.name for t, _ in meta.topics} == {
        "/seca/motor/state", "/seca/truth/load_torque", "/seca/truth/clutch"}  # fmt: skip


def test_can_decode_bag_is_what_rosbag2_jazzy_reads(tmp_path):
    from test_can_logs import write_candump

    log = tmp_path / "drive.log"
    write_candump(log)
    out = tmp_path / "can_bag"
    proc = subprocess.run([*SECA, "can-decode", str(log), "--out", str(out)],
                          capture_output=True, text=True, timeout=120)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    meta = check_bag(out, mcap_files=1)
    assert {t.name for t, _ in meta.topics} == {"/seca/motor/state", "/diagnostics"}


def test_split_reindexed_bag_is_what_rosbag2_jazzy_reads(tmp_path):
    """A split bag whose writer died (no summary in the last file, metadata.yaml
    listing only the closed files), after ``reindex``."""
    bag = tmp_path / "split"
    w = BagWriter(bag, split_size_bytes=20_000, chunk_size=4096, flush_period_s=1e-6)
    w.add_topic("/seca/motor/state", "sensor_msgs/msg/JointState")
    w.add_topic("/seca/fused/kiss_point", "geometry_msgs/msg/PointStamped",
                qos_profile_yaml(durability="transient_local", depth=1))  # fmt: skip
    w.write(w.topics["/seca/fused/kiss_point"], T0,
            cdr.encode_point_stamped(T0, "seca_clutch", (1.5e-3, 0, 0)))
    for k in range(3000):
        t = T0 + k * MS
        w.write(w.topics["/seca/motor/state"], t,
                cdr.encode_joint_state(t, "seca_motor", ["seca_motor"], [k * 1e-3], [1.0], [0.5]))
    w.flush()
    files = sorted(bag.glob("*.mcap"), key=lambda p: int(p.stem.rsplit("_", 1)[1]))
    assert len(files) > 3
    # the writer "dies": its open file never gets a summary; metadata.yaml is the last split's
    w._file.stream.close()
    w._file = None
    listed = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert len(listed["relative_file_paths"]) == len(files) - 1
    result = reindex(bag)
    assert result.rewritten == [files[-1].name]
    meta = check_bag(bag, mcap_files=len(files))
    assert meta.message_count == 3001
    kiss = next(t for t, _ in meta.topics if t.name == "/seca/fused/kiss_point")
    assert kiss.offered_qos_profiles[0].durability == jazzy.DURABILITY["transient_local"]


def test_reader_accepts_rosbag2s_older_bags(tmp_path):
    """Version 8 (QoS a string of rmw enum integers) and 4: read, QoS understood."""
    for name, topic, durability in (
        ("bag_with_topics_and_service_events", "/test_service1/_service_event", "transient_local"),
        ("talker", "/rosout", "transient_local"),
    ):
        bag = tmp_path / name
        shutil.copytree(SAMPLES / name, bag)
        reader = BagReader(bag)
        assert reader.warnings == []
        meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
        assert reader.message_count == meta["message_count"]
        assert sum(1 for _ in reader.messages()) == meta["message_count"]
        profiles = reader.topics[topic].qos_profiles
        assert profiles and profiles[0]["durability"] == durability
        assert profiles[0]["reliability"] == "reliable"


def test_parse_qos_reads_every_form():
    v9 = qos_profile_yaml(durability="transient_local", reliability="best_effort")
    v8 = "- history: 1\n  depth: 5\n  reliability: 2\n  durability: 1\n  liveliness: 1"
    for text in (v9, v8, yaml.safe_load(v9)):
        (p,) = parse_qos(text)
        assert (p["reliability"], p["durability"]) == ("best_effort", "transient_local")
    assert parse_qos("") == [] and parse_qos("[]") == [] and parse_qos(": :") == []
