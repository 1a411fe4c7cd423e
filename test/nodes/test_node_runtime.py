"""The common node runtime, as real node processes over DDS (localhost):

- bad input at start or while running is one line naming the key or file, exit 2,
  never a traceback, for every node;
- every declared parameter has its own descriptor (name, type, description, ranges,
  read_only), read back over the ``describe_parameters`` service by a client
  process, and the values are the configured ones (integers stored as doubles);
- run-time changes: gains as integers become doubles, bad ones are refused with the
  reason, read-only ones are refused, ``use_sim_time`` is accepted.
"""

from __future__ import annotations

import json
import math
import shutil
import subprocess
import sys
import time
from dataclasses import fields
from pathlib import Path

import pytest

from seca_ros import params as P
from seca_ros.io import cdr
from seca_ros.io.bag import BagWriter
from seca_ros.nodes.can_bridge import BridgeConfig
from seca_ros.nodes.observer import RUNTIME_GAINS, ObserverConfig
from seca_ros.nodes.plant_sim import PlantSimConfig
from seca_ros.nodes.recorder import RecorderConfig
from seca_ros.nodes.replay import ReplayConfig
from seca_ros.procs import stop_process as stop

pytestmark = pytest.mark.ros

HERE = Path(__file__).resolve().parent
CLIENT = HERE / "param_client.py"
ROSPROC = HERE / "rosproc.py"
TYPE = {"double": 3, "integer": 2, "string": 4, "bool": 1, "string_array": 9}
RULE_TYPE = {P.POSITIVE: 3, P.NONNEGATIVE: 3, P.FINITE: 3, P.INTEGER: 2, P.CHOICE: 4,
             P.STRING: 4, P.BOOL: 1, P.STRINGS: 9, P.FLOATS: 8}
RCLPY_OWN = {"use_sim_time", "start_type_description_service"}


def node_cmd(module: str, *ros_args: str) -> list[str]:
    return [sys.executable, "-m", f"seca_ros.nodes.{module}", "--ros-args", *ros_args]


def _small_bag(path: Path) -> Path:
    with BagWriter(path) as w:
        w.add_topic("/seca/motor/state", "sensor_msgs/msg/JointState")
        for k in range(5):
            t = 1_700_000_000_000_000_000 + k * 1_000_000
            w.write(w.topics["/seca/motor/state"], t, cdr.encode_joint_state(
                t, "seca_motor", ["seca_motor"], [float(k)], [0.0], [0.0]))
    return path


def _one_line_error(proc: subprocess.CompletedProcess | tuple, key: str) -> str:
    returncode, stderr = proc
    assert "Traceback" not in stderr, stderr
    lines = [ln for ln in stderr.strip().splitlines() if ln.strip()]
    assert returncode == 2, (returncode, stderr)
    assert len(lines) == 1, stderr
    assert ": error: " in lines[0] and key in lines[0], lines[0]
    return lines[0]


def _run_all(env: dict[str, str], cmds: dict[str, list[str]], timeout: float = 90,
             cwd: Path | None = None, domains=None) -> dict[str, tuple[int, str]]:
    """Start every command at once (the machine has 2 cores, the nodes mostly import),
    each in a domain of its own when ``domains`` gives them."""
    procs = {k: subprocess.Popen(c, env=env if domains is None else
                                 dict(env, ROS_DOMAIN_ID=str(domains())),
                                 stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                                 text=True, cwd=cwd) for k, c in cmds.items()}
    out = {}
    try:
        for k, p in procs.items():
            _, err = p.communicate(timeout=timeout)
            out[k] = (p.returncode, err)
    finally:
        for p in procs.values():
            stop(p)
    return out


