"""Determinism of the replay/analysis chain, over the bag that ``seca demo`` records.

1. ``seca analyze`` of the demo bag re-estimates exactly the live estimates recorded
   in it (same samples, same code path: EstimatorBank.update live, run_batch offline).
2. The real ``replay`` executable republishes only the bag's ``/seca/motor/state``
   (raw CDR bytes, so header stamps are untouched) into a freshly started real
   ``observer`` and a real ``recorder`` (separate processes, DDS on localhost); the
   new bag holds the same samples with the same stamps and the same estimates again.
   Only motor state is replayed: the recorded estimates and truth would otherwise
   collide with the new live ones on the same topics.

Every process runs with the ``ros_env`` environment and is ended in ``finally``
(SIGINT, bounded wait, SIGTERM, SIGKILL); every wait is bounded.
"""

from __future__ import annotations

import re
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from seca_ros import topics as T
from seca_ros.estimation.bank import EstimatorBank
from seca_ros.io.session import read_run
from seca_ros.nodes.diagnostics import status_name
from seca_ros.params import load_params
from seca_ros.procs import stop_process as stop

pytestmark = pytest.mark.ros

REPO = Path(__file__).resolve().parents[2]
CONFIG = REPO / "config"
N = 2500                      # samples of the nominal scenario (2.5 s at 1 kHz)
KEYS = ("rise_load", "pi_load", "rise_clutch", "pi_clutch")
ATOL = 1e-12
FAST_DIAG = ["-p", "diagnostics_period_s:=0.25"]
STREAMS = (T.MOTOR_STATE, *T.ESTIMATE_TOPICS)
_DEMO: dict[str, Path] = {}   # the demo's report directory, shared by both tests


def seca_cmd(*args: str) -> list[str]:
    return [sys.executable, "-m", "seca_ros.cli", *args]


def node_cmd(name: str, *ros_args: str) -> list[str]:
    """The installed console script of a node (beside this interpreter), else its module."""
    script = Path(sys.executable).with_name(name)
    exe = [str(script)] if script.is_file() else [sys.executable, "-m", f"seca_ros.nodes.{name}"]
    return [*exe, "--ros-args", *ros_args]



def demo_out(env: dict[str, str], tmp_path_factory) -> Path:
    """``seca demo --out DIR`` (nominal), run once per module with the calling test's env."""
    if "out" not in _DEMO:
        out = tmp_path_factory.mktemp("chain") / "demo"
        proc = subprocess.run(seca_cmd("demo", "--out", str(out)), env=env,
                              capture_output=True, text=True, timeout=90)
        assert proc.returncode == 0, proc.stderr[-3000:] + proc.stdout[-3000:]
        _DEMO["out"] = out
    return _DEMO["out"]


def live_estimates(bag: Path):
    run = read_run(bag)
    assert len(run.stamps_ns) == N
    for key in KEYS:
        v = run.get(key)
        assert v is not None and np.isfinite(v).all(), f"{bag}: {key} missing for some samples"
    return run


def estimates(src) -> dict[str, np.ndarray]:
    """The four estimates of a RunData (recorded) or a BatchResult (computed)."""
    return {k: src.get(k) if hasattr(src, "get") else getattr(src, k) for k in KEYS}


def max_diffs(a, b) -> dict[str, float]:
    ea, eb = estimates(a), estimates(b)
    return {k: float(np.max(np.abs(ea[k] - eb[k]))) for k in KEYS}


