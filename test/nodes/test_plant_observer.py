"""plant_sim, observer and ``seca demo`` as real rclpy processes over DDS on localhost.

Every process runs with the ``ros_env`` environment (loopback discovery, a domain
of the test's own) and is ended in ``finally`` with bounded waits. The watcher is
``seca_probe.py``, an independent subscriber process.
"""

from __future__ import annotations

import contextlib
import json
import select
import subprocess
import sys
from pathlib import Path

import numpy as np

from seca_ros import topics as T
from seca_ros.estimation.bank import EstimatorBank
from seca_ros.io.bag import BagReader
from seca_ros.io.cdr import decode_joint_state, decode_point_stamped, decode_wrench_stamped
from seca_ros.nodes.diagnostics import ERROR, OK, status_name
from seca_ros.params import load_params
from seca_ros.procs import stop_process as stop

HERE = Path(__file__).resolve().parent
PROBE = HERE / "seca_probe.py"
STREAMS = (T.MOTOR_STATE, *T.TRUTH_TOPICS, *T.ESTIMATE_TOPICS, *T.FUSED_TOPICS)
FAST_DIAG = ["-p", "diagnostics_period_s:=0.25"]


def node_cmd(module: str, *ros_args: str) -> list[str]:
    return [sys.executable, "-m", f"seca_ros.nodes.{module}", "--ros-args", *ros_args]


@contextlib.contextmanager
def processes(env: dict[str, str], tmp: Path, **cmds: list[str]):
    """Start named processes in order (output to tmp/<name>.log); always end them, bounded.

    A probe is waited for (its READY line, 60 s at most) before the next one starts,
    so that the plant never publishes before the probe is subscribed."""
    procs: dict[str, subprocess.Popen] = {}
    try:
        for name, cmd in cmds.items():
            log = open(tmp / f"{name}.log", "w")  # noqa: SIM115 - owned by the process
            is_probe = str(PROBE) in cmd
            procs[name] = subprocess.Popen(
                cmd, env=env, stderr=log, text=True, stdout=subprocess.PIPE if is_probe else log
            )
            if is_probe:
                ready, _, _ = select.select([procs[name].stdout], [], [], 60.0)
                assert ready and procs[name].stdout.readline().strip() == "READY", name
        yield procs
    finally:
        for p in procs.values():
            stop(p)



def log_of(tmp: Path, name: str) -> str:
    return (tmp / f"{name}.log").read_text()


def probe_cmd(out: Path, *args: str) -> list[str]:
    return [sys.executable, str(PROBE), "--out", str(out), *args]


def offline(stamps, values) -> dict[str, np.ndarray]:
    """The core's EstimatorBank over the same samples, in the same order."""
    v = np.asarray(values, float)
    res = EstimatorBank(load_params()).run_batch(
        np.asarray(stamps, np.int64), v[:, 0], v[:, 1], v[:, 2]
    )
    return {
        "rise_load": res.rise_load,
        "pi_load": res.pi_load,
        "rise_clutch": res.rise_clutch,
        "pi_clutch": res.pi_clutch,
        "rise_fn": res.rise_normal_force,
        "pi_fn": res.pi_normal_force,
        "fused_load": res.fused_load,
        "fused_clutch": res.fused_clutch,
        "fused_fn": res.fused_normal_force,
        "kiss_hat": res.kiss_hat,
        "fused_clutch_sigma": res.fused_clutch_sigma,
        "fused_fn_sigma": res.fused_normal_force_sigma,
    }


