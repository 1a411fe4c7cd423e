"""Trust (SECA_MODEL.md §9) in real processes: the observer publishes
``fused/clutch_sigma``, takes a calibration fragment as a second ``--params-file``
(layered key by key, here ``fusion.pack_tolerance: 0.2``), warns on ``/diagnostics``
when 2σ exceeds ``sigma_warn_fraction`` of T̂c while engaged; plant_sim publishes
``reference/clutch`` (truth plus seeded noise) when ``sensor.reference_clutch`` is set.
"""

from __future__ import annotations

import json

import numpy as np
from test_plant_observer import log_of, node_cmd, probe_cmd, processes, stop

from seca_ros import topics as T
from seca_ros.estimation.bank import EstimatorBank
from seca_ros.nodes.diagnostics import WARN, status_name
from seca_ros.params import default_params_file, load_params

FAST_DIAG = ["-p", "diagnostics_period_s:=0.25"]
FRAGMENT = "/**:\n  ros__parameters:\n    fusion:\n      pack_tolerance: 0.2\n"


def test_sigma_topic_second_params_file_warn_and_reference(ros_env, tmp_path):
    frag = tmp_path / "calibration.yaml"
    frag.write_text(FRAGMENT)
    out = tmp_path / "probe.json"
    topics = [T.MOTOR_STATE, T.FUSED_CLUTCH, T.FUSED_SIGMA, T.TRUTH_CLUTCH, T.REFERENCE_CLUTCH]
    base = str(default_params_file())
    with processes(
        ros_env, tmp_path,
        observer=node_cmd("observer", "--params-file", base, "--params-file", str(frag),
                          *FAST_DIAG),
        probe=probe_cmd(out, "--topics", ",".join(topics), "--ready-when-published",
                        f"{T.FUSED_CLUTCH},{T.FUSED_SIGMA}", "--diag", "--idle", "2.0",
                        "--timeout", "60"),
        plant=node_cmd("plant_sim", "-p", "at_end:=exit", "-p", "min_subscribers:=2",
                       "-p", "sensor.reference_clutch:=true", *FAST_DIAG),
    ) as procs:
        assert procs["plant"].wait(60) == 0, log_of(tmp_path, "plant")
        assert procs["probe"].wait(30) == 0, log_of(tmp_path, "probe")
        assert stop(procs["observer"]) == 0, log_of(tmp_path, "observer")
    res = json.loads(out.read_text())
    state = res["topics"][T.MOTOR_STATE]
    n = len(state["stamp"])
    assert n == 2500
    for t in (T.FUSED_SIGMA, T.REFERENCE_CLUTCH):
        assert res["topics"][t]["stamp"] == state["stamp"], t      # one per sample, 0 lost
    # the live σ equals the offline bank's with the layered parameters, to the bit
    params = load_params([default_params_file(), frag])
    assert params.fusion.pack_tolerance == 0.2
    v = np.asarray(state["v"], float)
    est = EstimatorBank(params).run_batch(np.asarray(state["stamp"], np.int64), v[:, 0],
                                          v[:, 1], v[:, 2])
    sigma = np.array(res["topics"][T.FUSED_SIGMA]["v"])
    np.testing.assert_array_equal(sigma[:, 0], est.fused_clutch_sigma)
    np.testing.assert_array_equal(sigma[:, 1], est.fused_normal_force_sigma)
    # pack_tolerance 0.2: 2σ ≥ 2 β 0.2 F̂n ≈ 69 % of T̂c > 20 %: WARN while engaged
    obs = res["diag"][status_name("observer")]
    warned = [m for lvl, m in zip(obs["levels"], obs["messages"], strict=True)
              if lvl == WARN and "uncertain" in m]
    assert warned, obs["messages"]
    # the reference: truth plus noise of sensor.reference_noise_rms (0.5 N m)
    ref = np.array(res["topics"][T.REFERENCE_CLUTCH]["v"])[:, 0]
    truth = np.array(res["topics"][T.TRUTH_CLUTCH]["v"])[:, 0]
    noise = ref - truth
    assert 0.4 < float(np.std(noise)) < 0.6 and abs(float(np.mean(noise))) < 0.05
