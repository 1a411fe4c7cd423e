"""The recorder as a real process, fed over DDS (localhost) by another real process."""

from __future__ import annotations

import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import NonSeekingReader
from mcap_ros2.decoder import DecoderFactory
from rosbags.rosbag2 import Reader as RosbagsReader
from rosbags.typesys import Stores, get_typestore

from seca_ros.io.bag import BagReader

pytestmark = pytest.mark.ros

HERE = Path(__file__).resolve().parent
ROSPROC = str(HERE / "rosproc.py")
TYPESTORE = get_typestore(Stores.ROS2_JAZZY)
RECORDER = [
    sys.executable,
    "-c",
    "import sys; from seca_ros.nodes.recorder import main; sys.exit(main())",
]


def _start_recorder(out: Path, env: dict[str, str], *params: str) -> subprocess.Popen:
    args = [*RECORDER, "--ros-args", "-p", f"output:={out}"]
    for p in params:
        args += ["-p", p]
    return subprocess.Popen(
        args, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
    )


def _wait_line(proc: subprocess.Popen, needle: str, timeout: float) -> str:
    """Read the process's output until a line contains ``needle`` (or fail at timeout).
    Reads raw bytes from the pipe, so a partial line can never block past the deadline."""
    import os
    import selectors

    fd = proc.stdout.fileno()
    sel = selectors.DefaultSelector()
    sel.register(fd, selectors.EVENT_READ)
    deadline = time.monotonic() + timeout
    buf = getattr(proc, "_pending", b"")
    seen = b""
    try:
        while True:
            while b"\n" in buf:
                line, buf = buf.split(b"\n", 1)
                seen += line + b"\n"
                if needle.encode() in line:
                    proc._pending = buf
                    return line.decode(errors="replace")
            left = deadline - time.monotonic()
            if left <= 0 or not sel.select(timeout=min(left, 0.2)) and proc.poll() is not None:
                break
            if sel.select(timeout=0):
                chunk = os.read(fd, 65536)
                if not chunk:
                    break
                buf += chunk
    finally:
        sel.close()
    raise AssertionError(f"no {needle!r} within {timeout} s; output: {seen.decode()[-2000:]}")


def _publisher(env: dict[str, str], count: int, rate: float = 1000.0) -> subprocess.Popen:
    return subprocess.Popen(
        [sys.executable, ROSPROC, "pub", "--count", str(count), "--rate", str(rate)],
        env=env,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
    )


def _end(*procs: subprocess.Popen) -> None:
    for p in procs:
        if p.poll() is None:
            p.kill()
        try:
            p.wait(timeout=10)
        except subprocess.TimeoutExpired:
            pass
        if p.stdout:
            p.stdout.close()


def _rosbags_positions(bag: Path) -> list[float]:
    out = []
    with RosbagsReader(bag) as reader:
        conns = [c for c in reader.connections if c.topic == "/seca/motor/state"]
        for con, _t, raw in reader.messages(connections=conns):
            out.append(TYPESTORE.deserialize_cdr(raw, con.msgtype).position[0])
    return out


def _mcap_positions(mcap: Path) -> list[float]:
    """What mcap's own stream reader decodes (in file order) before the cut end."""
    out = []
    with open(mcap, "rb") as f:
        reader = NonSeekingReader(f, decoder_factories=[DecoderFactory()])
        try:
            for _s, ch, _m, msg in reader.iter_decoded_messages(log_time_order=False):
                if ch.topic == "/seca/motor/state":
                    out.append(msg.position[0])
        except Exception:  # noqa: BLE001 - EndOfFile or a codec error at the cut tail
            pass
    return out


def test_sigkill_after_3s_at_1khz_leaves_2s_readable_and_reindex_repairs(tmp_path, ros_env):
    bag = tmp_path / "killed"
    rec = _start_recorder(bag, ros_env, "flush_period_s:=1.0")
    pub = None
    try:
        _wait_line(rec, "recording to", 30)
        pub = _publisher(ros_env, 3000)
        _wait_line(pub, "PUBLISHING", 30)
        _wait_line(pub, "DONE", 20)  # 3 s of 1 kHz traffic
        rec.send_signal(signal.SIGKILL)
        rec.wait(timeout=10)
    finally:
        _end(rec, *([pub] if pub else []))
    assert not (bag / "metadata.yaml").exists()

    reader = BagReader(bag)
    assert reader.complete is False
    batch, log_t = reader.joint_states()
    n = len(batch)
    assert n >= 2000, f"only {n} messages survived"
    np.testing.assert_array_equal(batch.position, np.arange(n))  # no gap, from the first
    assert (log_t[-1] - log_t[0]) / 1e9 >= 1.9

    mcap_pos = _mcap_positions(bag / "killed_0.mcap")
    assert len(mcap_pos) >= 2000
    assert mcap_pos[:2000] == list(map(float, range(2000)))

    proc = subprocess.run(
        [
            sys.executable,
            "-c",
            "import sys; from seca_ros.cli import main; sys.exit(main())",
            "reindex",
            str(bag),
        ],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 0, proc.stderr
    positions = _rosbags_positions(bag)
    assert len(positions) == n
    assert positions == list(map(float, range(n)))


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_signal_closes_bag_cleanly(tmp_path, ros_env, sig):
    bag = tmp_path / "clean"
    rec = _start_recorder(bag, ros_env)
    pub = None
    try:
        _wait_line(rec, "recording to", 30)
        pub = _publisher(ros_env, 800)
        _wait_line(pub, "PUBLISHING", 30)
        _wait_line(pub, "DONE", 20)
        time.sleep(0.5)
        rec.send_signal(sig)
        assert rec.wait(timeout=20) == 0
    finally:
        _end(rec, *([pub] if pub else []))
    assert (bag / "metadata.yaml").exists()
    reader = BagReader(bag)
    assert reader.complete and reader.warnings == []
    assert reader.topics["/seca/motor/state"].count == 800
    assert _rosbags_positions(bag) == list(map(float, range(800)))
    # the recorder's own /diagnostics were recorded too and name what it wrote
    with RosbagsReader(bag) as r:
        conns = [c for c in r.connections if c.topic == "/diagnostics"]
        keys = set()
        for con, _t, raw in r.messages(connections=conns):
            for status in TYPESTORE.deserialize_cdr(raw, con.msgtype).status:
                if status.name == "recorder: recording":
                    keys |= {kv.key for kv in status.values}
    assert {"messages_written", "flushes", "errors", "/seca/motor/state.rate_hz"} <= keys


def test_bad_parameters_give_one_line_errors(tmp_path, ros_env):
    proc = subprocess.run(
        [*RECORDER, "--ros-args", "-p", f"output:={tmp_path / 'b'}", "-p", "compression:=gzip"],
        env=ros_env,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert proc.returncode == 2
    assert "compression" in proc.stderr and proc.stderr.strip().count("\n") == 0, proc.stderr

    params = tmp_path / "p.yaml"
    params.write_text("/**/recorder:\n  ros__parameters:\n    flush_periode_s: 2.0\n")
    proc = subprocess.run(
        [*RECORDER, "--ros-args", "--params-file", str(params)],
        env=ros_env,
        capture_output=True,
        text=True,
        timeout=60,
        cwd=tmp_path,
    )
    assert proc.returncode == 2
    assert "flush_periode_s" in proc.stderr and proc.stderr.strip().count("\n") == 0, proc.stderr
