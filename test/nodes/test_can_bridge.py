"""The can_bridge node on a python-can ``virtual`` bus.

Why the node runs inside the test process: python-can's ``virtual`` bus only
connects Bus objects of one process, and we want no test-only parameter in the
production node (e.g. an emitter inside the bridge). So the real ``CanBridgeNode``
class runs here, in its own rclpy context and executor thread, receiving from a
virtual bus the test drives with the ``CanEmitter`` (the simulated controller);
what it publishes is checked by ``can_listener.py`` in *another real process*,
over DDS on localhost: topic name, QoS, message content and cross-process delivery
are all real. A bus outage is made by shutting the node's bus down under it and
letting the node's bus factory fail (the device is "unplugged") until the test
"plugs it in" again. ``main()``, the namespace remap, clean exit on SIGINT and the
one-line parameter errors are tested on the console script in a separate process.
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import can
import pytest

from seca_ros.io.can_bus import open_bus
from seca_ros.io.can_emitter import CanEmitter, FaultPlan

pytestmark = pytest.mark.ros

HERE = Path(__file__).resolve().parent
CPR = 4096
T = 1e-3


class Listener:
    """``can_listener.py`` in its own process; collects its JSON lines."""

    def __init__(self, env: dict[str, str], ns: str = "/seca", timeout: float = 50.0) -> None:
        self.proc = subprocess.Popen(
            [sys.executable, str(HERE / "can_listener.py"), "--ns", ns, "--timeout", str(timeout)],
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.DEVNULL,
            text=True,
        )
        self.states: list[list] = []
        self.diags: list[dict] = []
        self.references: list[list] = []
        self.ready = threading.Event()
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()

    def _read(self) -> None:
        for line in self.proc.stdout:  # type: ignore[union-attr]
            obj = json.loads(line)
            if "js" in obj:
                self.states.append(obj["js"])
            elif "diag" in obj:
                self.diags.append(obj["diag"])
            elif "ref" in obj:
                self.references.append(obj["ref"])
            elif obj.get("ready"):
                self.ready.set()

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)
        self._thread.join(5)


def wait_for(pred, timeout: float, what: str) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if pred():
            return
        time.sleep(0.02)
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")


@pytest.fixture
def listeners(ros_env):
    started: list[Listener] = []

    def start(ns: str = "/seca") -> Listener:
        lst = Listener(ros_env, ns)
        started.append(lst)
        assert lst.ready.wait(20), "listener did not start"
        return lst

    yield start
    for lst in started:
        lst.stop()


def truth(k: int) -> tuple[int, float, float]:
    """Counts, voltage [V], current [A] of sample k (unique per k)."""
    return 2**31 - 1500 + 3 * k, ((k * 37) % 9000 - 4500) * 1e-3, ((k * 11) % 3000) * 1e-2


def send_paced(emitter: CanEmitter, ks: range) -> None:
    """The controller: one sample per 1 ms, deadline-paced (no drift if a sleep is long)."""
    start = time.perf_counter()
    for i, k in enumerate(ks):
        target = start + i * T
        while (now := time.perf_counter()) < target:
            time.sleep(min(2e-4, target - now))
        count, u, i_a = truth(k)
        emitter.emit(k, time.time(), count * 2 * math.pi / CPR - 0.0, u, i_a)


def check_states(states: list[list], ks: list[int]) -> None:
    assert len(states) == len(ks)
    first = states[0][0]
    for n, (js, k) in enumerate(zip(states, ks, strict=True)):
        stamp_ns, frame_id, names, pos, vel, eff = js
        count, u, _ = truth(k)
        assert frame_id == "seca_motor" and names == ["seca_motor"]
        assert stamp_ns - first == (k - ks[0]) * 1_000_000  # the controller's 1 ms grid
        assert pos[0] == pytest.approx(count * 2 * math.pi / CPR, rel=1e-12)
        assert eff[0] == pytest.approx(u, abs=1e-12)
        expect_vel = 0.0 if n == 0 else 3 * 2 * math.pi / CPR / T
        assert vel[0] == pytest.approx(expect_vel, rel=1e-9)


# One run of the full suite on the 2-core CI machine timed out waiting for the samples
# (15 s, the test takes 3.5 s alone, 3/3 passed in isolation): one rerun separates a stall
# of the shared machine from a lost sample, which fails every run.
@pytest.mark.flaky(reruns=1)
def test_bridge_publishes_samples_and_survives_bus_loss(ros_env, listeners):
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    from seca_ros.nodes.can_bridge import CanBridgeNode
    from seca_ros.nodes.parameters import load_settings

    channel = f"seca_bridge_test_{os.getpid()}"
    plugged = threading.Event()
    plugged.set()

    def bus_factory(cfg):
        if not plugged.is_set():
            raise can.CanInitializationError(f"no such CAN device {cfg.channel}")
        return open_bus(cfg.interface, cfg.channel, cfg.bitrate, cfg.listen_only)

    listener = listeners()
    ctx = rclpy.Context()
    # reanchor_threshold 50 ms: this test process paces the "controller" in software on
    # a shared machine; the re-anchoring itself is pinned in test_can_codec.py
    args = ["--ros-args", "-p", "interface:=virtual", "-p", f"channel:={channel}",
            "-p", "reconnect_min:=0.05", "-p", "reconnect_max:=0.2",
            "-p", "diagnostics_period:=0.3", "-p", "reanchor_threshold:=0.05"]
    rclpy.init(context=ctx, args=args)
    node = CanBridgeNode(load_settings(CanBridgeNode, args), context=ctx,
                         bus_factory=bus_factory)
    # spin_once in a loop, stopped by an event: the EventsExecutor's shutdown from
    # another thread blocks in rclpy 7.1 (main() spins in the main thread instead)
    executor = SingleThreadedExecutor(context=ctx)
    executor.add_node(node)
    stop = threading.Event()

    def spin_loop() -> None:
        while not stop.is_set() and ctx.ok():
            executor.spin_once(timeout_sec=0.05)

    spin = threading.Thread(target=spin_loop, daemon=True)
    spin.start()
    tx = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
    try:
        wait_for(
            lambda: node.state_pub.get_subscription_count() >= 1 and node.reader.bus is not None,
            15,
            "the listener to match the bridge",
        )
        faults = FaultPlan(
            drop={(100, "voltage")},
            bad_crc={(200, "encoder")},
            duplicate={(300, "encoder")},
            swap={400},
            drop_samples=FaultPlan.burst(500, 20),
            status={600: 1},
        )
        emitter = CanEmitter(tx, faults=faults)
        send_paced(emitter, range(1000))
        missing = {100, 200, 600} | set(range(500, 520))
        ks = [k for k in range(1000) if k not in missing]
        wait_for(lambda: len(listener.states) >= len(ks), 15, "the samples over DDS")
        time.sleep(0.2)
        check_states(listener.states, ks)

        def last_diag() -> dict:
            mine = [d for d in listener.diags if d["name"] == "can_bridge: CAN motor frames"
                    and d.get("hardware_id") == "seca"]
            return mine[-1] if mine else {}

        wait_for(
            lambda: last_diag().get("values", {}).get("samples_published") == str(len(ks)),
            5,
            "diagnostics with the sample count",
        )
        v = last_diag()["values"]
        assert v["rejected.bad_crc"] == "1" and v["rejected.duplicate"] == "1"
        assert v["rejected.unpaired"] == "2" and v["fault.encoder_fault"] == "2"
        assert v["lost_samples"] == str(len(missing)) and v["bus_state"] == "ACTIVE"
        assert v["listen_only"] == "true"

        # the bus disappears under the node, and stays away for a while
        plugged.clear()
        node.reader.bus.shutdown()
        wait_for(lambda: last_diag().get("level") == 2, 5, "ERROR on /diagnostics")
        n_err = len(listener.diags)
        wait_for(lambda: len(listener.diags) >= n_err + 2, 5, "periodic diagnostics while down")
        d = last_diag()
        assert d["level"] == 2 and d["values"]["bus_state"] == "DISCONNECTED"
        assert "no such CAN device" in d["values"]["bus_last_error"]
        assert int(d["values"]["bus_errors"]) >= 2  # the receive failure and failed reopens
        assert spin.is_alive() and node.reader._thread.is_alive()

        # it comes back: the node reconnects by itself and publishes again
        plugged.set()
        wait_for(lambda: node.reader.bus is not None, 5, "the reconnect")
        wait_for(
            lambda: (
                last_diag().get("values", {}).get("bus_reconnects") == "1"
                and last_diag().get("level") != 2
            ),
            5,
            "recovery on /diagnostics",
        )
        n0 = len(listener.states)
        send_paced(emitter, range(1000, 1200))
        wait_for(lambda: len(listener.states) >= n0 + 200, 10, "samples after recovery")
        time.sleep(0.1)
        check_states(listener.states[n0:], list(range(1000, 1200)))
    finally:
        tx.shutdown()
        stop.set()
        spin.join(5)
        node.close()
        node.destroy_node()
        executor.shutdown(timeout_sec=2)
        rclpy.shutdown(context=ctx)
        assert not spin.is_alive()


def _bridge_cmd(*ros_args: str) -> list[str]:
    return [sys.executable, "-m", "seca_ros.nodes.can_bridge", "--ros-args", *ros_args]


def test_bridge_process_namespace_and_clean_exit(ros_env, listeners, config_dir):
    listener = listeners("/rig7")
    proc = subprocess.Popen(
        _bridge_cmd(
            "--params-file",
            str(config_dir / "can_bridge.yaml"),
            "-p",
            "interface:=virtual",
            "-p",
            "channel:=idle",
            "-p",
            "diagnostics_period:=0.3",
            "-r",
            "__ns:=/rig7",
        ),
        env=ros_env,
        stdout=subprocess.DEVNULL,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        wait_for(
            lambda: any(d["name"] == "can_bridge: CAN motor frames"
                        and d["hardware_id"] == "rig7" for d in listener.diags),
            20,
            "diagnostics of /rig7/can_bridge",
        )
        d = [d for d in listener.diags if d["hardware_id"] == "rig7"][-1]
        assert d["level"] == 1 and d["message"] == "no motor frames"
        assert d["values"]["bus_state"] == "ACTIVE" and d["values"]["frames_received"] == "0"
        proc.send_signal(signal.SIGINT)
        assert proc.wait(10) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(5)


@pytest.mark.parametrize(
    "arg,expect",
    [
        ("bitrate:=-5", "can_bridge: error: bitrate: must be in [1, 10000000], got -5"),
        (
            "interface:=nonsense",
            "can_bridge: error: interface: unknown python-can interface 'nonsense'",
        ),
        ("qos_depth:=many", "can_bridge: error: qos_depth: expected an integer, got 'many'"),
        ("interface:=", "can_bridge: error: interface: empty value in -p interface:="),
        ("interface:=''", "can_bridge: error: interface: must name a python-can interface"),
        ("scenarioo:=mu_high", "can_bridge: error: scenarioo: unknown parameter"),
        ("diagnostics_period:=-1.0", "can_bridge: error: diagnostics_period: must be positive"),
    ],
)
def test_bridge_bad_parameter_is_one_line_error(ros_env, arg, expect):
    res = subprocess.run(
        _bridge_cmd("-p", arg), env=ros_env, capture_output=True, text=True, timeout=30
    )
    assert res.returncode == 2
    lines = res.stderr.strip().splitlines()
    assert lines[-1].startswith(expect), res.stderr
    assert sum("error" in line for line in lines) == 1


# A torque sensor on the motor controller's bus (issue 19): CANopen TPDO1 of node 3,
# the clutch torque as int32 at 0.01 N m/bit.
TORQUE_DBC = """
BO_ 387 CLUTCH_TORQUE: 8 SECA_TS
 SG_ ClutchTorque : 0|32@1- (0.01,0) [-21474836.48|21474836.47] "N.m" SECA_BRIDGE
