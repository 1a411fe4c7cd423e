"""The recorder killed (SIGKILL) beside a live plant_sim + observer, splitting on and
off, then ``seca reindex``: nothing any file still holds is lost, at most the last
``flush_period_s`` is missing, and the bag is what rosbag2 Jazzy reads. Latched
(transient-local) topics are recorded with that durability and re-latched by replay.

Counted by independent readers: ``mcap``'s stream reader over every file before
the repair, ``rosbags`` after it, and a subscriber process of its own for what the
plant sent.
"""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from mcap.reader import NonSeekingReader
from rosbags.rosbag2 import Reader as RosbagsReader
from test_recorder import RECORDER, _wait_line

from seca_ros.procs import stop_process

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "io"))
from test_bag_recovery import damaged_bags  # noqa: E402 - the bag fuzz lives with the io tests
from test_rosbag2_jazzy import check_bag  # noqa: E402 - and so does the decoder

pytestmark = pytest.mark.ros

HERE = Path(__file__).resolve().parent
ROSPROC = str(HERE / "rosproc.py")
SECA = [sys.executable, "-c", "import sys; from seca_ros.cli import main; sys.exit(main())"]
MOTOR = "/seca/motor/state"
FLUSH_S = 0.25
# margin on top of flush_period_s: the flush timer's period (0.125 s), the probe's and
# the recorder's receive times differing, and a loaded 2-core machine
SLACK_S = 0.35


def node(module: str, *ros_args: str) -> list[str]:
    return [sys.executable, "-m", f"seca_ros.nodes.{module}", "--ros-args", *ros_args]


def stream_messages(bag: Path) -> set[tuple[str, int, bytes]]:
    """(topic, log time, data) of every message ``mcap``'s stream reader returns from
    each file (in file order, up to the first byte it cannot read)."""
    out = set()
    for mcap in sorted(bag.glob("*.mcap")):
        with open(mcap, "rb") as f:
            try:
                for _s, ch, m in NonSeekingReader(f).iter_messages(log_time_order=False):
                    out.add((ch.topic, m.log_time, bytes(m.data)))
            except Exception:  # noqa: BLE001 - the cut tail of a killed file ends its stream
                pass
    return out


def rosbags_messages(bag: Path) -> list[tuple[str, int, bytes]]:
    with RosbagsReader(bag) as reader:
        return [(c.topic, t, bytes(raw)) for c, t, raw in reader.messages()]