def test_10s_at_1khz_across_processes_nothing_lost_bad_gain_refused(ros_env, tmp_path):
    """10 000 samples plant -> observer -> probe: every sample once, in stamp order,
    estimates equal to the offline core's; a bad gain set mid-run is refused."""
    n = 10_000
    topics = [T.MOTOR_STATE, *T.ESTIMATE_TOPICS]
    out = tmp_path / "probe.json"
    with processes(
        ros_env,
        tmp_path,
        observer=node_cmd("observer", *FAST_DIAG),
        probe=probe_cmd(
            out,
            "--topics",
            ",".join(topics),
            "--ready-when-published",
            ",".join(T.ESTIMATE_TOPICS),
            "--diag",
            "--idle",
            "2.0",
            "--timeout",
            "60",
            "--set",
            "/seca/observer:observer.gamma0=-1",
            "--set-after",
            "3000",
        ),
        plant=node_cmd(
            "plant_sim",
            "-p",
            "scenario.duration:=10.0",
            "-p",
            "at_end:=exit",
            "-p",
            "min_subscribers:=2",
            *FAST_DIAG,
        ),
    ) as procs:
        assert procs["plant"].wait(60) == 0, log_of(tmp_path, "plant")
        assert procs["probe"].wait(30) == 0, log_of(tmp_path, "probe")
        assert stop(procs["observer"]) == 0, log_of(tmp_path, "observer")
    res = json.loads(out.read_text())
    state = res["topics"][T.MOTOR_STATE]
    stamps = np.array(state["stamp"], np.int64)
    assert len(stamps) == n  # 0 lost
    assert np.all(np.diff(stamps) == 1_000_000)  # exactly t0 + k Ts
    ref = offline(stamps, state["v"])
    for topic, key in (
        (T.RISE_LOAD, "rise_load"),
        (T.PI_LOAD, "pi_load"),
        (T.RISE_CLUTCH, "rise_clutch"),
        (T.PI_CLUTCH, "pi_clutch"),
    ):
        got = res["topics"][topic]
        assert got["stamp"] == state["stamp"], topic  # each sample once, in order
        v = np.array(got["v"])
        np.testing.assert_allclose(v[:, 0], ref[key], rtol=0, atol=1e-12)
    np.testing.assert_allclose(
        np.array(res["topics"][T.RISE_CLUTCH]["v"])[:, 1], ref["rise_fn"], rtol=1e-15, atol=1e-9
    )
    # the refused gain: a reason naming the key; the estimates above went on with the old
    # gain (they equal the offline run on the file's gamma0 over all 10 000 samples)
    assert res["set"] is not None and res["set"]["successful"] is False
    assert "observer.gamma0" in res["set"]["reason"]
    diag = res["diag"][status_name("observer")]["last"]
    assert int(diag["samples_processed"]) == n
    assert int(diag["dropped"]) == 0 and int(diag["samples_rejected"]) == 0
    assert int(diag["observer_resets"]) == 0
    assert "gamma0=100.0" in diag["gains"]
    # named as diagnostic_updater names a status; hardware_id: the namespace by default
    assert res["diag"][status_name("plant_sim")]["hardware_id"] == "seca"
    plant = res["diag"][status_name("plant_sim")]["last"]
    assert int(plant["samples_published"]) == n
    # the plant has gone: no input for longer than the 0.5 s timeout is an ERROR
    obs = res["diag"][status_name("observer")]
    assert obs["levels"][-1] == ERROR and "no motor state" in obs["messages"][-1]


def test_sim_time_faster_than_real_time_loses_nothing(ros_env, tmp_path):
    """time_mode sim at full speed: /clock published, stamps exactly k Ts from 0, every
    sample and estimate delivered (flow control on the observer's estimates)."""
    n = 6000
    out = tmp_path / "probe.json"
    topics = [T.MOTOR_STATE, T.TRUTH_CLUTCH, *T.ESTIMATE_TOPICS]
    with processes(
        ros_env, tmp_path,
        observer=node_cmd("observer", *FAST_DIAG),
        probe=probe_cmd(out, "--topics", ",".join(topics), "--ready-when-published",
                        ",".join(T.ESTIMATE_TOPICS), "--clock", "--diag", "--idle", "2.0",
                        "--timeout", "60"),
        plant=node_cmd("plant_sim", "-p", "time_mode:=sim", "-p", "speed:=0.0",
                       "-p", f"scenario.duration:={n / 1000}", "-p", "at_end:=exit",
                       "-p", "min_subscribers:=2", *FAST_DIAG),
    ) as procs:
        assert procs["plant"].wait(60) == 0, log_of(tmp_path, "plant")
        assert procs["probe"].wait(30) == 0, log_of(tmp_path, "probe")
    res = json.loads(out.read_text())
    state = res["topics"][T.MOTOR_STATE]
    assert state["stamp"] == [k * 1_000_000 for k in range(n)]
    for topic in topics:
        assert res["topics"][topic]["stamp"] == state["stamp"], topic
    recv = res["topics"][T.RISE_LOAD]["recv"]
    assert (recv[-1] - recv[0]) * 1e-9 < n / 1000                 # faster than real time
    ref = offline(state["stamp"], state["v"])
    np.testing.assert_allclose(np.array(res["topics"][T.PI_LOAD]["v"])[:, 0], ref["pi_load"],
                               rtol=0, atol=1e-12)
    assert res["clock"]["count"] > 0 and res["clock"]["last_ns"] == (n - 1) * 1_000_000
    plant = res["diag"][status_name("plant_sim")]["last"]
    assert plant["flow_control"] == "True"