def test_bad_input_at_start_is_one_line_naming_the_key(ros_env, tmp_path, config_dir,
                                                       new_domain_id):
    """Every node, bad input at start: one line naming the key, exit 2.

    The 17 processes start at once, each in a domain of its own: in one domain,
    17 participants that appear and remove their endpoints within a second make
    Fast DDS 3.2 (Kilted) deadlock or crash in about one run in twenty (its event
    thread against a discovery thread, eProsima/Fast-DDS#6502, #6193; gdb showed
    it). That is discovery churn, not what this test is about; the bounded
    teardown that ends such a hang is tested below."""
    params = str(config_dir / "seca_params.yaml")
    a_file = tmp_path / "a_file"
    a_file.write_text("x")
    bag = str(_small_bag(tmp_path / "bag"))
    cases = {
        # issue 8 item 6: recorder output under /proc and under a file
        "rec_proc": (node_cmd("recorder", "-p", "output:=/proc/seca_test/bag"), "output"),
        "rec_file": (node_cmd("recorder", "-p", f"output:={a_file}/bag"), "output"),
        # negative diagnostics periods (a traceback in rclpy's timer before)
        "obs_diag": (node_cmd("observer", "-p", "diagnostics_period_s:=-1.0"),
                     "diagnostics_period_s"),
        "plant_diag": (node_cmd("plant_sim", "-p", "diagnostics_period_s:=-1.0"),
                       "diagnostics_period_s"),
        # a -p of another type than the params file's value (ran with 100.0 before)
        "obs_collide": (node_cmd("observer", "--params-file", params,
                                 "-p", "observer.gamma0:=abc"), "observer.gamma0"),
        "obs_huge": (node_cmd("observer", "-p", "observer.gamma0:=1e300"), "observer.gamma0"),
        "obs_bool": (node_cmd("observer", "-p", "process_rate_hz:=true"), "process_rate_hz"),
        # a misspelt own key, refused by every node
        "obs_typo": (node_cmd("observer", "-p", "scenarioo:=mu_high"), "scenarioo"),
        "plant_typo": (node_cmd("plant_sim", "-p", "scenarioo:=mu_high"), "scenarioo"),
        "rec_typo": (node_cmd("recorder", "-p", f"output:={tmp_path / 'r'}",
                              "-p", "scenarioo:=mu_high"), "scenarioo"),
        "rep_typo": (node_cmd("replay", "-p", f"bag:={bag}", "-p", "scenarioo:=mu_high"),
                     "scenarioo"),
        "can_typo": (node_cmd("can_bridge", "-p", "interface:=virtual",
                              "-p", "scenarioo:=mu_high"), "scenarioo"),
        # a misspelt key of a core group, in a node that does not use the core groups
        "rec_core_typo": (node_cmd("recorder", "-p", f"output:={tmp_path / 'r2'}",
                                   "-p", "plant.Rmm:=1.0"), "plant.Rmm"),
        "can_empty": (node_cmd("can_bridge", "-p", "interface:="), "interface"),
        "plant_scenario": (node_cmd("plant_sim", "-p", "scenario:=nope"), "scenario"),
        "rep_bag": (node_cmd("replay", "-p", f"bag:={tmp_path / 'nope'}"), "nope"),
        "params_binary": (node_cmd("observer", "--params-file", sys.executable), sys.executable),
    }
    results = _run_all(ros_env, {k: c for k, (c, _) in cases.items()}, cwd=tmp_path,
                       domains=new_domain_id)
    lines = {k: _one_line_error(results[k], key) for k, (_, key) in cases.items()}
    assert "expected a number, got 'abc'" in lines["obs_collide"]
    assert "1e+300" in lines["obs_huge"]
    assert "expected a number, got True" in lines["obs_bool"]
    assert "unknown parameter" in lines["plant_typo"] and "mu_high" in lines["plant_typo"]
    assert "Not a directory" in lines["rec_file"]
    assert not (tmp_path / "r").exists() and not (tmp_path / "r2").exists()