@pytest.mark.parametrize("split", [True, False], ids=["split", "nosplit"])
def test_sigkill_beside_plant_and_observer_then_reindex_loses_nothing(tmp_path, ros_env, split):
    bag = tmp_path / "killed"
    probe_out = tmp_path / "probe.txt"
    params = [f"flush_period_s:={FLUSH_S}"] + (["split_size_bytes:=250000"] if split else [])
    logs = {n: open(tmp_path / f"{n}.log", "w") for n in ("observer", "plant")}  # noqa: SIM115
    procs: dict[str, subprocess.Popen] = {}
    try:
        procs["probe"] = subprocess.Popen(
            [sys.executable, ROSPROC, "sub", "--topic", MOTOR, "--count", "8000",
             "--out", str(probe_out), "--timeout", "45"],
            env=ros_env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
        )  # fmt: skip
        _wait_line(procs["probe"], "READY", 30)
        procs["rec"] = rec = subprocess.Popen(
            [*RECORDER, "--ros-args", "-p", f"output:={bag}", *sum((["-p", p] for p in params),
                                                                   [])],
            env=ros_env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
        )  # fmt: skip
        _wait_line(rec, "recording to", 30)
        procs["observer"] = subprocess.Popen(node("observer"), env=ros_env, stdout=logs["observer"],
                                             stderr=subprocess.STDOUT)  # fmt: skip
        procs["plant"] = subprocess.Popen(
            node("plant_sim", "-p", "scenario.duration:=8.0", "-p", "min_subscribers:=3",
                 "-p", "at_end:=exit"),
            env=ros_env, stdout=logs["plant"], stderr=subprocess.STDOUT,
        )  # fmt: skip
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and sum(
            p.stat().st_size for p in bag.glob("*.mcap")
        ) < 30_000:
            time.sleep(0.05)  # flushed chunks of 1 kHz data (diagnostics alone grow ~1 KB/s)
        time.sleep(3.0)
        while split and time.monotonic() < deadline and not (bag / "killed_1.mcap").exists():
            time.sleep(0.05)  # a split file open when the kill comes (data rates vary)
        if split:  # ... holding data metadata.yaml does not list (issue 8, item 1)
            newest = max(bag.glob("*.mcap"), key=lambda p: int(p.stem.rsplit("_", 1)[1]))
            while time.monotonic() < deadline and newest.stat().st_size < 30_000:
                time.sleep(0.05)
        rec.send_signal(signal.SIGKILL)
        kill_ns = time.time_ns()
        rec.wait(timeout=10)
        assert procs["plant"].wait(timeout=60) == 0, (tmp_path / "plant.log").read_text()
        assert procs["probe"].wait(timeout=60) == 0
    finally:
        for p in procs.values():
            stop_process(p, interrupt_wait_s=5)
        for f in logs.values():
            f.close()

    files = sorted(bag.glob("*.mcap"), key=lambda p: int(p.stem.rsplit("_", 1)[1]))
    meta_path = bag / "metadata.yaml"
    if split:
        assert len(files) >= 2, [f.name for f in files]
        listed = yaml.safe_load(meta_path.read_text())["rosbag2_bagfile_information"]
        assert files[-1].name not in listed["relative_file_paths"]  # the open file
    else:
        assert len(files) == 1 and not meta_path.exists()
    held = stream_messages(bag)  # what the files hold, by mcap's own reader

    proc = subprocess.run([*SECA, "reindex", str(bag)], capture_output=True, text=True,
                          timeout=120)  # fmt: skip
    assert proc.returncode == 0, proc.stderr
    assert "Traceback" not in proc.stderr
    after = rosbags_messages(bag)
    assert len(after) == len(set(after))  # no message twice
    assert held <= set(after), f"{len(held - set(after))} held messages lost by reindex"
    meta = check_bag(bag, mcap_files=len(files))  # what rosbag2 Jazzy decodes
    assert meta.message_count == len(after)

    # what the plant sent (the probe's copy) against what the bag has
    probe = np.loadtxt(probe_out, dtype=np.int64, usecols=(0, 2), ndmin=2)
    recv_ns, sent_stamps = probe[:, 0], probe[:, 1]
    from seca_ros.io.cdr import decode_joint_state

    in_bag = np.array(sorted(decode_joint_state(d).stamp_ns for t, _l, d in after if t == MOTOR))
    assert in_bag.size > 2000
    assert np.array_equal(in_bag, sent_stamps[: in_bag.size]), "a gap or reorder in the bag"
    before_kill = sent_stamps[recv_ns < kill_ns - int((FLUSH_S + SLACK_S) * 1e9)]
    missing = np.setdiff1d(before_kill, in_bag)
    assert missing.size == 0, f"{missing.size} messages sent before kill - flush lost"
    last_recv = recv_ns[sent_stamps == in_bag[-1]][0]
    print(f"split={split}: {in_bag.size} motor states kept, newest received by the probe "
          f"{(kill_ns - last_recv) / 1e9:.3f} s and stamped {(kill_ns - in_bag[-1]) / 1e9:.3f} s"
          f" before the kill; {len(files)} files; {len(held)} messages held, "
          f"{len(after)} in the repaired bag")


LATCHED_PUB = """
import sys, time, rclpy
from rclpy.qos import QoSProfile, DurabilityPolicy
from geometry_msgs.msg import PointStamped
rclpy.init()
node = rclpy.create_node("kiss_pub")
pub = node.create_publisher(PointStamped, "/seca/fused/kiss_point",
                            QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL))
msg = PointStamped()
msg.header.frame_id = "seca_clutch"
msg.header.stamp.sec = 1700000000
msg.point.x = 0.0015
pub.publish(msg)
print("PUBLISHED", flush=True)
time.sleep(float(sys.argv[1]))
"""

LATE_SUB = """
import sys, time, rclpy
from rclpy.qos import QoSProfile, DurabilityPolicy
from geometry_msgs.msg import PointStamped
rclpy.init()
node = rclpy.create_node("late_sub")
got = []
node.create_subscription(PointStamped, "/seca/fused/kiss_point", got.append,
                         QoSProfile(depth=1, durability=DurabilityPolicy.TRANSIENT_LOCAL))
deadline = time.monotonic() + float(sys.argv[1])
while not got and time.monotonic() < deadline:
    rclpy.spin_once(node, timeout_sec=0.05)
print("GOT", got[0].point.x if got else None, flush=True)
"""