def test_demo_nominal_bag_counts_and_live_equals_offline(ros_env, tmp_path):
    out = tmp_path / "demo"
    proc = subprocess.run(
        [sys.executable, "-m", "seca_ros.cli", "demo", "--out", str(out)],
        env=ros_env,
        capture_output=True,
        text=True,
        timeout=110,
    )
    assert proc.returncode == 0, proc.stderr + proc.stdout
    for name in ("estimates.csv", "estimates.png", "metrics.json"):
        assert (out / name).is_file()
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["samples"] == 2500 and metrics["scenario"] == "nominal"
    reader = BagReader(out / "bag")
    for topic in STREAMS:
        assert reader.topics[topic].count == 2500, topic
    msgs: dict[str, list] = {t: [] for t in STREAMS}
    for conn, _log, data, _pub in reader.messages(list(STREAMS)):
        topic = conn.topic
        dec = decode_joint_state if topic == T.MOTOR_STATE else decode_wrench_stamped
        msgs[topic].append(dec(data))
    state = msgs[T.MOTOR_STATE]
    stamps = [m.stamp_ns for m in state]
    assert np.all(np.diff(stamps) == 1_000_000)
    ref = offline(stamps, [(m.position[0], m.velocity[0], m.effort[0]) for m in state])
    for topic, key in (
        (T.RISE_LOAD, "rise_load"),
        (T.PI_LOAD, "pi_load"),
        (T.RISE_CLUTCH, "rise_clutch"),
        (T.PI_CLUTCH, "pi_clutch"),
        (T.FUSED_LOAD, "fused_load"),
        (T.FUSED_CLUTCH, "fused_clutch"),
        (T.FUSED_SIGMA, "fused_clutch_sigma"),
    ):
        live = sorted(msgs[topic], key=lambda m: m.stamp_ns)
        assert [m.stamp_ns for m in live] == stamps, topic
        # the same compiled step live and offline: the same bits
        np.testing.assert_array_equal([m.torque[2] for m in live], ref[key], err_msg=topic)
    fused = sorted(msgs[T.FUSED_CLUTCH], key=lambda m: m.stamp_ns)
    np.testing.assert_array_equal([m.force[2] for m in fused], ref["fused_fn"])
    sigma = sorted(msgs[T.FUSED_SIGMA], key=lambda m: m.stamp_ns)
    np.testing.assert_array_equal([m.force[2] for m in sigma], ref["fused_fn_sigma"])
    assert all(m.frame_id == "seca_clutch" for m in sigma)
    truth = sorted(msgs[T.TRUTH_CLUTCH], key=lambda m: m.stamp_ns)
    assert truth[-1].torque[2] > 150.0  # engaged: Tc near 200 N m
    assert all(m.frame_id == "seca_clutch" for m in truth)
    # the fused clutch torque against the truth, from the live topics (the target)
    tc_true = np.array([m.torque[2] for m in truth])
    tc_fused = np.array([m.torque[2] for m in fused])
    t = (np.array(stamps) - stamps[0]) * 1e-9
    eng = t >= 1.7
    assert np.sqrt(np.mean((tc_fused - tc_true)[eng] ** 2)) <= 0.04 * tc_true[-1]
    assert np.all(tc_fused[np.array([m.force[2] for m in truth]) == 0.0][:600] == 0.0)
    # latched kiss points: the plant's (one value, nominal) and the learned one (the
    # configured value at start, then the learned one: at start and on change)
    kiss = {t_: [decode_point_stamped(d) for _c, _l, d, _p in reader.messages([t_])]
            for t_ in T.KISS_TOPICS}
    assert [p.point[0] for p in kiss[T.TRUTH_KISS]] == [1.5e-3]
    learned = kiss[T.FUSED_KISS]
    assert len(learned) == 2 and learned[0].point[0] == 1.5e-3
    i = stamps.index(learned[1].stamp_ns)          # stamped with the sample it was learned at
    assert learned[1].point[0] == ref["kiss_hat"][i] != ref["kiss_hat"][i - 1]
    assert abs(learned[1].point[0] - 1.5e-3) <= 2e-5
    for t_ in T.KISS_TOPICS:
        assert "transient_local" in reader.topics[t_].qos, t_
    assert metrics["fusion"]["engagements"] == 1