def test_recorder_output_removed_before_the_first_message(ros_env, tmp_path):
    """The folder vanishes under a running recorder: one line, exit 2, no traceback."""
    out = tmp_path / "gone" / "bag"
    rec = subprocess.Popen(node_cmd("recorder", "-p", f"output:={out}", "-p",
                                    "flush_period_s:=0.2"),
                           env=ros_env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                           text=True)
    pub = None
    try:
        deadline = time.monotonic() + 30
        while not out.exists() and time.monotonic() < deadline:
            time.sleep(0.05)
        assert out.exists()
        shutil.rmtree(tmp_path / "gone")
        pub = subprocess.Popen([sys.executable, str(ROSPROC), "pub", "--count", "50",
                                "--rate", "100"], env=ros_env, stdout=subprocess.DEVNULL,
                               stderr=subprocess.DEVNULL)
        _, err = rec.communicate(timeout=40)
    finally:
        stop(rec)
        if pub is not None:
            stop(pub)
    assert rec.returncode == 2, err
    assert "Traceback" not in err, err
    errors = [ln for ln in err.splitlines() if "error" in ln.lower()]
    assert len(errors) == 1 and errors[0].startswith("recorder: error: "), err
    assert "gone" in errors[0]


def _expected(cls: type, core: bool = False, group: str = "") -> dict[str, dict]:
    out = {}
    for f in fields(cls):
        meta = f.metadata
        name = f"{group}.{f.name}" if group else meta.get("ros_name", f.name)
        lo, hi = P.limits(meta, core)
        if meta["rule"] == P.NONNEGATIVE and lo is None:
            lo = 0.0
        out[name] = {"type": RULE_TYPE[meta["rule"]], "lo": lo, "hi": hi, "meta": meta}
    return out


def _check_descriptors(got: dict, expected: dict[str, dict], runtime: set[str]) -> None:
    declared = set(got["describe"]) - RCLPY_OWN
    assert declared == set(expected), declared ^ set(expected)
    for name, exp in expected.items():
        d = got["describe"][name]
        assert d["name"] == name and d["type"] == exp["type"], (name, d)
        assert d["read_only"] == (name not in runtime), (name, d)
        assert exp["meta"]["doc"] and d["description"].startswith(exp["meta"]["doc"]), (name, d)
        assert d["additional_constraints"] == exp["meta"].get("constraint", ""), (name, d)
        if exp["meta"]["unit"]:
            assert f"[{exp['meta']['unit']}]" in d["description"], (name, d)
        ranges = d["floating_point_range"] if exp["type"] == 3 else d["integer_range"]
        if exp["lo"] is None and exp["hi"] is None or exp["type"] not in (2, 3):
            assert ranges == [], (name, d)
        else:
            (lo, hi, _step), = ranges
            assert lo == (exp["lo"] if exp["lo"] is not None else
                          (-math.inf if exp["type"] == 3 else -(2**63))), (name, d)
            assert hi == (exp["hi"] if exp["hi"] is not None else
                          (math.inf if exp["type"] == 3 else 2**63 - 1)), (name, d)
        gtype, _value = got["values"][name]
        assert gtype == exp["type"], (name, gtype)
    # rclpy's own: use_sim_time is a bool and can be changed at run time
    assert got["describe"]["use_sim_time"]["type"] == 1