def test_transient_local_topic_is_recorded_latched_and_replay_relatches(tmp_path, ros_env):
    """The value published before the recorder joined is recorded, with durability
    transient_local in the bag; replay offers it transient-local again, so a
    subscriber that joins after it was replayed still gets it."""
    bag = tmp_path / "latched"
    pub = subprocess.Popen([sys.executable, "-c", LATCHED_PUB, "30"], env=ros_env,
                           stdout=subprocess.PIPE, stderr=subprocess.STDOUT)  # fmt: skip
    rec = None
    try:
        _wait_line(pub, "PUBLISHED", 30)
        time.sleep(0.5)  # published and done before the recorder exists
        rec = subprocess.Popen([*RECORDER, "--ros-args", "-p", f"output:={bag}"], env=ros_env,
                               stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        _wait_line(rec, "recording to", 30)
        time.sleep(7.0)  # the bag spans ~7 s: the kiss point at its start, diagnostics after
        rec.send_signal(signal.SIGINT)
        assert rec.wait(timeout=20) == 0
    finally:
        for p in (rec, pub):
            if p is not None:
                stop_process(p, interrupt_wait_s=3)
    meta = check_bag(bag)
    kiss = next(t for t, _ in meta.topics if t.name == "/seca/fused/kiss_point")
    assert dict((t.name, n) for t, n in meta.topics)["/seca/fused/kiss_point"] == 1
    assert kiss.offered_qos_profiles[0].durability == 1  # RMW_QOS_POLICY_DURABILITY_TRANSIENT_LOCAL

    replay = subprocess.Popen(
        [sys.executable, "-m", "seca_ros.nodes.replay", "--ros-args", "-p", f"bag:={bag}",
         "-p", "wait_for_subscribers_s:=0.0"],
        env=ros_env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
    )  # fmt: skip
    try:
        _wait_line(replay, "replaying", 30)
        # the kiss point is the bag's first message: published once, at once; the
        # subscriber joins later, while the replay still plays the diagnostics
        late = subprocess.run([sys.executable, "-c", LATE_SUB, "4.0"], env=ros_env,
                              capture_output=True, text=True, timeout=60)  # fmt: skip
        assert replay.poll() is None, "replay ended before the subscriber asked"
    finally:
        stop_process(replay, interrupt_wait_s=3)
    assert "GOT 0.0015" in late.stdout, late.stdout + late.stderr


def test_replay_on_damaged_bags_plays_what_is_readable_or_says_why_not(tmp_path, ros_env):
    """Replay on a bag with ``rosbag2_bagfile_information: 5``, a foreign channel and
    a bad message index: plays every readable message (exit 0) with a warning; on a
    bag with nothing readable: exit 2 with one line."""
    bags = damaged_bags(tmp_path)
    for name in ("metadata_5", "foreign", "bad_index"):
        out = tmp_path / f"{name}.txt"
        n = 2000 if name == "foreign" else 4000
        sub = subprocess.Popen(
            [sys.executable, ROSPROC, "sub", "--topic", MOTOR, "--count", str(n),
             "--out", str(out), "--timeout", "40"],
            env=ros_env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
        )  # fmt: skip
        try:
            _wait_line(sub, "READY", 30)
            rep = subprocess.run(
                [sys.executable, "-m", "seca_ros.nodes.replay", "--ros-args", "-p",
                 f"bag:={bags[name]}", "-p", "rate:=4.0"],
                env=ros_env, capture_output=True, text=True, timeout=90,
            )  # fmt: skip
            assert sub.wait(timeout=60) == 0
        finally:
            stop_process(sub, interrupt_wait_s=3)
        assert rep.returncode == 0, (name, rep.stderr[-2000:])
        assert "Traceback" not in rep.stderr
        assert "WARN" in rep.stderr + rep.stdout, name
        assert f"replaying {n} messages on 1 topics" in rep.stderr + rep.stdout, name
        k = np.rint(np.loadtxt(out, usecols=(1,), ndmin=1) / 1e-3)
        # received in order; the first and last few may race DDS matching and the
        # publisher's exit (not the bag's doing: the count above is)
        assert k.size >= n - 40 and (np.diff(k) > 0).all() and k[-1] >= n - 20, name
    junk = tmp_path / "junk.mcap"
    junk.write_bytes(b"\x89MCAP0\r\n" + bytes(4000))
    rep = subprocess.run(
        [sys.executable, "-m", "seca_ros.nodes.replay", "--ros-args", "-p", f"bag:={junk}"],
        env=ros_env, capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert rep.returncode == 2 and "Traceback" not in rep.stderr
    assert rep.stderr.strip().count("\n") == 0 and "junk.mcap" in rep.stderr, rep.stderr


def test_recorder_output_that_cannot_be_created_is_one_line(tmp_path, ros_env):
    a_file = tmp_path / "file"
    a_file.write_text("x")
    for out in (a_file / "bag", "/proc/seca_no_such/bag"):
        proc = subprocess.run([*RECORDER, "--ros-args", "-p", f"output:={out}"], env=ros_env,
                              capture_output=True, text=True, timeout=60)  # fmt: skip
        assert proc.returncode == 2 and "Traceback" not in proc.stderr, proc.stderr
        assert proc.stderr.strip().count("\n") == 0 and "output" in proc.stderr, proc.stderr