def test_analyze_reproduces_the_live_estimates_of_the_demo_bag(ros_env, tmp_path,
                                                               tmp_path_factory):
    demo = demo_out(ros_env, tmp_path_factory)
    ana = tmp_path / "ana"
    proc = subprocess.run(seca_cmd("analyze", str(demo / "bag"), "--out", str(ana)),
                          env=ros_env, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr + proc.stdout
    live = live_estimates(demo / "bag")
    assert np.all(np.diff(live.stamps_ns) == 1_000_000)

    # the analyzer's own check line, for the two load estimates it prints
    found = dict(re.findall(r"recorded live (\w+) vs re-estimated: max \|diff\| (\S+) "
                            rf"over {N} samples", proc.stdout))
    assert set(found) == {"rise_load", "pi_load"}, proc.stdout
    assert all(float(v) <= ATOL for v in found.values()), found

    # the same code path in this process: read_run + EstimatorBank.run_batch
    est = EstimatorBank(load_params()).run_batch(live.stamps_ns, live.theta_m, live.omega_m,
                                                 live.u_volts)
    assert est.counts == {"nonfinite": 0, "out_of_order": 0, "resets": 0}
    diffs = max_diffs(live, est)
    print(f"live vs run_batch max |diff|: {diffs}")
    assert all(d <= ATOL for d in diffs.values()), diffs

    # and what analyze wrote: 15 significant digits, so 1e-12 plus the last digit's rounding
    csv = np.genfromtxt(ana / "estimates.csv", delimiter=",", names=True)
    assert len(csv) == N
    np.testing.assert_allclose(csv["t"], (live.stamps_ns - live.stamps_ns[0]) * 1e-9,
                               rtol=0, atol=1e-12)
    for key in KEYS:
        np.testing.assert_allclose(csv[key], live.get(key), rtol=5e-15, atol=ATOL, err_msg=key)


def test_replay_into_live_observer_and_recorder_reproduces_the_live_estimates(
        ros_env, tmp_path, tmp_path_factory):
    from seca_ros.commands.demo import DiagnosticsWatch

    demo_bag = demo_out(ros_env, tmp_path_factory) / "bag"
    new_bag = tmp_path / "replayed"
    logs: list = []
    procs: dict[str, subprocess.Popen] = {}

    def start(name: str, cmd: list[str]) -> None:
        log = open(tmp_path / f"{name}.log", "w")  # noqa: SIM115 - closed in finally
        logs.append(log)
        procs[name] = subprocess.Popen(cmd, env=ros_env, stdout=log, stderr=subprocess.STDOUT)

    def log_of(name: str) -> str:
        return (tmp_path / f"{name}.log").read_text()[-3000:]

    def wait_for(cond, timeout: float, what: str, may_end: tuple[str, ...] = ()) -> None:
        end = time.monotonic() + timeout
        while not cond():
            for name, p in procs.items():
                if p.poll() is not None and (p.returncode != 0 or name not in may_end):
                    pytest.fail(f"{name} exited with {p.returncode}: {log_of(name)}")
            assert time.monotonic() < end, f"timed out after {timeout} s waiting for {what}"
            watch.spin(0.1)

    watch = DiagnosticsWatch()  # this process's node, on the test's domain (ros_env)
    try:
        start("recorder", node_cmd("recorder", "--params-file", str(CONFIG / "recorder.yaml"),
                                   "-p", f"output:={new_bag}", *FAST_DIAG))
        start("observer", node_cmd("observer", "--params-file",
                                   str(CONFIG / "seca_params.yaml"), *FAST_DIAG))
        # the recorder matched the observer's four estimate publishers (as seca demo waits)
        wait_for(lambda: watch.get(status_name("observer"), "estimate_subscribers") >= 1, 40,
                 "the recorder to match the observer's estimates")
        # the replay itself waits until observer and recorder both match motor/state
        start("replay", node_cmd("replay", "-p", f"bag:={demo_bag}",
                                 "-p", f"topics:=['{T.MOTOR_STATE}']",
                                 "-p", "min_subscribers:=2", "-p", "wait_for_subscribers_s:=30.0"))
        wait_for(lambda: procs["replay"].poll() is not None, 45, "the replay to finish",
                 may_end=("replay",))
        assert procs["replay"].returncode == 0, log_of("replay")
        replay_log = log_of("replay")
        assert f"replaying {N} messages on 1 topics" in replay_log, replay_log
        assert "starting without subscribers" not in replay_log, replay_log
        assert f"published {N} messages" in replay_log, replay_log

        def drained() -> bool:
            return all(watch.get(status_name("recorder"), f"{t}.messages") >= N for t in STREAMS)

        wait_for(drained, 15, "the recorder to have every sample and estimate",
                 may_end=("replay",))
        wait_for(lambda: watch.get(status_name("observer"), "samples_processed") >= N, 5,
                 "the observer's final diagnostics", may_end=("replay",))
        assert stop(procs["recorder"]) == 0, log_of("recorder")   # SIGINT closes the bag
        assert stop(procs["observer"]) == 0, log_of("observer")
        obs_diag = watch.values.get(status_name("observer"), {})
    finally:
        for p in reversed(procs.values()):
            stop(p)
        watch.close()
        for log in logs:
            log.close()

    assert int(obs_diag["samples_processed"]) == N, obs_diag
    assert int(obs_diag["samples_rejected"]) == 0 and int(obs_diag["observer_resets"]) == 0
    assert (new_bag / "metadata.yaml").is_file()
    demo, new = live_estimates(demo_bag), live_estimates(new_bag)
    # the same samples, stamps preserved bit for bit by the raw-bytes republish
    np.testing.assert_array_equal(new.stamps_ns, demo.stamps_ns)
    for col in ("theta_m", "omega_m", "u_volts"):
        np.testing.assert_array_equal(getattr(new, col), getattr(demo, col), err_msg=col)
    assert new.get("truth_load") is None and new.get("truth_clutch") is None  # not replayed
    diffs = max_diffs(new, demo)
    print(f"replayed live vs demo live max |diff|: {diffs}")
    assert all(d <= ATOL for d in diffs.values()), diffs
    for key in ("rise_normal_force", "pi_normal_force"):
        np.testing.assert_allclose(new.get(key), demo.get(key), rtol=1e-15, atol=1e-9,
                                   err_msg=key)