"""


# 5 ms a sample: at the controller's 1 ms (3 datagrams a millisecond) the bridge's UDP
# socket buffer overflowed on this shared 2-core machine (180 of 400 samples arrived)
PERIOD = 5e-3


def torque_raw(k: int) -> int:
    return 15_000 + 7 * k          # 150 N m and up: unique per sample


def _multicast_group() -> str:
    """A multicast group of this test run (python-can's ``udp_multicast`` interface:
    the one python-can bus that connects processes without a kernel CAN device)."""
    return f"239.74.{os.getpid() % 250 + 1}.{int(time.monotonic()) % 250 + 1}"


def _multicast_loops_back(group: str) -> bool:
    a = can.Bus(interface="udp_multicast", channel=group, receive_own_messages=False)
    b = can.Bus(interface="udp_multicast", channel=group, receive_own_messages=False)
    try:
        a.send(can.Message(arbitration_id=0x7FF, data=b"probe", is_extended_id=False))
        return b.recv(2.0) is not None
    finally:
        a.shutdown()
        b.shutdown()


def test_bridge_process_publishes_the_torque_sensor(ros_env, listeners, config_dir, tmp_path):
    """The real can_bridge process with ``reference_message``/``reference_signal``: the
    torque sensor's frames on the same bus become ``reference/clutch`` (torque.z in N m,
    frame seca_clutch), each stamped with the newest motor sample published before it
    (the sample it follows on the bus); a torque frame that does not decode, or that
    comes before the first motor sample (sample 0 is released with sample 1: the decoder
    confirms a stream's start over 4 frames), is counted, not published. UDP multicast
    drops datagrams when the receiving process is descheduled for long (this machine is
    shared), like frames lost on a bus: the checks hold for whatever arrived."""
    group = _multicast_group()
    if not _multicast_loops_back(group):
        pytest.skip("udp_multicast does not loop back on this machine")
    dbc = tmp_path / "rig.dbc"
    text = (config_dir / "seca_motor.dbc").read_text().replace(
        "BU_: SECA_MC SECA_BRIDGE", "BU_: SECA_MC SECA_BRIDGE SECA_TS")
    dbc.write_text(text + TORQUE_DBC)
    listener = listeners()
    proc = subprocess.Popen(
        _bridge_cmd("-p", "interface:=udp_multicast", "-p", f"channel:={group}",
                    "-p", f"dbc_file:={dbc}", "-p", "reference_message:=CLUTCH_TORQUE",
                    "-p", "reference_signal:=ClutchTorque", "-p", "diagnostics_period:=0.3",
                    "-p", "reanchor_threshold:=0.05", "-p", f"sensor.sample_period:={PERIOD}"),
        env=ros_env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    tx = can.Bus(interface="udp_multicast", channel=group, receive_own_messages=False)

    def values() -> dict:
        mine = [d for d in listener.diags if d["name"] == "can_bridge: CAN motor frames"]
        return mine[-1]["values"] if mine else {}

    try:
        wait_for(lambda: "reference_published" in values(), 20, "the bridge's diagnostics")
        time.sleep(0.5)                       # its publishers matched by the listener too
        emitter = CanEmitter(tx)
        n, bad = 300, 100
        start = time.perf_counter()
        for k in range(n):
            while (now := time.perf_counter()) < start + k * PERIOD:
                time.sleep(min(2e-4, start + k * PERIOD - now))
            count, u, i_a = truth(k)
            emitter.emit(k, time.time(), count * 2 * math.pi / CPR, u, i_a)
            data = torque_raw(k).to_bytes(4, "little", signed=True) + bytes(4)
            tx.send(can.Message(arbitration_id=0x183, is_extended_id=False,
                                data=data[:7] if k == bad else data))
        time.sleep(0.5)                       # the bridge's receive thread has all of it
        wait_for(lambda: values().get("samples_published") == str(len(listener.states))
                 and values().get("reference_published") == str(len(listener.references)),
                 10, "diagnostics that count what the listener received")
        v = values()
        states, refs = listener.states, listener.references
        assert len(states) >= n // 2, v                     # most of it came through
        # the motor path as without the sensor: on the counter's grid, values of their k
        ks = [round((js[0] - states[0][0]) / (PERIOD * 1e9)) for js in states]
        assert ks == sorted(set(ks)) and ks[-1] <= n - 1
        for js, k in zip(states, ks, strict=True):
            assert js[0] - states[0][0] == round(k * PERIOD * 1e9)
            assert js[3][0] == pytest.approx(truth(k)[0] * 2 * math.pi / CPR, rel=1e-12)
        assert v["rejected.unknown_id"] == "0"      # the torque frames went to the sensor
        # each torque carries its frame's value and the stamp of the newest sample
        # published before it: its own (k), or an earlier one if k's frames were lost
        k_of = {js[0]: k for js, k in zip(states, ks, strict=True)}
        exact = 0
        for stamp, frame, tz in refs:
            assert frame == "seca_clutch" and stamp in k_of
            j = round(tz / 0.01) - torque_raw(0)
            assert j % 7 == 0 and tz == pytest.approx(torque_raw(j // 7) * 0.01, abs=1e-9)
            k, j = k_of[stamp], j // 7
            later = [x for x in ks if x > k]
            assert k <= j < (later[0] if later else n), (k, j)
            exact += j == k
        assert exact >= len(states) // 2
        # every torque frame that arrived is in one count: published, the bad one, the
        # one(s) before the first sample
        counted = sum(int(v[f"reference_{key}"]) for key in ("published", "rejected",
                                                             "before_motor"))
        assert len(refs) <= counted <= n and int(v["reference_rejected"]) <= 1
        assert int(v["reference_before_motor"]) <= 1 + ks[0]
        proc.send_signal(signal.SIGINT)
        assert proc.wait(10) == 0
    finally:
        tx.shutdown()
        if proc.poll() is None:
            proc.kill()
            proc.wait(5)


@pytest.mark.parametrize("args,expect", [
    (("reference_message:=CLUTCH_TORQUE",),
     "can_bridge: error: reference_message, reference_signal: give both"),
    (("reference_message:=NOPE", "reference_signal:=X"),
     "can_bridge: error: reference_message: DBC "),
    (("reference_message:=MOTOR_ENCODER", "reference_signal:=EncoderCount"),
     "can_bridge: error: reference_message: DBC "),
])
def test_bridge_bad_torque_signal_is_one_line_error(ros_env, args, expect):
    argv = [a for arg in args for a in ("-p", arg)]
    res = subprocess.run(_bridge_cmd("-p", "interface:=virtual", *argv), env=ros_env,
                         capture_output=True, text=True, timeout=30)
    assert res.returncode == 2
    lines = res.stderr.strip().splitlines()
    assert lines[-1].startswith(expect), res.stderr
    assert sum("error" in line for line in lines) == 1
