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
    rclpy.init(
        context=ctx,
        args=[
            "--ros-args",
            "-p",
            "interface:=virtual",
            "-p",
            f"channel:={channel}",
            "-p",
            "reconnect_min:=0.05",
            "-p",
            "reconnect_max:=0.2",
            "-p",
            "diagnostics_period:=0.3",
            "-p",
            "reanchor_threshold:=0.05",
        ],
    )
    node = CanBridgeNode(context=ctx, bus_factory=bus_factory)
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