def test_every_parameter_described_and_changed_as_ros_does(ros_env, tmp_path, config_dir):
    params = str(config_dir / "seca_params.yaml")
    bag = str(_small_bag(tmp_path / "bag"))
    cmds = {
        # a gain given as an integer on the command line is stored as a double
        "observer": node_cmd("observer", "--params-file", params, "-p",
                             "observer.rise_k1:=30000"),
        "plant_sim": node_cmd("plant_sim", "--params-file", params, "-p", "wait_timeout_s:=60",
                              "-p", "min_subscribers:=5"),
        "recorder": node_cmd("recorder", "-p", f"output:={tmp_path / 'rec'}"),
        "replay": node_cmd("replay", "-p", f"bag:={bag}", "-p", "wait_for_subscribers_s:=60",
                           "-p", "min_subscribers:=5"),
        "can_bridge": node_cmd("can_bridge", "-p", "interface:=virtual", "-p", "channel:=pd",
                               "-p", "hardware_id:=rig_a"),
    }
    procs = {k: subprocess.Popen(c, env=ros_env, stdout=subprocess.DEVNULL,
                                 stderr=subprocess.PIPE, text=True, cwd=tmp_path)
             for k, c in cmds.items()}
    try:
        sets = [
            "/seca/observer:observer.gamma0=150",        # int -> 150.0
            "/seca/observer:observer.gamma0=abc",        # refused: a string
            "/seca/observer:observer.gamma0=true",       # refused: a bool
            "/seca/observer:observer.gamma0=5000.0",     # refused: gamma0 Ts = 5 >= 2
            "/seca/observer:observer.rise_ks=-1.0",      # refused by its rule / range
            "/seca/observer:process_rate_hz=500.0",      # refused: read-only
            "/seca/observer:use_sim_time=true",          # accepted, as rclpy allows
            "/seca/plant_sim:plant.Rm=1.0",              # refused: read-only
        ]
        client = subprocess.run(
            [sys.executable, str(CLIENT), "--timeout", "60",
             *[a for n in cmds for a in ("--node", f"/seca/{n}")],
             *[a for s in sets for a in ("--set", s)]],
            env=ros_env, capture_output=True, text=True, timeout=240)
        assert client.returncode == 0, client.stderr + client.stdout
        res = json.loads(client.stdout.strip().splitlines()[-1])
        alive = {k: p.poll() is None for k, p in procs.items()}
    finally:
        for p in procs.values():
            stop(p)
    assert all(alive.values()), ({k: p.stderr.read() for k, p in procs.items()}, alive)

    core = {}
    for group, cls in P.GROUPS.items():
        core.update(_expected(cls, core=True, group=group))
    _check_descriptors(res["/seca/observer"], {**_expected(ObserverConfig), **core},
                       set(RUNTIME_GAINS))
    _check_descriptors(res["/seca/plant_sim"], {**_expected(PlantSimConfig), **core}, set())
    _check_descriptors(res["/seca/recorder"], _expected(RecorderConfig), set())
    _check_descriptors(res["/seca/replay"], _expected(ReplayConfig), set())
    _check_descriptors(res["/seca/can_bridge"], _expected(BridgeConfig), set())

    obs = res["/seca/observer"]
    assert "sensor.sample_period < 2" in obs["describe"]["observer.gamma0"][
        "additional_constraints"]
    assert obs["values"]["observer.rise_k1"] == [TYPE["double"], 30000.0]
    assert obs["values"]["observer.gamma0"] == [TYPE["double"], 100.0]
    assert obs["values"]["plant.Rm"] == [TYPE["double"], 0.35]
    assert obs["values"]["sensor.encoder_counts"] == [TYPE["integer"], 4096]
    assert res["/seca/can_bridge"]["values"]["hardware_id"] == [TYPE["string"], "rig_a"]
    assert res["/seca/recorder"]["values"]["topics"][0] == TYPE["string_array"]

    by = {(s[0], i): s for i, s in enumerate(obs["set"])}
    results = [s for _, s in sorted(by.items(), key=lambda kv: kv[0][1])]
    g150, g_abc, g_bool, g_big, ks_neg, rate, sim = results
    assert g150[1] is True and g150[3:] == [TYPE["double"], 150.0]
    assert g_abc[1] is False and "type" in g_abc[2].lower() and g_abc[4] == 150.0
    assert g_bool[1] is False and g_bool[4] == 150.0
    assert g_big[1] is False and "observer.gamma0" in g_big[2] and "below 2" in g_big[2]
    assert g_big[4] == 150.0
    assert ks_neg[1] is False and g_big[4] == 150.0
    assert rate[1] is False and "read-only" in rate[2]
    assert sim[1] is True and sim[3:] == [TYPE["bool"], True]
    (plant_set,) = res["/seca/plant_sim"]["set"]
    assert plant_set[1] is False and "read-only" in plant_set[2]


