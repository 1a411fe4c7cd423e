"""The live view as Foxglove meets it: a real WebSocket client (``websockets``) speaking
``foxglove.sdk.v1`` to a real ``live_view`` process, real publishers and a real observer
over DDS on localhost.

Checked: the subprotocol, the advertised channels (topic, encoding, schema name and
encoding, schema text with its dependencies as the bag writer writes it), that no
ROS subscription exists until a client subscribes and none after it unsubscribed,
every payload deserialized with rclpy equal to what the publisher sent (count,
order, values), log times = receive times, the channel unadvertised when its
publisher is gone, the listening socket on 127.0.0.1 only, exit 0 within 2 s of
SIGINT; a parameter set from the client reaches the observer (read back by a ROS
parameter client), a refused one is reported and applies nothing, a change made by a
ROS parameter client is pushed to a client subscribed to it; simulated time
broadcast as the server's time; ``seca demo --live 0`` prints the port it listens on.
"""

from __future__ import annotations

import contextlib
import json
import re
import signal
import socket
import struct
import subprocess
import sys
import time
from pathlib import Path

import psutil
import pytest
import rclpy
from rclpy.qos import QoSProfile
from rclpy.serialization import deserialize_message
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from websockets.sync.client import connect

from seca_ros.io import msgdefs
from seca_ros.procs import stop_process

HERE = Path(__file__).resolve().parent
ROSPROC = HERE / "rosproc.py"
PARAM_CLIENT = HERE / "param_client.py"
REPO = HERE.parent.parent
PARAMS_FILE = REPO / "config" / "seca_params.yaml"
SUBPROTOCOL = "foxglove.sdk.v1"
OP_MESSAGE_DATA = 0x01
OP_TIME = 0x02
N = 2000  # JointState messages published at 1 kHz
# foxglove-sdk 0.30 sends a channel's advertisement before it enters the channel in the
# client's map (connected_client.rs): a subscription right after it may be dropped
SUBSCRIBE_DELAY_S = 0.1

pytestmark = pytest.mark.ros


def node_cmd(module: str, *ros_args: str) -> list[str]:
    return [sys.executable, "-m", f"seca_ros.nodes.{module}", "--ros-args",
            "--params-file", str(PARAMS_FILE), *ros_args]


def start(cmd: list[str], env: dict[str, str], log: Path) -> subprocess.Popen:
    return subprocess.Popen(cmd, env=env, stdout=log.open("w"), stderr=subprocess.STDOUT,
                            text=True)


