"""End to end on ``nominal``: plant emitter -> virtual CAN bus -> can_bridge -> observer.

Processes (all with the ``ros_env`` environment, all ended in ``finally`` with
bounded waits):

- ``observer`` (the console-script module) in ``/seca_can``: it estimates from the
  CAN path only;
- ``seca_probe.py``: records the direct path ``/seca/motor/state``, the CAN path
  ``/seca_can/motor/state`` and the CAN-path estimates;
- ``can_chain_host.py``: the real ``plant_sim`` (``/seca``, frames on a python-can
  ``virtual`` channel of its own) and the real ``can_bridge`` (``/seca_can``, same
  channel) in one process, because the ``virtual`` bus connects Bus objects of one
  process only. It prints the bridge's final counts as one JSON line.

The direct path is the reference: the CAN path must carry the same samples, count
for count, on the controller's exact 1 ms grid, and the observer on the CAN path
must agree with the core's ``EstimatorBank`` run offline (see the test's docstring
for the tolerances).
"""

from __future__ import annotations

import json
import math
import os
import select
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from seca_ros.estimation.bank import EstimatorBank
from seca_ros.nodes.diagnostics import status_name
from seca_ros.params import load_params
from seca_ros.procs import stop_process

pytestmark = pytest.mark.ros

HERE = Path(__file__).resolve().parent
PROBE = HERE / "seca_probe.py"
HOST = HERE / "can_chain_host.py"
N = 2500                       # nominal: 2.5 s at 1 kHz
CAN_NS = "/seca_can"
DIRECT_STATE = "/seca/motor/state"
CAN_STATE = f"{CAN_NS}/motor/state"
CAN_RISE = f"{CAN_NS}/rise/load_torque"
CAN_PI = f"{CAN_NS}/pi/load_torque"
RAD_PER_COUNT = 2.0 * math.pi / 4096
VOLT_LSB = 1e-3                # MOTOR_VOLTAGE.Voltage resolution [V]
# The bridge's reanchor_threshold here: 1 s instead of the production 5 ms. That
# value is meant for a hardware controller, whose frames jitter only by the ±1 ms of
# software receive stamps. Here the "controller" is plant_sim's 1 ms Python timer
# and the virtual bus stamps a frame when it is sent, so the plant's pacing is the
# controller clock: measured against the counter grid, the first tick after the start
# comes ~10 ms late (the anchor), stalls add +26 ms, and with three of these tests in
# parallel on the 2-CPU machine the plant lags up to 150 ms for a few hundred ms. The
# bridge follows such a lag by design (re-anchored 4-159 times per run at 5 ms, still
# 2-9 times at 100 ms under that load), which takes its stamps off the counter grid.
# No clock drifts here, so the re-anchoring is kept out of this test; it is pinned in
# test/io/test_can_codec.py.
REANCHOR_THRESHOLD_S = 1.0
# Load-torque estimates, CAN path (1 mV voltage) vs the direct path (float voltage),
# [N m]; measured values and the reasoning in test_nominal_over_can_equals_direct_path.
TOL_PI_LOAD = 1.5e-4           # per sample; measured 3.5e-5, physics bound 7.1e-5
TOL_RISE_LOAD = 3e-2           # per sample; measured 1.08e-2 (the sgn-term chatter)
TOL_RISE_LOAD_RMS = 7.5e-3     # measured 2.5e-3
TOL_RISE_LOAD_50MS = 3e-3      # of the 50-sample means; measured 9.5e-4
MEAN_WINDOW = 50               # samples (50 ms)


def stop(p: subprocess.Popen) -> int | None:
    return stop_process(p, 5.0, 3.0, 3.0)



def wait_line(p: subprocess.Popen, expect: str, timeout: float) -> bool:
    """Whether ``p`` printed the line ``expect`` within ``timeout`` s (no blocking read)."""
    deadline = time.monotonic() + timeout
    while (left := deadline - time.monotonic()) > 0:
        ready, _, _ = select.select([p.stdout], [], [], left)
        if not ready:
            return False
        line = p.stdout.readline()  # type: ignore[union-attr]
        if not line:
            return False  # EOF: the process ended
        if line.strip() == expect:
            return True
    return False


def offline(stamps, values) -> dict[str, np.ndarray]:
    """The core's EstimatorBank over ``(θm, ωm, u)`` samples, in order."""
    v = np.asarray(values, float)
    res = EstimatorBank(load_params()).run_batch(np.asarray(stamps, np.int64),
                                                 v[:, 0], v[:, 1], v[:, 2])
    return {"rise": res.rise_load, "pi": res.pi_load}