def test_observer_uses_seca_motor_of_a_two_joint_state_live(ros_env, tmp_path):
    """Offline the bag reader picks joint seca_motor by name; live the observer does the
    same: every two-joint message is estimated (none dropped), equal to the offline
    bank on seca_motor's columns."""
    import numpy as np

    from seca_ros import topics as T
    from seca_ros.estimation.bank import EstimatorBank
    from seca_ros.nodes.diagnostics import status_name
    from seca_ros.params import load_params

    n = 600
    out = tmp_path / "probe.json"
    obs = subprocess.Popen(node_cmd("observer", "-p", "diagnostics_period_s:=0.25",
                                    "-p", "hardware_id:=rig_b"),
                           env=ros_env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                           text=True)
    probe = pub = None
    try:
        probe = subprocess.Popen(
            [sys.executable, str(HERE / "seca_probe.py"), "--out", str(out), "--topics",
             f"{T.MOTOR_STATE},{T.RISE_LOAD}", "--ready-when-published", T.RISE_LOAD,
             "--count", str(n), "--idle", "2.0", "--timeout", "60", "--diag"],
            env=ros_env, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
        assert probe.stdout.readline().strip() == "READY"
        pub = subprocess.run([sys.executable, str(ROSPROC), "pub", "--count", str(n),
                              "--rate", "1000", "--subscribers", "2", "--two-joints"],
                             env=ros_env, capture_output=True, text=True, timeout=60)
        assert pub.returncode == 0, pub.stderr
        assert probe.wait(60) == 0
    finally:
        for p in (probe, obs):
            if p is not None:
                stop(p)
    res = json.loads(out.read_text())
    state, rise = res["topics"][T.MOTOR_STATE], res["topics"][T.RISE_LOAD]
    assert len(state["stamp"]) == n and rise["stamp"] == state["stamp"]
    k = np.array([v[0] for v in state["v"]])  # the probe reads position[0] = other_joint
    assert np.all(k == -1.0)
    idx = np.arange(n)
    w = np.sin(0.02 * idx)
    ref = EstimatorBank(load_params()).run_batch(
        np.asarray(state["stamp"], np.int64), idx.astype(float), w, 0.5 + 0.1 * w)
    np.testing.assert_allclose(np.array(rise["v"])[:, 0], ref.rise_load, rtol=0, atol=1e-12)
    # the last status the probe saw (it stops at n estimates, maybe before the next one)
    assert res["diag"][status_name("observer")]["hardware_id"] == "rig_b"
    diag = res["diag"][status_name("observer")]["last"]
    assert 0 < int(diag["samples_processed"]) <= n and int(diag["dropped"]) == 0
    assert "dropped.wrong_joint_name" not in diag


def test_replay_stops_on_sigterm_mid_bag_within_a_slice(ros_env, tmp_path):
    """The one signal path, for the node that drives its own loop: a dense 1 kHz bag
    leaves no gap to spin in, and the replay still ends within a spin slice."""
    import signal

    bag = tmp_path / "long"
    with BagWriter(bag) as w:
        w.add_topic("/seca/motor/state", "sensor_msgs/msg/JointState")
        for k in range(20_000):  # 20 s at 1 kHz
            t = 1_700_000_000_000_000_000 + k * 1_000_000
            w.write(w.topics["/seca/motor/state"], t, cdr.encode_joint_state(
                t, "seca_motor", ["seca_motor"], [float(k)], [0.0], [0.0]))
    rep = subprocess.Popen(node_cmd("replay", "-p", f"bag:={bag}",
                                    "-p", "wait_for_subscribers_s:=0.0"),
                           env=ros_env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                           text=True)
    try:
        deadline = time.monotonic() + 30
        line = ""
        while "replaying" not in line and time.monotonic() < deadline:
            line = rep.stderr.readline()
        assert "replaying 20000 messages" in line, line
        time.sleep(2.0)
        rep.send_signal(signal.SIGTERM)
        t0 = time.monotonic()
        _, err = rep.communicate(timeout=10)
        took = time.monotonic() - t0
    finally:
        stop(rep)
    assert rep.returncode == 0, err
    assert "Traceback" not in err, err
    assert took < 3.0, took  # a slice (0.1 s) plus the bounded drain (2 s)
    published = [ln for ln in err.splitlines() if "published" in ln]
    assert len(published) == 1, err
    n = int(published[0].split("published ")[1].split(" ")[0])
    assert 500 < n < 20_000, published[0]


NEVER_BUILT = """
import sys, rclpy, rclpy.node
from seca_ros.nodes import runtime
from seca_ros.nodes.observer import ObserverNode
events = []
node_init, init = rclpy.node.Node.__init__, rclpy.init
def spy_node(self, *args, **kw):
    events.append("node")
    node_init(self, *args, **kw)
def spy_init(*args, **kw):
    events.append("init")
    init(*args, **kw)
rclpy.node.Node.__init__, rclpy.init = spy_node, spy_init
for extra in (["-p", "observer.gamma0:=1e300"], ["-p", f"fusion.state_file:={sys.argv[1]}"]):
    events.clear()
    code = runtime.run_node(ObserverNode, ["observer", "--ros-args", *extra], prog="observer")
    print(code, events, rclpy.ok())
"""


def test_bad_input_never_builds_a_node(ros_env, tmp_path):
    """Bad input at start never makes a half-built node: a bad value is refused before
    rclpy is initialised, a state file that cannot be used (a directory) before the
    rclpy node is built; one line each, status 2, rclpy shut down."""
    r = subprocess.run([sys.executable, "-c", NEVER_BUILT, str(tmp_path)], env=ros_env,
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stderr
    assert r.stdout.splitlines() == ["2 [] False", "2 ['init'] False"], r.stdout
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 2, r.stderr
    assert "observer.gamma0" in lines[0] and str(tmp_path) in lines[1], r.stderr


RCLPY_INIT_FAILS = """
from seca_ros.nodes import runtime
from seca_ros.nodes.observer import ObserverNode
runtime.run_node(ObserverNode, ["observer"], prog="observer", namespace="1bad")
"""


def test_a_node_whose_rclpy_init_failed_is_a_traceback_of_that_failure(ros_env):
    """rclpy's own Node.__init__ raising (a bad namespace given in code: a bug, not bad
    input) is a traceback, status 1, that ends with rclpy's exception: the teardown
    must not add one of its own."""
    r = subprocess.run([sys.executable, "-c", RCLPY_INIT_FAILS], env=ros_env,
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 1, r.stderr
    last = [ln for ln in r.stderr.splitlines() if ln and not ln.startswith(" ")][-1]
    assert last.startswith("rclpy.exceptions.InvalidNamespaceException"), r.stderr
    assert "AttributeError" not in r.stderr, r.stderr


STUCK = """
import ctypes, os, threading, time
from seca_ros.nodes.runtime import bounded
with bounded(0.2):
    pass
time.sleep(0.4)   # a cancelled bound never fires
print("past the quick step", flush=True)
threading.Timer(0.1, os.write, (1, b"a Python thread ran\\n")).start()   # unbuffered
libc = ctypes.PyDLL(None)   # its calls keep the GIL, as rclpy's destroy calls do
with bounded(0.3):
    libc.sleep(30)          # a native call that never returns, as in Fast DDS
print("never here")
"""


def test_a_stuck_teardown_step_ends_the_process_and_says_where():
    """bounded(): a step that returns cancels its bound; a native call that hangs
    holding the GIL (no Python thread runs: the timer's line never comes) ends the
    process after the bound, status 1, with the tracebacks of where it hung."""
    t0 = time.monotonic()
    r = subprocess.run([sys.executable, "-c", STUCK], capture_output=True, text=True,
                       timeout=60)
    took = time.monotonic() - t0
    assert r.returncode == 1, (r.returncode, r.stderr)
    assert r.stdout.splitlines() == ["past the quick step"], r.stdout
    assert r.stderr.startswith("Timeout (0:00:00.300000)!"), r.stderr
    assert 'File "<string>", line 11' in r.stderr, r.stderr   # the libc.sleep line
    assert took < 20, took  # well before the 30 s sleep
