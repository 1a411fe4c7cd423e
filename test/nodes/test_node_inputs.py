"""Nodes and hostile inputs (issue 16): a node never blocks on a file before its signals
are handled, refuses a FIFO or a YAML bomb in one line, ends on SIGTERM whatever stage
of its start it is in, and two observers on one state file do not tear it (the second
warns and runs without persistence). Real node processes over DDS on localhost."""

from __future__ import annotations

import os
import signal
import subprocess
import time
from pathlib import Path

from test_plant_observer import log_of, node_cmd, processes, stop

from seca_ros.estimation.kiss_state import load_kiss_state, lock_path

KISS_LATE = 1.8e-3     # the kiss_late scenario's plant kiss point [m]


def _timed(cmd: list[str], env: dict[str, str]) -> tuple[subprocess.CompletedProcess, float]:
    t0 = time.perf_counter()
    r = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=120)
    return r, time.perf_counter() - t0


def _one_error_line(r: subprocess.CompletedProcess, prefix: str) -> str:
    assert r.returncode == 2, (r.returncode, r.stderr[-2000:])
    errors = [ln for ln in r.stderr.splitlines() if "error" in ln.lower()]
    assert len(errors) == 1 and errors[0].startswith(prefix), r.stderr[-2000:]
    assert len(errors[0].encode()) <= 300 and "Traceback" not in r.stderr
    return errors[0]


def test_fifo_and_bomb_inputs_of_a_node_are_one_line_at_once(ros_env, tmp_path):
    """Before: an observer with fusion.state_file on a FIFO never started and ignored
    SIGINT and SIGTERM. Now one line, exit 2, as fast as a missing file is refused."""
    fifo = tmp_path / "kiss.yaml"
    os.mkfifo(fifo)
    # the time a node takes to refuse a plainly bad value: imports, rclpy, parameters
    r, base = _timed(node_cmd("observer", "-p", "process_rate_hz:=-1.0"), ros_env)
    assert r.returncode == 2, r.stderr
    bound = 3.0 * base + 5.0          # a loaded machine: a hang is the 120 s timeout
    r, took = _timed(node_cmd("observer", "-p", f"fusion.state_file:={fifo}"), ros_env)
    assert "a FIFO, not a regular file" in _one_error_line(r, "observer: error: fusion.state")
    assert took < bound, (took, base)
    bomb = tmp_path / "bomb.yaml"
    bomb.write_text("a0: &a0 [lol, lol, lol, lol, lol, lol, lol, lol, lol]\n" + "".join(
        f"a{i}: &a{i} [{', '.join([f'*a{i - 1}'] * 9)}]\n" for i in range(1, 10)))
    for params_file, fragment in ((fifo, "a FIFO"), (bomb, "alias expansions"),
                                  (Path("/dev/zero"), "a character device")):
        r, took = _timed(node_cmd("observer", "--params-file", str(params_file)), ros_env)
        assert fragment in _one_error_line(r, "observer: error: "), params_file
        assert took < bound, (params_file, took, base)


def test_sigterm_ends_a_node_at_any_moment_of_its_start(ros_env, tmp_path):
    """SIGTERM at moments spread over the start (imports, rclpy.init, parameters, the
    numba kernel, the first spin): the node ends within 5 s each time, with no
    traceback, exit status 0 (handled) or -SIGTERM (before Python installed handlers)."""
    state = tmp_path / "kiss.yaml"
    ends = []
    for delay in (0.3, 0.8, 1.3, 1.8, 2.5, 3.5, 5.0):
        p = subprocess.Popen(node_cmd("observer", "-p", f"fusion.state_file:={state}"),
                             env=ros_env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                             text=True)
        try:
            time.sleep(delay)
            t0 = time.perf_counter()
            p.send_signal(signal.SIGTERM)
            try:
                rc = p.wait(5.0)
            except subprocess.TimeoutExpired:
                rc = None
            ends.append(time.perf_counter() - t0)
        finally:
            stop(p)
        err = p.stderr.read() if p.stderr else ""
        assert rc in (0, -signal.SIGTERM), (delay, rc, err[-2000:])
        assert "Traceback" not in err, (delay, err[-2000:])
    assert max(ends) < 5.0, ends
    assert not state.exists()                   # nothing learned, nothing written


def test_two_observers_on_one_state_file(ros_env, tmp_path):
    """The first holds the lock and keeps the learned kiss point; the second says so in
    one warning and runs without persistence, so the file is never torn."""
    state = tmp_path / "kiss.yaml"
    with processes(
        ros_env, tmp_path,
        first=node_cmd("observer", "-p", f"fusion.state_file:={state}"),
    ) as procs:
        time.sleep(3.0)                          # the first has its lock before the second
        with processes(
            ros_env, tmp_path,
            second=node_cmd("observer", "-r", "__node:=observer2",
                            "-p", f"fusion.state_file:={state}"),
            plant=node_cmd("plant_sim", "-p", "scenario:=kiss_late", "-p", "at_end:=exit",
                           "-p", "min_subscribers:=2"),
        ) as procs2:
            assert procs2["plant"].wait(90) == 0, log_of(tmp_path, "plant")
            assert stop(procs2["second"]) == 0, log_of(tmp_path, "second")
        assert stop(procs["first"]) == 0, log_of(tmp_path, "first")
    second, first = log_of(tmp_path, "second"), log_of(tmp_path, "first")
    warnings = [ln for ln in second.splitlines() if "without persistence" in ln]
    assert len(warnings) == 1 and "holds its lock" in warnings[0], second
    assert "without persistence" not in first
    assert "kiss point learned" in first and "kiss point learned" in second
    assert abs(load_kiss_state(state) - KISS_LATE) <= 2e-5     # whole, the first's
    assert lock_path(state).exists()
    assert sorted(p.name for p in tmp_path.iterdir() if p.name.startswith(".kiss")) == [
        lock_path(state).name]                  # no temporary file left beside it