def test_bad_parameter_file_one_line_error_naming_the_key(ros_env, tmp_path, config_dir):
    text = (config_dir / "seca_params.yaml").read_text()
    bad_gain = tmp_path / "bad_gain.yaml"
    bad_gain.write_text(text.replace("gamma0: 100.0", "gamma0: -5.0"))
    assert "gamma0: -5.0" in bad_gain.read_text()
    bad_rm = tmp_path / "bad_rm.yaml"
    bad_rm.write_text(text.replace("Rm: 0.35", "Rm: fast"))
    runs = {
        "observer": subprocess.Popen(
            node_cmd("observer", "--params-file", str(bad_gain)),
            env=ros_env,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        ),
        "plant_sim": subprocess.Popen(
            node_cmd("plant_sim", "--params-file", str(bad_rm)),
            env=ros_env,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        ),
        "scenario": subprocess.Popen(
            node_cmd("plant_sim", "-p", "scenario:=nope"),
            env=ros_env,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        ),
    }
    try:
        results = {k: p.communicate(timeout=60) for k, p in runs.items()}
    finally:
        for p in runs.values():
            stop(p)
    expect = {"observer": "observer.gamma0", "plant_sim": "plant.Rm", "scenario": "'nope'"}
    for name, (_stdout, stderr) in results.items():
        assert runs[name].returncode == 2, (name, stderr)
        lines = stderr.strip().splitlines()
        assert len(lines) == 1, (name, stderr)
        assert expect[name] in lines[0] and "error" in lines[0], (name, lines[0])


def test_voltage_cmd_zero_order_hold_then_timeout_zero_volts_and_error(ros_env, tmp_path):
    """External mode: 2 V held between 100 Hz commands; 50 ms after the last one 0 V + ERROR."""
    out = tmp_path / "probe.json"
    with processes(
        ros_env,
        tmp_path,
        probe=probe_cmd(
            out,
            "--topics",
            T.MOTOR_STATE,
            "--diag",
            "--cmd",
            "2.0",
            "--cmd-for",
            "0.6",
            "--idle",
            "1.0",
            "--timeout",
            "40",
        ),
        plant=node_cmd(
            "plant_sim",
            "-p",
            "control:=external",
            "-p",
            "scenario.duration:=2.0",
            "-p",
            "at_end:=hold",
            *FAST_DIAG,
        ),
    ) as procs:
        assert procs["probe"].wait(45) == 0, log_of(tmp_path, "probe")
        assert procs["plant"].poll() is None, log_of(tmp_path, "plant")  # holds at the end
    res = json.loads(out.read_text())
    state = res["topics"][T.MOTOR_STATE]
    stamps = np.array(state["stamp"], np.int64)
    u = np.array(state["v"])[:, 2]
    assert len(u) == 2000
    on = np.flatnonzero(u == 2.0)
    assert len(on) >= 400  # 0.6 s of commands, held between them
    assert np.all(u[on[0] : on[-1] + 1] == 2.0)  # one block: ZOH never dropped to 0 in between
    assert np.all(u[on[-1] + 1 :] == 0.0)  # after the timeout: exactly 0 V to the end
    # the last 2 V sample is at most 50 ms (+ scheduling slack) after the last command sent
    assert stamps[on[-1]] <= res["cmd_last_ns"] + 50_000_000 + 30_000_000
    diag = res["diag"][status_name("plant_sim")]
    levels, messages = diag["levels"], diag["messages"]
    fresh = [i for i, m in enumerate(messages) if levels[i] == OK and m.startswith("running")]
    assert fresh, messages  # OK while the commands came
    stale = [
        i
        for i in range(fresh[-1], len(levels))
        if levels[i] == ERROR and "voltage_cmd stale" in messages[i]
    ]
    assert stale, messages  # then ERROR once they stopped
    assert int(diag["last"]["cmd_timeouts"]) > 1000
    assert diag["last"]["state"] == "done"


def test_demo_errors_are_one_line_and_non_zero(ros_env, tmp_path, config_dir):
    unknown = subprocess.run([sys.executable, "-m", "seca_ros.cli", "demo", "--scenario", "nope",
                              "--out", str(tmp_path / "a")], env=ros_env, capture_output=True,
                             text=True, timeout=60)
    assert unknown.returncode == 2
    assert unknown.stderr.strip().splitlines() == [unknown.stderr.strip()]
    assert "unknown scenario 'nope'" in unknown.stderr
    # a node that fails at start (here the recorder, on a bad value in its own section)
    bad = tmp_path / "bad_recorder.yaml"
    bad.write_text((config_dir / "seca_params.yaml").read_text()
                   + "/**/recorder:\n  ros__parameters:\n    compression: bogus\n")
    failed = subprocess.run([sys.executable, "-m", "seca_ros.cli", "demo", "--params", str(bad),
                             "--out", str(tmp_path / "b")], env=ros_env, capture_output=True,
                            text=True, timeout=90)
    assert failed.returncode == 1
    lines = failed.stderr.strip().splitlines()
    assert len(lines) == 1 and "recorder exited with status 2" in lines[0], failed.stderr
    assert "compression" in lines[0]
