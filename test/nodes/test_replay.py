"""Replay timing measured by an independent subscriber process over DDS (localhost)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from test_recorder import _wait_line  # noqa: E402

from seca_ros.io import cdr
from seca_ros.io.bag import BagWriter

pytestmark = pytest.mark.ros

HERE = Path(__file__).resolve().parent
ROSPROC = str(HERE / "rosproc.py")
REPLAY = [
    sys.executable,
    "-c",
    "import sys; from seca_ros.nodes.replay import main; sys.exit(main())",
]
T0 = 1_700_000_000_000_000_000
MS = 1_000_000


def _bag(path: Path, n: int) -> Path:
    """n motor states 1 ms apart (position = index) plus a truth topic to exclude."""
    with BagWriter(path) as w:
        w.add_topic("/seca/motor/state", "sensor_msgs/msg/JointState")
        w.add_topic("/seca/truth/clutch", "geometry_msgs/msg/WrenchStamped")
        for k in range(n):
            t = T0 + k * MS
            js = cdr.encode_joint_state(t, "seca_motor", ["seca_motor"], [float(k)], [0.0], [0.0])
            w.write(w.topics["/seca/motor/state"], t, js)
            w.write(w.topics["/seca/truth/clutch"], t + 1000,
                    cdr.encode_wrench_stamped(t, "seca_clutch"))
    return path


def _replay_and_receive(env, bag: Path, n: int, topic: str, out: Path, *params: str):
    sub = subprocess.Popen(
        [sys.executable, ROSPROC, "sub", "--topic", topic, "--count", str(n), "--out", str(out),
         "--timeout", "40", "--rt", "20"],
        env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
    )  # fmt: skip
    rep = None
    try:
        _wait_line(sub, "READY", 30)
        args = [*REPLAY, "--ros-args", "-p", f"bag:={bag}", "-p", "exclude:=['/seca/truth/clutch']"]
        for p in params:
            args += ["-p", p]
        rep = subprocess.Popen(
            args, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
        )
        assert rep.wait(timeout=60) == 0
        print(rep.stdout.read())  # the replay's own lateness count, shown on failure
        assert sub.wait(timeout=60) == 0
    finally:
        for p in (sub, rep):
            if p is not None:
                if p.poll() is None:
                    p.kill()
                p.wait(timeout=10)
                p.stdout.close()
    rows = np.loadtxt(out, ndmin=2)
    return rows[:, 0].astype(np.int64), rows[:, 1]


def replay_deviation(env, tmp_path: Path, n: int = 3000) -> np.ndarray:
    """|actual − scheduled| [s] of every message of an n-sample 1 kHz bag replayed with
    SCHED_FIFO (where permitted), measured by an independent subscriber; the constant
    DDS latency (the median) taken out. Also used by bench/bench_replay.py."""
    bag = _bag(tmp_path / "bag", n)
    # SCHED_FIFO (where permitted): on a loaded 2-core machine a normal process is
    # preempted for whole 3-10 ms time slices (measured), which no pacing can hide
    recv, pos = _replay_and_receive(
        env, bag, n, "/seca/motor/state", tmp_path / "rx.txt", "realtime_priority:=20"
    )
    assert len(pos) == n
    np.testing.assert_array_equal(pos, np.arange(n))  # all, in order
    scheduled = pos * 1e-3  # bag time of each message [s]
    actual = (recv - recv[0]) / 1e9
    dev = actual - scheduled
    return np.abs(dev - np.median(dev))


# The p99 ≤ 1 ms claim is a benchmark (bench/bench_replay.py: medians of several runs);
# a 2-core shared VM stalls now and then for 5-100 ms even for a SCHED_FIFO process.
# The test pins what a pacing fault breaks in every run: the bag's timing is kept (the
# duration to 2 %, half the messages within 0.5 ms of their schedule), none lost.
@pytest.mark.flaky(reruns=1)
def test_replay_keeps_the_bag_timing_at_1khz(tmp_path, ros_env):
    n = 3000
    dev = replay_deviation(ros_env, tmp_path, n)
    assert np.median(dev) <= 0.5e-3, f"median |actual - scheduled| = {np.median(dev) * 1e3} ms"
    # no burst: a replay that published as fast as it could would be off by up to 3 s
    assert np.percentile(dev, 90) <= 20e-3, f"p90 = {np.percentile(dev, 90) * 1e3:.2f} ms"


def test_rate_2_halves_wall_duration_and_namespace_moves(tmp_path, ros_env):
    n = 2000
    bag = _bag(tmp_path / "bag", n)
    recv, pos = _replay_and_receive(
        ros_env, bag, n, "/rig2/motor/state", tmp_path / "rx.txt",
        "rate:=2.0", "namespace_to:=/rig2",
    )  # fmt: skip
    assert len(pos) == n
    # the pace: the median time that a quarter of the messages takes, robust to one stall
    # of the 2-core machine (a CI run saw the receiver get the first 0.3 s in one burst:
    # first-to-last 0.71 s against 1.0); a replay that ignored the rate takes 1 ms a
    # message, one that published as fast as it could ~0
    lag = n // 4
    pace = float(np.median(recv[lag:] - recv[:-lag])) / 1e9 / lag
    assert pace == pytest.approx(1e-3 / 2, rel=0.05)


def test_missing_bag_is_a_one_line_error(tmp_path, ros_env):
    proc = subprocess.run(
        [*REPLAY, "--ros-args", "-p", f"bag:={tmp_path / 'nope'}"],
        env=ros_env, capture_output=True, text=True, timeout=60,
    )  # fmt: skip
    assert proc.returncode == 2
    assert "does not exist" in proc.stderr and proc.stderr.strip().count("\n") == 0, proc.stderr