# The "controller" here is a Python process pacing CAN frames in software: under the load
# of a full CI run it can lag (README, platform findings), which a real controller's
# crystal never does. One rerun separates that from a decoding fault, which fails every
# run. (The Kilted CI runs that re-anchored once on the first try were something else:
# the plant compiled its stepping kernel on its first sample, seconds on the fresh
# venv's cold numba cache; it is loaded when the plant is built now, and this test
# passes on the first try on a cold cache.)
@pytest.mark.flaky(reruns=1)
def test_nominal_over_can_equals_direct_path(ros_env, tmp_path):
    r"""The CAN path carries the direct path's samples exactly; the observer on it
    agrees with the core.

    Samples: the encoder count travels as an int32, so positions are equal count for
    count (both are count × 2π/4096: exact equality of the counts, |Δθ| < 1e-12);
    velocities are the same count difference over the same 1 ms (1e-9); the voltage
    is rounded to the frame's 1 mV, so |Δu| ≤ 0.5 mV (+ float rounding). Stamps: the
    bridge reconstructs them from the counter, so consecutive CAN-path stamps differ
    by exactly 1 000 000 ns, and the CAN path's offsets from its first stamp equal
    the direct path's (its anchor is a receive time, not the plant's t0).

    Estimates, CAN path vs the offline bank over the direct path's samples: the only
    input that differs is u, by the quantization error δu, |δu| ≤ 0.5 mV. The
    observers read u only through the motor torque p·u of f2, p = kt/Rm =
    0.143 N·m/V, so δu acts as a load-torque disturbance of at most p·0.5 mV =
    7.1e-5 N·m. The PI observer low-pass filters it (γ0/(s+γ0): unity DC gain, no
    overshoot), so its difference stays below 7.1e-5 N·m: measured 3.5e-5 max
    (1.1e-5 rms), bound TOL_PI_LOAD = 1.5e-4, well under 1e-3 N·m.

    RISE is different, and "well under 1e-3 N·m" per sample does not hold for it:
    its K1·sgn(e2) term is discontinuous, and e2 chatters around zero, so a sub-LSB
    change of u flips the sign on other samples and the two runs chatter out of
    phase. Each flip moves the estimate by 2·K1·Ts·Jm = 2.9e-3 N·m; the estimate's
    own sample-to-sample chatter reaches 1.1e-2 N·m on this scenario (either path).
    Measured, CAN vs direct: 1.08e-2 max, 2.5e-3 rms per sample; the out-of-phase
    chatter averages out, as 1/window: max of the 20 ms means 2.4e-3, of the 50 ms
    means 9.5e-4. Bounds ~3x those: TOL_RISE_LOAD = 3e-2, TOL_RISE_LOAD_RMS = 7.5e-3,
    TOL_RISE_LOAD_50MS = 3e-3 N·m. RISE's own error against the truth is 1.8e-2 N·m
    rms on either path (the quantization changes it by 2e-6). The numbers
    are deterministic (same scenario, same quantization): the offline bank over the
    quantized direct samples gives exactly these, and the margins only guard against
    changes of the scenario or the gains.

    The same observer over the CAN path's own samples (the offline bank over what
    the probe saw) must match to 1e-12: same samples, same code.
    """
    channel = f"seca_chain_{os.getpid()}"
    out = tmp_path / "probe.json"
    logs = {name: open(tmp_path / f"{name}.log", "w")  # noqa: SIM115 - closed in finally
            for name in ("observer", "probe", "host")}
    procs: dict[str, subprocess.Popen] = {}
    t_start = time.monotonic()
    try:
        procs["observer"] = subprocess.Popen(
            [sys.executable, "-m", "seca_ros.nodes.observer", "--ros-args",
             "-r", f"__ns:={CAN_NS}", "-p", "diagnostics_period_s:=0.25"],
            env=ros_env, stdout=logs["observer"], stderr=subprocess.STDOUT)
        procs["probe"] = subprocess.Popen(
            [sys.executable, str(PROBE), "--out", str(out),
             "--topics", ",".join((DIRECT_STATE, CAN_STATE, CAN_RISE, CAN_PI)),
             "--ready-when-published", f"{CAN_RISE},{CAN_PI}",
             "--count", str(N), "--idle", "3.0", "--timeout", "40", "--diag"],
            env=ros_env, stdout=subprocess.PIPE, stderr=logs["probe"], text=True)
        assert wait_line(procs["probe"], "READY", 30.0), "probe not ready (observer up?)"
        procs["host"] = subprocess.Popen(
            [sys.executable, str(HOST), "--channel", channel, "--bridge-ns", CAN_NS,
             "--bridge-subscribers", "2",
             "--reanchor-threshold", str(REANCHOR_THRESHOLD_S), "--ros-args",
             "-p", "scenario:=nominal", "-p", "at_end:=exit", "-p", "min_subscribers:=1",
             "-p", "can_interface:=virtual", "-p", f"can_channel:={channel}",
             "-p", "diagnostics_period_s:=0.25"],
            env=ros_env, stdout=subprocess.PIPE, stderr=logs["host"], text=True)
        try:
            host_out, _ = procs["host"].communicate(timeout=30)
        except subprocess.TimeoutExpired:
            pytest.fail("the host did not finish in 30 s")
        host_rc = procs["host"].returncode
        assert procs["probe"].wait(15) == 0
    finally:
        for p in procs.values():
            stop(p)
        for f in logs.values():
            f.close()
    elapsed = time.monotonic() - t_start
    host_log = (tmp_path / "host.log").read_text()
    assert host_rc == 0, host_log
    lines = [line for line in host_out.splitlines() if line.startswith("SUMMARY ")]
    assert len(lines) == 1, host_out + host_log
    summary = json.loads(lines[0][len("SUMMARY "):])
    res = json.loads(out.read_text())
    direct, can_path = res["topics"][DIRECT_STATE], res["topics"][CAN_STATE]

    # -- the bridge: every frame paired, nothing rejected, lost or re-anchored
    d = summary["decoder"]
    assert summary["samples_emitted"] == N and summary["can_frames_sent"] == 2 * N
    assert d["frames"] == 2 * N and d["paired"] == 2 * N and d["samples"] == N, d
    rejected = {k: v for k, v in d.items()
                if k not in ("frames", "paired", "samples") and v != 0}
    assert rejected == {}, rejected  # bad_crc, wrong_length, unpaired, lost, reanchors...
    assert summary["pending_frames"] == 0 and summary["acked"]
    bus = summary["bus"]
    assert bus["connected"] and bus["errors"] == 0 and bus["reconnects"] == 0, bus
    diag = summary["bridge_diag"]
    assert diag["samples_published"] == str(N) and diag["frames_rejected"] == "0"
    assert diag["rejected.bad_crc"] == "0" and diag["lost_samples"] == "0"

    # -- samples: same number, same counts, same velocities, voltage to the 1 mV LSB
    assert len(direct["stamp"]) == N and len(can_path["stamp"]) == N
    vd, vc = np.array(direct["v"], float), np.array(can_path["v"], float)
    counts_d = np.rint(vd[:, 0] / RAD_PER_COUNT).astype(np.int64)
    counts_c = np.rint(vc[:, 0] / RAD_PER_COUNT).astype(np.int64)
    np.testing.assert_array_equal(counts_c, counts_d)
    assert np.max(np.abs(vc[:, 0] - vd[:, 0])) < 1e-12
    np.testing.assert_allclose(vd[:, 0], counts_d * RAD_PER_COUNT, rtol=0, atol=1e-12)
    np.testing.assert_allclose(vc[:, 1], vd[:, 1], rtol=0, atol=1e-9)
    du = np.abs(vc[:, 2] - vd[:, 2])
    assert np.max(du) <= 0.5 * VOLT_LSB + 1e-9, np.max(du)
    np.testing.assert_allclose(vc[:, 2], np.rint(vd[:, 2] / VOLT_LSB) * VOLT_LSB,
                               rtol=0, atol=1e-12)

    # -- stamps: the direct path's t0 + k Ts, the CAN path's counter grid
    sd, sc = np.array(direct["stamp"], np.int64), np.array(can_path["stamp"], np.int64)
    assert np.all(np.diff(sd) == 1_000_000)
    assert np.all(np.diff(sc) == 1_000_000)
    np.testing.assert_array_equal(sc - sc[0], sd - sd[0])

    # -- estimates of the observer on the CAN path
    ref_direct = offline(sd, vd)
    ref_can = offline(sc, vc)
    measured = {}
    for key, topic, tol in (("pi", CAN_PI, TOL_PI_LOAD), ("rise", CAN_RISE, TOL_RISE_LOAD)):
        got = res["topics"][topic]
        assert got["stamp"] == can_path["stamp"], topic  # every sample once, in order
        est = np.array(got["v"], float)[:, 0]
        np.testing.assert_allclose(est, ref_can[key], rtol=0, atol=1e-12)
        diff = np.abs(est - ref_direct[key])
        kernel = np.ones(MEAN_WINDOW) / MEAN_WINDOW
        diff_mean = np.abs(np.convolve(est - ref_direct[key], kernel, "valid"))
        measured[key] = (float(np.max(diff)), float(np.sqrt(np.mean(diff**2))),
                         float(np.max(diff_mean)))
        assert measured[key][0] < tol, (key, measured[key])
    assert measured["rise"][1] < TOL_RISE_LOAD_RMS, measured["rise"]
    assert measured["rise"][2] < TOL_RISE_LOAD_50MS, measured["rise"]
    obs = res["diag"].get(status_name("observer"), {}).get("last", {})
    if obs:
        assert obs["samples_rejected"] == "0" and obs["observer_resets"] == "0", obs
    print(f"\nCAN chain: load-torque |CAN - direct| max/rms/max of 50 ms means [N m]: "
          f"pi {measured['pi'][0]:.3g}/{measured['pi'][1]:.3g}/{measured['pi'][2]:.3g}, "
          f"rise {measured['rise'][0]:.3g}/{measured['rise'][1]:.3g}/"
          f"{measured['rise'][2]:.3g}; "
          f"max |du| {np.max(du) * 1e3:.3f} mV; {elapsed:.1f} s")
    assert elapsed < 40.0
