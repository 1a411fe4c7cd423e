"""`seca simulate` and `seca analyze` end to end: report files per the contract,
bags read back by independent readers, determinism, and every bad input."""

from __future__ import annotations

import csv
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from mcap_ros2.writer import Writer as Ros2Writer
from rosbags.highlevel import AnyReader

from seca_ros.io.msgdefs import full_definition
from seca_ros.report.metrics import CSV_COLUMNS

NOMINAL_SAMPLES = 2500


def seca(*args: str, timeout: float = 180) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "seca_ros.cli", *args], capture_output=True,
                          text=True, timeout=timeout)


@pytest.fixture(scope="module")
def simulated(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("sim")
    r = seca("simulate", "--out", str(out), "--scenario", "nominal")
    assert r.returncode == 0, r.stderr
    return out


def _read_csv(path: Path) -> tuple[list[str], np.ndarray]:
    with open(path) as fh:
        rows = list(csv.reader(fh))
    data = np.array([[float(x) if x else math.nan for x in row] for row in rows[1:]])
    return rows[0], data


def test_simulate_report_files(simulated):
    header, data = _read_csv(simulated / "estimates.csv")
    assert header == list(CSV_COLUMNS)
    assert data.shape == (NOMINAL_SAMPLES, len(CSV_COLUMNS))
    assert data[0, 0] == 0.0 and data[-1, 0] == pytest.approx(2.499)
    m = json.loads((simulated / "metrics.json").read_text())
    assert set(m) == {"scenario", "samples", "rate_hz", "contact_time_s", "engaged_time_s",
                      "estimators", "fusion"}
    assert set(m["estimators"]) == {"rise", "pi", "fused"}
    assert {"mu_hat_engaged_mean", "mu_true", "kiss_point_m", "kiss_point_true_m",
            "engagements", "per_engagement"} <= set(m["fusion"])
    assert m["fusion"]["engagements"] == 1
    assert {"t_contact_s", "tc_peak_true", "fused_clutch_engaged_rms", "mu_hat_mean",
            "mu_true_mean", "kiss_hat_m", "kiss_true_m"} <= set(m["fusion"]["per_engagement"][0])
    assert m["samples"] == NOMINAL_SAMPLES and m["rate_hz"] == pytest.approx(1000.0)
    assert m["contact_time_s"] == pytest.approx(0.70, abs=0.02)
    assert m["engaged_time_s"] == 1.70
    for est in ("rise", "pi", "fused"):
        e = m["estimators"][est]
        assert set(e) == {"load_torque", "clutch_torque", "settling_time_s"}
        for q in ("load_torque", "clutch_torque"):
            assert set(e[q]) == {"free", "slip", "engaged"}
            for w in e[q].values():
                assert set(w) == {"rms", "max"} and 0.0 <= w["rms"] <= w["max"]
    assert m["estimators"]["rise"]["load_torque"]["free"]["rms"] <= 0.010
    png = (simulated / "estimates.png").read_bytes()
    assert png[:8] == b"\x89PNG\r\n\x1a\n" and len(png) > 50_000


def test_simulate_bag_read_by_rosbags(simulated):
    counts: dict[str, int] = {}
    first = {}
    with AnyReader([simulated / "bag"]) as reader:
        for conn, _t, raw in reader.messages():
            counts[conn.topic] = counts.get(conn.topic, 0) + 1
            if conn.topic not in first:
                first[conn.topic] = reader.deserialize(raw, conn.msgtype)
    expected = {"/seca/motor/state", "/seca/truth/load_torque", "/seca/truth/clutch",
                "/seca/rise/load_torque", "/seca/pi/load_torque", "/seca/rise/clutch",
                "/seca/pi/clutch", "/seca/fused/load_torque", "/seca/fused/clutch",
                "/seca/fused/clutch_sigma"}
    latched = {"/seca/truth/kiss_point", "/seca/fused/kiss_point"}
    assert set(counts) == expected | latched
    assert all(counts[t] == NOMINAL_SAMPLES for t in expected)
    # latched: at start and whenever the value changes (the kiss point learned once)
    assert counts["/seca/truth/kiss_point"] == 1 and counts["/seca/fused/kiss_point"] == 2
    assert first["/seca/truth/kiss_point"].point.x == pytest.approx(1.5e-3)
    assert first["/seca/fused/kiss_point"].header.frame_id == "seca_clutch"
    js = first["/seca/motor/state"]
    assert list(js.name) == ["seca_motor"] and js.header.frame_id == "seca_motor"
    assert first["/seca/truth/clutch"].header.frame_id == "seca_clutch"


def test_analyze_reproduces_simulate(simulated, tmp_path):
    r = seca("analyze", str(simulated / "bag"), "--out", str(tmp_path), "--scenario", "nominal")
    assert r.returncode == 0, r.stderr
    _, sim = _read_csv(simulated / "estimates.csv")
    _, ana = _read_csv(tmp_path / "estimates.csv")
    assert ana.shape == sim.shape
    # same samples, same compiled code: identical to the last bit (CSV is %.17g)
    assert np.array_equal(ana[:, 1:8], sim[:, 1:8])
    assert np.nanmax(np.abs(ana[:, 0] - sim[:, 0])) < 1e-12
    m_sim = json.loads((simulated / "metrics.json").read_text())
    m_ana = json.loads((tmp_path / "metrics.json").read_text())
    assert m_ana["estimators"] == m_sim["estimators"]
    assert "max |diff| 0 over 2500" in r.stdout


def _independent_bag(path: Path, joint_states: list[dict], topic_type: str | None = None):
    """A single .mcap written with mcap-ros2-support's writer, not ours."""
    with open(path, "wb") as fh:
        w = Ros2Writer(fh)
        if topic_type == "wrench":
            schema = w.register_msgdef("geometry_msgs/msg/WrenchStamped",
                                       full_definition("geometry_msgs/msg/WrenchStamped"))
        else:
            schema = w.register_msgdef("sensor_msgs/msg/JointState",
                                       full_definition("sensor_msgs/msg/JointState"))
        for i, msg in enumerate(joint_states):
            # log time = arrival order, as a recorder stamps receive times
            t = 1_700_000_000 * 10**9 + i * 1_000_000
            w.write_message("/seca/motor/state", schema, msg, log_time=t, publish_time=t,
                            sequence=i)
        w.finish()


def _js(k: int, theta: float, omega: float, u: float, name: str = "seca_motor",
        t0_s: int = 1_700_000_000) -> dict:
    ns = k * 1_000_000
    return {"header": {"stamp": {"sec": t0_s + ns // 10**9, "nanosec": ns % 10**9},
                       "frame_id": "seca_motor"},
            "name": [name] if name else [], "position": [theta] if name else [],
            "velocity": [omega] if name else [], "effort": [u] if name else []}


def test_analyze_independent_bag_without_truth(simulated, tmp_path):
    _, sim = _read_csv(simulated / "estimates.csv")
    # exact samples of the simulate bag (rosbags reads them), rewritten by mcap_ros2
    msgs = []
    with AnyReader([simulated / "bag"]) as reader:
        conns = [c for c in reader.connections if c.topic == "/seca/motor/state"]
        for k, (conn, _t, raw) in enumerate(reader.messages(connections=conns)):
            js = reader.deserialize(raw, conn.msgtype)
            msgs.append(_js(k, js.position[0], js.velocity[0], js.effort[0]))
    bag = tmp_path / "indep.mcap"
    _independent_bag(bag, msgs)
    r = seca("analyze", str(bag), "--out", str(tmp_path / "rep"))
    assert r.returncode == 0, r.stderr
    _, ana = _read_csv(tmp_path / "rep" / "estimates.csv")
    assert np.array_equal(ana[:, 4:8], sim[:, 4:8])        # same estimates as simulate
    truth = [CSV_COLUMNS.index(c) for c in CSV_COLUMNS if c.startswith("truth_")]
    fused = [CSV_COLUMNS.index(c) for c in ("fused_load", "fused_clutch", "fused_normal_force",
                                            "kiss_hat")]
    assert np.isnan(ana[:, truth]).all()                      # no truth columns
    assert np.array_equal(ana[:, fused], sim[:, fused])       # the fused estimator too
    m = json.loads((tmp_path / "rep" / "metrics.json").read_text())
    assert m["samples"] == NOMINAL_SAMPLES
    assert m["estimators"]["rise"]["load_torque"]["free"] is None
    assert m["estimators"]["pi"]["settling_time_s"] is None
    # no truth, no scenario: the fused estimator's own gate gives the engagement, its
    # contact and engaged times, and μ̂ over its engaged window (SECA_MODEL.md §7)
    fu = m["fusion"]
    assert fu["engagements"] == 1 and len(fu["per_engagement"]) == 1
    assert abs(fu["mu_hat_engaged_mean"] - 0.30) <= 0.01 and fu["mu_true"] is None
    assert 0.70 < m["contact_time_s"] < 0.75 and m["contact_time_s"] < m["engaged_time_s"]
    assert fu["per_engagement"][0]["tc_peak_true"] is None


def test_analyze_counts_nan_out_of_order_and_gaps(tmp_path):
    msgs = [_js(k, 0.001 * k, 1.0, 0.1) for k in range(300)]
    msgs[10]["velocity"] = [float("nan")]
    # swapped: 20 arrives late, and is still taken in its place (its header stamp is the
    # sample time); 30 repeats 29's stamp, and is rejected as live
    msgs[20], msgs[21] = msgs[21], msgs[20]
    msgs[30] = _js(29, 0.001 * 29, 1.0, 0.1)
    msgs = msgs[:150] + [_js(k, 0.001 * k, 1.0, 0.1) for k in range(250, 300)]  # 100 ms gap
    bag = tmp_path / "messy.mcap"
    _independent_bag(bag, msgs)
    r = seca("analyze", str(bag), "--out", str(tmp_path / "rep"))
    assert r.returncode == 0, r.stderr
    assert "1 non-finite and 1 out-of-order/duplicate rejected, 1 gap resets" in r.stdout
    assert ("seca: warning: 2 of 200 motor-state messages skipped: 1 non-finite; 1 with a "
            "header stamp not after the previous sample's") in r.stderr, r.stderr


@pytest.mark.parametrize("case, fragment", [
    ("missing", "no such bag"),
    ("textfile", "mcap"),
    ("emptydir", "bag"),
    ("wrongtype", "not sensor_msgs/msg/JointState"),
    ("nojoint", "joint 'seca_motor'"),
    ("emptyarrays", "joint 'seca_motor'"),
    ("truncated_to_nothing", "no"),
])
def test_analyze_bad_input_one_line_error(tmp_path, case, fragment):
    path = tmp_path / "bag.mcap"
    if case == "missing":
        path = tmp_path / "does_not_exist"
    elif case == "textfile":
        path.write_text("hello, not a bag\n")
    elif case == "emptydir":
        path = tmp_path / "empty"
        path.mkdir()
    elif case == "wrongtype":
        _independent_bag(path, [{"header": {"stamp": {"sec": 1, "nanosec": 0}, "frame_id": "x"},
                                 "wrench": {"force": {"x": 0.0, "y": 0.0, "z": 0.0},
                                            "torque": {"x": 0.0, "y": 0.0, "z": 1.0}}}],
                         topic_type="wrench")
    elif case == "nojoint":
        _independent_bag(path, [_js(k, 0.0, 0.0, 0.0, name="other") for k in range(5)])
    elif case == "emptyarrays":
        _independent_bag(path, [_js(k, 0.0, 0.0, 0.0, name="") for k in range(5)])
    elif case == "truncated_to_nothing":
        _independent_bag(path, [_js(k, 0.0, 0.0, 0.0) for k in range(5)])
        path.write_bytes(path.read_bytes()[:20])
    r = seca("analyze", str(path), "--out", str(tmp_path / "rep"))
    assert r.returncode != 0
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1, r.stderr
    assert lines[0].startswith("seca: error:") and fragment in lines[0], lines[0]
    assert "Traceback" not in r.stderr


def test_analyze_truncated_bag_reads_valid_chunks(simulated, tmp_path):
    src = next((simulated / "bag").glob("*.mcap")).read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(src[: int(len(src) * 0.7)])
    r = seca("analyze", str(cut), "--out", str(tmp_path / "rep"))
    assert r.returncode == 0, r.stderr
    assert "warning" in r.stderr
    m = json.loads((tmp_path / "rep" / "metrics.json").read_text())
    assert 0 < m["samples"] < NOMINAL_SAMPLES


def test_unknown_scenario_is_one_line_error(tmp_path):
    r = seca("simulate", "--scenario", "nope", "--out", str(tmp_path))
    assert r.returncode == 2 and "unknown scenario 'nope'" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1


def test_analyze_split_bag(simulated, tmp_path):
    """The run rewritten by our writer split into several files analyzes to the same numbers."""
    from seca_ros.io.bag import BagReader, BagWriter

    src = BagReader(simulated / "bag")
    split = tmp_path / "split"
    with BagWriter(split, split_duration_s=0.5) as w:
        conns = {c.topic: w.add_topic(c.topic, c.msgtype) for c in src.topics.values()}
        for c, log_t, data, pub_t in src.messages():  # the reader's order is the writer's
            w.write(conns[c.topic], log_t, data, pub_t)
    assert len(list(split.glob("*.mcap"))) == 5
    r = seca("analyze", str(split), "--out", str(tmp_path / "rep"), "--scenario", "nominal")
    assert r.returncode == 0, r.stderr
    m_sim = json.loads((simulated / "metrics.json").read_text())
    m = json.loads((tmp_path / "rep" / "metrics.json").read_text())
    assert m["samples"] == NOMINAL_SAMPLES and m["estimators"] == m_sim["estimators"]


_KILLED_WRITER = r"""
import os, signal, sys
from seca_ros.io.bag import BagReader, BagWriter
src = BagReader(sys.argv[1])
w = BagWriter(sys.argv[2], chunk_size=20_000, flush_period_s=0.01)
conns = {c.topic: w.add_topic(c.topic, c.msgtype) for c in src.topics.values()}
for i, (c, log_t, data, pub_t) in enumerate(src.messages()):
    w.write(conns[c.topic], log_t, data, pub_t)
    if i == 12_000:
        w.flush()
        os.kill(os.getpid(), signal.SIGKILL)
"""


def test_analyze_bag_of_a_killed_writer_with_and_without_reindex(simulated, tmp_path):
    killed = tmp_path / "killed"
    r = subprocess.run([sys.executable, "-c", _KILLED_WRITER, str(simulated / "bag"),
                        str(killed)], capture_output=True, text=True, timeout=120)
    assert r.returncode == -9
    assert not (killed / "metadata.yaml").exists() or "message_count" in (
        killed / "metadata.yaml").read_text()
    r = seca("analyze", str(killed), "--out", str(tmp_path / "raw"))
    assert r.returncode == 0, r.stderr
    raw = json.loads((tmp_path / "raw" / "metrics.json").read_text())
    # 12,001 messages written of 9 topics per sample (+2 latched): about 1,330 samples
    assert 1150 <= raw["samples"] <= 12_001 // 9 + 1
    r = seca("reindex", str(killed))
    assert r.returncode == 0, r.stderr
    with AnyReader([killed]) as reader:           # rosbags needs the summary back
        n_motor = sum(1 for c, _t, _r in reader.messages()
                      if c.topic == "/seca/motor/state")
    assert n_motor == raw["samples"]
    r = seca("analyze", str(killed), "--out", str(tmp_path / "fixed"))
    assert r.returncode == 0, r.stderr
    fixed = json.loads((tmp_path / "fixed" / "metrics.json").read_text())
    assert fixed == raw