def wait_port(log: Path, proc: subprocess.Popen, timeout: float = 60.0) -> int:
    """The port the live view logged (it was started with ``port:=0``)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        m = re.search(r"ws://127\.0\.0\.1:(\d+)", log.read_text())
        if m:
            return int(m.group(1))
        assert proc.poll() is None, log.read_text()
        time.sleep(0.1)
    raise AssertionError(f"no port logged: {log.read_text()}")


class FoxgloveClient:
    """The client side of the Foxglove WebSocket protocol, as far as the tests need it."""

    def __init__(self, ws) -> None:
        self.ws = ws
        self.channels: dict[str, dict] = {}        # topic -> advertised channel
        self.advertised_at: dict[int, float] = {}  # channel id -> time.monotonic()
        self.unadvertised: set[int] = set()
        self.text: list[dict] = []                 # every other JSON message
        self.data: dict[int, list[tuple[int, bytes, int]]] = {}  # sub id -> (log, payload, rx)
        self.times: list[int] = []

    def close(self) -> None:
        self.ws.close()

    @classmethod
    @contextlib.contextmanager
    def connected(cls, port: int):
        with connect(f"ws://127.0.0.1:{port}", subprotocols=[SUBPROTOCOL], max_size=None,
                     open_timeout=20) as ws:
            yield cls(ws)

    def pump(self, until, timeout: float) -> bool:
        """Read messages until ``until()`` holds or ``timeout`` s passed."""
        deadline = time.monotonic() + timeout
        while not until():
            left = deadline - time.monotonic()
            if left <= 0:
                return False
            try:
                msg = self.ws.recv(timeout=min(left, 0.5))
            except TimeoutError:
                continue
            self._take(msg)
        return True

    def _take(self, msg: str | bytes) -> None:
        if isinstance(msg, str):
            doc = json.loads(msg)
            if doc["op"] == "advertise":
                for ch in doc["channels"]:
                    self.channels[ch["topic"]] = ch
                    self.advertised_at[ch["id"]] = time.monotonic()
            elif doc["op"] == "unadvertise":
                self.unadvertised.update(doc["channelIds"])
                self.channels = {t: c for t, c in self.channels.items()
                                 if c["id"] not in self.unadvertised}
            else:
                self.text.append(doc)
            return
        if msg[0] == OP_MESSAGE_DATA:
            sub_id, log_time = struct.unpack_from("<IQ", msg, 1)
            self.data.setdefault(sub_id, []).append((log_time, msg[13:], time.time_ns()))
        elif msg[0] == OP_TIME:
            self.times.append(struct.unpack_from("<Q", msg, 1)[0])

    def send(self, **doc) -> None:
        self.ws.send(json.dumps(doc))

    def subscribe(self, sub_id: int, topic: str) -> None:
        """Subscribe ``sub_id`` to the channel of ``topic``, once the server has it."""
        ch = self.channels[topic]
        due = self.advertised_at[ch["id"]] + SUBSCRIBE_DELAY_S
        self.pump(lambda: time.monotonic() >= due, SUBSCRIBE_DELAY_S + 1.0)
        self.send(op="subscribe", subscriptions=[{"id": sub_id, "channelId": ch["id"]}])

    def request(self, op: str, timeout: float = 20.0, **doc) -> dict:
        rid = f"r{len(self.text)}-{time.monotonic_ns()}"
        self.send(op=op, id=rid, **doc)
        assert self.pump(lambda: any(d.get("id") == rid for d in self.text), timeout), op
        return next(d for d in self.text if d.get("id") == rid)


@contextlib.contextmanager
def ros_graph():
    """A node of this test process that only looks at the graph (its own context)."""
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    node = rclpy.create_node("live_view_test_graph", context=ctx)
    try:
        yield node
    finally:
        node.destroy_node()
        rclpy.try_shutdown(context=ctx)


def wait_until(pred, timeout: float) -> bool:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if pred():
            return True
        time.sleep(0.05)
    return pred()


def test_relay_to_a_real_client(ros_env, tmp_path):
    lv_log = tmp_path / "live_view.log"
    lv = start(node_cmd("live_view", "-p", "port:=0", "-p", "discovery_period_s:=0.2"),
               ros_env, lv_log)
    pub = None
    stack = contextlib.ExitStack()
    try:
        port = wait_port(lv_log, lv)
        # the default bind: loopback only
        listening = [c.laddr for c in psutil.Process(lv.pid).net_connections(kind="inet")
                     if c.status == psutil.CONN_LISTEN]
        assert [(a.ip, a.port) for a in listening] == [("127.0.0.1", port)], listening

        client = stack.enter_context(FoxgloveClient.connected(port))
        assert client.ws.subprotocol == SUBPROTOCOL
        # a late publisher: its topic is advertised when it appears
        pub = subprocess.Popen(
            [sys.executable, str(ROSPROC), "pub", "--topic", "/seca/motor/state", "--rate",
             "1000", "--count", str(N), "--match-timeout", "60", "--linger", "0.5"],
            env=ros_env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        assert client.pump(lambda: "/seca/motor/state" in client.channels, 60), client.channels
        ch = client.channels["/seca/motor/state"]
        assert ch["encoding"] == "cdr"
        assert ch["schemaName"] == "sensor_msgs/msg/JointState"
        assert ch["schemaEncoding"] == "ros2msg"
        # the bag writer's schema text, dependencies included
        assert ch["schema"] == msgdefs.full_definition("sensor_msgs/msg/JointState")
        assert "\nMSG: std_msgs/Header\n" in ch["schema"]
        assert "\nMSG: builtin_interfaces/Time\n" in ch["schema"]
        assert "/clock" not in client.channels

        with ros_graph() as graph:
            # idle: the live view has not subscribed to the ROS topic
            time.sleep(1.0)
            assert graph.count_subscribers("/seca/motor/state") == 0
            client.subscribe(11, "/seca/motor/state")
            assert client.pump(lambda: len(client.data.get(11, ())) >= N, 90), \
                (len(client.data.get(11, ())), lv_log.read_text())
            out, err = pub.communicate(timeout=30)
            assert pub.returncode == 0, err
            client.pump(lambda: False, 0.5)                   # nothing beyond N
            got = client.data[11]
            assert len(got) == N
            positions = [deserialize_message(p, JointState).position[0] for _, p, _ in got]
            assert positions == [float(k) for k in range(N)]  # every one, in order, unchanged
            msg = deserialize_message(got[0][1], JointState)
            assert list(msg.name) == ["seca_motor"] and msg.header.frame_id == "seca_motor"
            # log time = receive time at the live view: after the send stamp, before the
            # client's own receive time
            for log_time, payload, rx in got:
                sent = deserialize_message(payload, JointState).header.stamp
                sent_ns = sent.sec * 1_000_000_000 + sent.nanosec
                assert sent_ns <= log_time <= rx
            # the publisher is gone: its channel is unadvertised, the subscription too
            assert client.pump(lambda: ch["id"] in client.unadvertised, 30)
            assert wait_until(lambda: graph.count_subscribers("/seca/motor/state") == 0, 10)
        # a configured topic nobody publishes is not offered
        assert "/seca/truth/clutch" not in client.channels
    finally:
        stack.close()
        if pub is not None and pub.poll() is None:
            stop_process(pub, 5.0, 3.0, 3.0)
        t0 = time.monotonic()
        lv.send_signal(signal.SIGINT)
        code = lv.wait(20)
        took = time.monotonic() - t0
    assert code == 0, lv_log.read_text()
    assert took < 2.0, took
    assert "Traceback" not in lv_log.read_text()


def test_unsubscribe_removes_the_ros_subscription(ros_env, tmp_path):
    lv_log = tmp_path / "live_view.log"
    lv = start(node_cmd("live_view", "-p", "port:=0", "-p", "discovery_period_s:=0.2"),
               ros_env, lv_log)
    pub = subprocess.Popen(
        [sys.executable, str(ROSPROC), "pub", "--topic", "/seca/motor/state", "--rate", "100",
         "--count", "1000000", "--subscribers", "9", "--match-timeout", "60"],
        env=ros_env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, text=True)
    stack = contextlib.ExitStack()
    try:
        port = wait_port(lv_log, lv)
        clients = [stack.enter_context(FoxgloveClient.connected(port)) for _ in range(2)]
        for c in clients:
            assert c.pump(lambda c=c: "/seca/motor/state" in c.channels, 60)
        with ros_graph() as graph:
            def subscribers() -> int:
                return graph.count_subscribers("/seca/motor/state")

            assert subscribers() == 0
            for c in clients:
                c.subscribe(1, "/seca/motor/state")
            assert wait_until(lambda: subscribers() == 1, 10)    # one for both clients
            clients[0].send(op="unsubscribe", subscriptionIds=[1])
            time.sleep(1.0)
            assert subscribers() == 1                           # the other still watches
            clients[1].close()                                  # a disconnect unsubscribes
            assert wait_until(lambda: subscribers() == 0, 10)
    finally:
        stack.close()
        stop_process(pub, 5.0, 3.0, 3.0)
        lv.send_signal(signal.SIGINT)
        code = lv.wait(20)
    assert code == 0, lv_log.read_text()


def param_values(env: dict[str, str], node: str = "/seca/observer") -> dict[str, list]:
    r = subprocess.run([sys.executable, str(PARAM_CLIENT), "--node", node], env=env,
                       capture_output=True, text=True, timeout=90)
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout)[node]["values"]


def test_parameters_reach_the_observer(ros_env, tmp_path):
    obs_log, lv_log = tmp_path / "observer.log", tmp_path / "live_view.log"
    obs = start(node_cmd("observer"), ros_env, obs_log)
    lv = start(node_cmd("live_view", "-p", "port:=0"), ros_env, lv_log)
    stack = contextlib.ExitStack()
    try:
        port = wait_port(lv_log, lv)
        before = param_values(ros_env)                  # the observer is up
        client = stack.enter_context(FoxgloveClient.connected(port))
        # until the live view has discovered the observer's parameter services (before,
        # it answers none and says so in a warning status), as a panel asks again
        deadline = time.monotonic() + 30
        while not (shown := {p["name"]: p for p in client.request(
                "getParameters", parameterNames=[])["parameters"]}):
            assert time.monotonic() < deadline, client.text
            time.sleep(0.5)
        client.text.clear()
        # the run-time settable ones, named <node>.<parameter>, with the node's values
        expected = {f"/seca/observer.{n}" for n in
                    ("observer.gamma0", "observer.rise_ks", "observer.rise_alpha",
                     "observer.rise_k1", "observer.gap_reset")}
        assert set(shown) == expected, set(shown)
        for name, p in shown.items():
            assert p["value"] == before[name.split(".", 1)[1]][1]
            assert p["type"] == "float64"

        # an integer for a double: stored as a double, as `ros2 param set` does
        reply = client.request("setParameters", parameters=[
            {"name": "/seca/observer.observer.gamma0", "value": 150}])
        assert reply["parameters"] == [{"name": "/seca/observer.observer.gamma0",
                                        "type": "float64", "value": 150.0}]
        assert param_values(ros_env)["observer.gamma0"] == [3, 150.0]  # PARAMETER_DOUBLE

        # refused: gamma0 beyond the Euler limit together with a good rise_ks: neither
        # is applied, the reason reaches the client, the values shown stay the node's
        reply = client.request("setParameters", parameters=[
            {"name": "/seca/observer.observer.gamma0", "value": 1e9},
            {"name": "/seca/observer.observer.rise_ks", "value": 200.0}])
        values = {p["name"]: p["value"] for p in reply["parameters"]}
        assert values == {"/seca/observer.observer.gamma0": 150.0,
                          "/seca/observer.observer.rise_ks": before["observer.rise_ks"][1]}
        status = [d for d in client.text if d["op"] == "status"]
        assert status and status[-1]["level"] == 2, client.text
        assert "observer.gamma0" in status[-1]["message"] and "stable" in status[-1]["message"]
        # a string for a number: refused with the node's reason
        client.request("setParameters", parameters=[
            {"name": "/seca/observer.observer.rise_ks", "value": "abc"}])
        status = [d for d in client.text if d["op"] == "status"]
        assert len(status) == 2 and "observer.rise_ks" in status[-1]["message"]
        after = param_values(ros_env)
        assert after["observer.gamma0"][1] == 150.0
        assert after["observer.rise_ks"] == before["observer.rise_ks"]

        # parametersSubscribe: a change made elsewhere (a ROS parameter client, as
        # `ros2 param set`) is pushed to the subscribed client, unasked
        client.send(op="subscribeParameterUpdates",
                    parameterNames=["/seca/observer.observer.rise_ks"])
        with ros_graph() as graph:  # the live view follows /parameter_events now
            assert wait_until(lambda: graph.count_subscribers("/parameter_events") >= 1, 30)
        r = subprocess.run([sys.executable, str(PARAM_CLIENT), "--set",
                            "/seca/observer:observer.rise_ks=180.0"], env=ros_env,
                           capture_output=True, text=True, timeout=90)
        assert r.returncode == 0, r.stderr

        def pushed() -> list[dict]:
            return [p for d in client.text if d["op"] == "parameterValues" and "id" not in d
                    for p in d["parameters"]]
        assert client.pump(lambda: bool(pushed()), 20), client.text
        assert pushed() == [{"name": "/seca/observer.observer.rise_ks", "type": "float64",
                             "value": 180.0}]
    finally:
        stack.close()
        for p in (lv, obs):
            p.send_signal(signal.SIGINT)
        codes = [lv.wait(20), obs.wait(20)]
    assert codes == [0, 0], lv_log.read_text() + obs_log.read_text()


def test_foxglove_values_as_ros_values():
    """JSON has no float type: numbers for a double (array) parameter go as doubles;
    otherwise each value keeps its own type, as ``ros2 param set`` sends it."""
    from rcl_interfaces.msg import ParameterType as RosType

    from seca_ros.nodes.live_view import to_ros

    v = to_ros([1, 2], RosType.PARAMETER_DOUBLE_ARRAY)
    assert (v.type, list(v.double_array_value)) == (RosType.PARAMETER_DOUBLE_ARRAY, [1.0, 2.0])
    v = to_ros([1, 2.5])                               # mixed: a double array
    assert (v.type, list(v.double_array_value)) == (RosType.PARAMETER_DOUBLE_ARRAY, [1.0, 2.5])
    v = to_ros([1, 2])                                 # an integer array stays one
    assert (v.type, list(v.integer_array_value)) == (RosType.PARAMETER_INTEGER_ARRAY, [1, 2])
    v = to_ros(2, RosType.PARAMETER_DOUBLE)
    assert (v.type, v.double_value) == (RosType.PARAMETER_DOUBLE, 2.0)
    v = to_ros(2, RosType.PARAMETER_INTEGER)
    assert (v.type, v.integer_value) == (RosType.PARAMETER_INTEGER, 2)
    v = to_ros(True, RosType.PARAMETER_DOUBLE)          # a bool is no number
    assert (v.type, v.bool_value) == (RosType.PARAMETER_BOOL, True)
    assert to_ros([True, 1.0], RosType.PARAMETER_DOUBLE_ARRAY) is None
    assert to_ros({"a": 1}) is None


def test_simulated_time_is_the_server_time(ros_env, tmp_path):
    lv_log = tmp_path / "live_view.log"
    lv = start(node_cmd("live_view", "-p", "port:=0", "-p", "use_sim_time:=true"),
               ros_env, lv_log)
    stack = contextlib.ExitStack()
    t_sim = 1_000 * 1_000_000_000  # 1000 s of simulated time
    try:
        port = wait_port(lv_log, lv)
        client = stack.enter_context(FoxgloveClient.connected(port))
        assert client.pump(lambda: any(d["op"] == "serverInfo" for d in client.text), 20)
        info = next(d for d in client.text if d["op"] == "serverInfo")
        assert "time" in info["capabilities"], info
        with ros_graph() as graph:
            clock = graph.create_publisher(Clock, "/clock", QoSProfile(depth=1))
            k = 0
            deadline = time.monotonic() + 60.0       # discovery under load, bounded
            while len(client.times) < 20 and time.monotonic() < deadline:
                msg = Clock()
                msg.clock.sec, msg.clock.nanosec = divmod(t_sim + k * 10_000_000,
                                                          1_000_000_000)
                clock.publish(msg)
                k += 1
                client.pump(lambda: False, 0.02)
        assert len(client.times) >= 20, "no time broadcast"
        assert all(t_sim <= t < t_sim + k * 10_000_000 for t in client.times)
        assert client.times == sorted(client.times)
        assert "/clock" not in client.channels
    finally:
        stack.close()
        lv.send_signal(signal.SIGINT)
        code = lv.wait(20)
    assert code == 0, lv_log.read_text()


# A live view beside the demo's three nodes costs the rig samples on a loaded machine (the
# recorder then misses some: docs/live_view.md, the cost is issue 20's open part): one rerun.
@pytest.mark.flaky(reruns=1)
def test_demo_live_relays_the_bags_bytes(ros_env, tmp_path):
    """``seca demo --live PORT``: the plant starts once a client watches; a client watching
    ``fused/clutch`` gets the very bytes the recorder wrote to the bag, in order, from the first."""
    from seca_ros.io.bag import BagReader

    out = tmp_path / "demo"
    err = tmp_path / "demo.stderr"
    # --live 0: any free port, the one it listens on printed
    demo = subprocess.Popen([sys.executable, "-m", "seca_ros.cli", "demo", "--live", "0",
                             "--out", str(out)], env=ros_env, stdout=subprocess.PIPE,
                            stderr=err.open("w"), text=True)
    watched: list[bytes] = []
    try:
        deadline = time.monotonic() + 90
        while not (m := re.search(r"ws://localhost:(\d+)", err.read_text())):
            assert time.monotonic() < deadline and demo.poll() is None, err.read_text()
            time.sleep(0.2)
        port = int(m.group(1))
        assert port > 0
        while True:                       # the live view starts first; retry until it is up
            try:
                with FoxgloveClient.connected(port) as client:
                    assert client.pump(lambda: "/seca/fused/clutch" in client.channels, 120)
                    ch = client.channels["/seca/fused/clutch"]
                    assert ch["schemaName"] == "geometry_msgs/msg/WrenchStamped"
                    client.subscribe(3, "/seca/fused/clutch")
                    # until the demo stops the live view (the connection closes)
                    with contextlib.suppress(Exception):
                        client.pump(lambda: demo.poll() is not None, 240)
                    watched = [p for _, p, _ in client.data.get(3, [])]
                break
            except OSError:
                assert time.monotonic() < deadline and demo.poll() is None, "no live view"
                time.sleep(0.5)
        demo.communicate(timeout=240)
    finally:
        if demo.poll() is None:
            stop_process(demo, 10.0, 5.0, 5.0)
    stderr = err.read_text()
    assert demo.returncode == 0, stderr
    bag = [data for _c, _l, data, _p in BagReader(out / "bag").messages(
        ["/seca/fused/clutch"])]
    assert len(bag) == 2500
    # subscribed before the plant ran: the run from its first message, byte for byte, in
    # order (a relay starved of CPU may lose the end: docs/live_view.md)
    assert "no client" not in stderr
    assert len(watched) >= 500, len(watched)
    assert watched == bag[:len(watched)]
    assert "Traceback" not in (out / "logs" / "live_view.log").read_text()


def test_demo_live_on_a_busy_port_is_one_line(ros_env, tmp_path):
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        r = subprocess.run([sys.executable, "-m", "seca_ros.cli", "demo", "--live", str(port),
                            "--out", str(tmp_path / "demo")], env=ros_env, capture_output=True,
                           text=True, timeout=120)
    assert r.returncode == 1
    lines = r.stderr.strip().splitlines()
    assert lines[-1].startswith("seca: error: live_view exited with status 2: live_view: "
                                "error: port: cannot listen on 127.0.0.1:"), r.stderr
    assert "Traceback" not in r.stderr
