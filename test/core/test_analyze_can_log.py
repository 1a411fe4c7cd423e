"""`seca analyze rig.blf` (and .asc, .log) directly: the same estimates.csv and
metrics.json as `seca can-decode rig.blf --out b` then `seca analyze b`. The logs are
real python-can logs: the simulator's samples encoded into the controller's frames
and written by python-can's own writers (``can.Logger``: BLFWriter, ASCWriter,
CanutilsLogWriter), with the receive-time jitter of a software-stamped bus."""

from __future__ import annotations

import argparse
import csv
import json
import random
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from seca_ros.commands import can_decode
from seca_ros.io.can_codec import MotorCodec
from seca_ros.io.can_emitter import CanEmitter
from seca_ros.io.session import read_run as read_bag_run
from seca_ros.params import load_params
from seca_ros.scenario.scenarios import get_scenario
from seca_ros.sources.registry import read_run
from seca_ros.sources.simulator import SimulatorSource

T0_S = 1_766_246_400.0        # an epoch-like start: stamps far from zero, as on a rig
JITTER_S = 0.3e-3             # software receive stamps jitter by a fraction of a period
SUFFIXES = (".blf", ".asc", ".log")


def seca(*args: str, timeout: float = 240) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "seca_ros.cli", *args], capture_output=True,
                          text=True, timeout=timeout)


def write_log(path: Path, codec: MotorCodec | None = None) -> np.ndarray:
    """The nominal scenario's frames in a python-can log at ``path``; returns the
    simulator's quantized θm of every sample (what the decoder must give back)."""
    params = load_params()
    rng = random.Random(7)
    thetas = []
    with SimulatorSource(get_scenario("nominal", params), truth=False) as source, \
            CanEmitter(path, codec=codec, counts_per_rev=params.sensor.encoder_counts) as em:
        for k, s in enumerate(source):
            t = T0_S + k * params.sensor.sample_period + rng.uniform(0.0, JITTER_S)
            em.emit(k, t, s.theta_m, s.u_volts)
            thetas.append(s.theta_m)
    return np.array(thetas)


@pytest.fixture(scope="module")
def logs(tmp_path_factory) -> dict[str, tuple[Path, np.ndarray]]:
    root = tmp_path_factory.mktemp("canlogs")
    return {suffix: (root / f"rig{suffix}", write_log(root / f"rig{suffix}"))
            for suffix in SUFFIXES}


def _can_decode(log: Path, out: Path, *extra: str) -> None:
    parser = argparse.ArgumentParser()
    can_decode.add_arguments(parser)
    assert can_decode.run(parser.parse_args([str(log), "--out", str(out), *extra])) == 0


@pytest.mark.parametrize("suffix", SUFFIXES)
def test_can_log_reads_as_its_decoded_bag(logs, tmp_path, suffix, capsys):
    log, theta = logs[suffix]
    direct = read_run(log)
    _can_decode(log, tmp_path / "b")
    bag = read_bag_run(tmp_path / "b")
    assert len(direct.stamps_ns) == len(theta) == 2500
    # what the log holds is the simulator's run: positions exact to the count, stamps
    # on the 1 ms grid despite the jitter
    np.testing.assert_allclose(direct.theta_m, theta, rtol=0, atol=1e-12)
    assert set(np.diff(direct.stamps_ns).tolist()) == {1_000_000}
    for name in ("stamps_ns", "theta_m", "omega_m", "u_volts"):
        np.testing.assert_array_equal(getattr(direct, name), getattr(bag, name), err_msg=name)
    assert direct.invalid == bag.invalid == 0 and direct.skipped == bag.skipped
    assert set(bag.aligned) == set(direct.aligned) == set()


def test_analyze_blf_equals_can_decode_then_analyze(logs, tmp_path):
    log, _theta = logs[".blf"]
    r = seca("can-decode", str(log), "--out", str(tmp_path / "b"))
    assert r.returncode == 0, r.stderr
    via_bag, direct = tmp_path / "via_bag", tmp_path / "direct"
    r = seca("analyze", str(tmp_path / "b"), "--out", str(via_bag))
    assert r.returncode == 0, r.stderr
    r = seca("analyze", str(log), "--out", str(direct))
    assert r.returncode == 0, r.stderr
    assert r.stderr.count("seca: warning") == 0
    assert (direct / "estimates.csv").read_bytes() == (via_bag / "estimates.csv").read_bytes()
    m = json.loads((direct / "metrics.json").read_text())
    assert m == json.loads((via_bag / "metrics.json").read_text())
    assert m["samples"] == 2500 and m["rate_hz"] == pytest.approx(1000.0)
    assert m["fusion"]["engagements"] == 1                # the engagement is in the log
    assert m["fusion"]["mu_hat_engaged_mean"] == pytest.approx(0.3, rel=0.1)


def test_analyze_can_log_with_its_dbc(tmp_path):
    """``--dbc`` as in can-decode: a controller on other identifiers is decoded only
    with its DBC; without it the log holds no motor sample (one line, exit 2)."""
    text = (Path(__file__).parents[2] / "config" / "seca_motor.dbc").read_text()
    dbc = tmp_path / "node2.dbc"       # the TPDOs of CANopen node id 2
    dbc.write_text(re.sub(r"\b641\b", "642", re.sub(r"\b385\b", "386", text)))
    codec = MotorCodec(dbc)
    assert (codec.encoder_id, codec.voltage_id) == (0x182, 0x282)
    log = tmp_path / "node2.blf"
    theta = write_log(log, codec)
    run = read_run(log, dbc=dbc)
    np.testing.assert_allclose(run.theta_m, theta, rtol=0, atol=1e-12)
    r = seca("analyze", str(log), "--out", str(tmp_path / "a"))
    assert r.returncode == 2
    assert r.stderr.count("\n") == 1 and "no motor samples (ids 0x181/0x281)" in r.stderr
    r = seca("analyze", str(log), "--dbc", str(tmp_path / "missing.dbc"))
    assert r.returncode == 2 and "DBC file not found" in r.stderr


def test_campaign_of_can_logs_in_a_folder(logs, tmp_path):
    """A folder holding logs is a campaign; every format gives the same row."""
    folder = tmp_path / "logs"
    folder.mkdir()
    for suffix in (".blf", ".asc"):
        (folder / f"rig{suffix}").write_bytes(logs[suffix][0].read_bytes())
    r = seca("analyze", str(folder), "--out", str(tmp_path / "c"), "--workers", "2")
    assert r.returncode == 0, r.stderr
    with open(tmp_path / "c" / "campaign.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 2
    assert sorted(Path(r_["bag"]).name for r_ in rows) == ["rig.asc", "rig.blf"]
    assert {r_["status"] for r_ in rows} == {"ok"} and {r_["samples"] for r_ in rows} == {"2500"}
    assert rows[0]["mu_hat"] == rows[1]["mu_hat"] and float(rows[0]["mu_hat"]) > 0.2
