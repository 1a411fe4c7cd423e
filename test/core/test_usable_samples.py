"""INTERFACES.md "Nothing usable" and "Some samples skipped", and "What is one bag":
bags made with the repo's MCAP writer where some or all motor-state messages carry no
usable sample (no joint, short arrays, NaN, stamps that do not increase), a bag whose
log times run backwards, and the same bag reached under several spellings."""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from seca_ros import topics as T
from seca_ros.campaign.task import find_bags
from seca_ros.io import cdr
from seca_ros.io.bag import BagWriter
from seca_ros.io.session import write_run_bag
from seca_ros.pipeline.simulate import simulate

T0 = 1_700_000_000 * 10**9
N = 2500                      # samples of the nominal scenario (2.5 s at 1 kHz)


def seca(*args: str, timeout: float = 240):
    return subprocess.run([sys.executable, "-m", "seca_ros.cli", *args], capture_output=True,
                          text=True, timeout=timeout)


@pytest.fixture(scope="module")
def sim():
    _sc, sim, _est, _series = simulate("nominal")
    assert len(sim.stamps_ns) == N
    return sim


def _write(path: Path, sim, stamps, log_times=None, spoil=None) -> None:
    """Motor state of ``sim`` at ``stamps``; ``spoil(k)`` may return (names, pos, vel,
    eff) to replace sample k's message."""
    log_times = stamps if log_times is None else log_times
    with BagWriter(path) as bag:
        bag.add_topic(T.MOTOR_STATE, T.JOINT_STATE)
        for k in range(len(stamps)):
            msg = ([T.MOTOR_JOINT], [float(sim.theta_m[k])], [float(sim.omega_m[k])],
                   [float(sim.u_volts[k])])
            if spoil is not None:
                msg = spoil(k) or msg
            bag.write(bag.topics[T.MOTOR_STATE], int(log_times[k]),
                      cdr.encode_joint_state(int(stamps[k]), T.MOTOR_FRAME, *msg))


def _stamps() -> np.ndarray:
    return T0 + np.arange(N, dtype=np.int64) * 1_000_000


def _error_line(r) -> str:
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2, r.stderr
    assert len(lines) == 1 and "Traceback" not in r.stderr, r.stderr
    assert len(lines[0].encode()) <= 300
    return lines[0]


def test_all_nan_is_nothing_usable(sim, tmp_path):
    nan = float("nan")
    _write(tmp_path / "nan", sim, _stamps(), spoil=lambda k: ([T.MOTOR_JOINT], [nan], [nan], [nan]))
    r = seca("analyze", str(tmp_path / "nan"), "--out", str(tmp_path / "o"))
    line = _error_line(r)
    assert "nothing usable" in line and f"{N:,} non-finite" in line, line
    assert not (tmp_path / "o" / "metrics.json").exists()


def test_stamps_never_increasing_is_nothing_usable(sim, tmp_path):
    _write(tmp_path / "same", sim, np.full(N, T0, dtype=np.int64))
    r = seca("analyze", str(tmp_path / "same"), "--out", str(tmp_path / "o"))
    line = _error_line(r)
    assert "nothing usable" in line and "1 sample accepted" in line, line
    assert f"{N - 1:,} with a header stamp not after" in line, line


def test_no_joint_is_nothing_usable(sim, tmp_path):
    _write(tmp_path / "nojoint", sim, _stamps(), spoil=lambda k: (["other"], [0.0], [0.0], [0.0]))
    r = seca("analyze", str(tmp_path / "nojoint"), "--out", str(tmp_path / "o"))
    assert f"joint '{T.MOTOR_JOINT}'" in _error_line(r)


# Spoiled samples by index: each kind at its own places, with exact counts.
NO_JOINT = set(range(100, 110))                  # 10
SHORT = set(range(500, 507))                      # 7
NAN = set(range(900, 905))                        # 5
DUPLICATE = set(range(1500, 1503))                # 3: stamp equal to the previous one


def _spoil(sim):
    nan = float("nan")

    def spoil(k):
        if k in NO_JOINT:
            return (["other_joint"], [1.0], [2.0], [3.0])
        if k in SHORT:
            return ([T.MOTOR_JOINT], [float(sim.theta_m[k])], [], [])
        if k in NAN:
            return ([T.MOTOR_JOINT], [nan], [float(sim.omega_m[k])], [float(sim.u_volts[k])])
        return None
    return spoil


def _spoiled_stamps() -> np.ndarray:
    st = _stamps()
    for k in DUPLICATE:
        st[k] = st[k - 1] if k - 1 not in DUPLICATE else st[min(DUPLICATE) - 1]
    return st


def test_some_skipped_is_a_warning_with_counts(sim, tmp_path):
    _write(tmp_path / "some", sim, _spoiled_stamps(), spoil=_spoil(sim))
    r = seca("analyze", str(tmp_path / "some"), "--out", str(tmp_path / "o"))
    assert r.returncode == 0, r.stderr
    warn = [ln for ln in r.stderr.splitlines() if ln.startswith("seca: warning:")]
    assert len(warn) == 1, r.stderr
    w = warn[0]
    skipped = len(NO_JOINT) + len(SHORT) + len(NAN) + len(DUPLICATE)
    assert f"{skipped} of {N:,} motor-state messages skipped" in w, w
    for count, words in ((len(NO_JOINT), f"without joint '{T.MOTOR_JOINT}'"),
                         (len(SHORT), "with position, velocity or effort shorter than the names"),
                         (len(NAN), "non-finite"),
                         (len(DUPLICATE), "with a header stamp not after")):
        assert f"{count} {words}" in w, w
    m = json.loads((tmp_path / "o" / "metrics.json").read_text())
    assert m["samples"] == N - len(NO_JOINT) - len(SHORT)   # the messages with a sample


def test_campaign_rows_failed_and_ok_with_the_warning(sim, tmp_path):
    nan = float("nan")
    _write(tmp_path / "runs" / "a_nan", sim, _stamps(),
           spoil=lambda k: ([T.MOTOR_JOINT], [nan], [nan], [nan]))
    _write(tmp_path / "runs" / "b_some", sim, _spoiled_stamps(), spoil=_spoil(sim))
    out = tmp_path / "o"
    r = seca("analyze", str(tmp_path / "runs"), "--out", str(out), "--workers", "1")
    assert r.returncode == 2, r.stderr
    with open(out / "campaign.csv", newline="") as fh:
        rows = {Path(row["bag"]).name: row for row in csv.DictReader(fh)}
    assert rows["a_nan"]["status"] == "failed" and "nothing usable" in rows["a_nan"]["error"]
    assert rows["b_some"]["status"] == "ok" and rows["b_some"]["error"] == ""
    warn = [ln for ln in r.stderr.splitlines() if ln.startswith("seca: warning:")]
    assert len(warn) == 1 and "b_some" in warn[0] and "25 of 2,500" in warn[0], r.stderr


def test_reversed_log_times_are_estimated_in_stamp_order(sim, tmp_path):
    """Header stamps increase, log times run backwards: every sample is taken (in stamp
    order), and the estimates equal those of the same samples logged in order."""
    st = _stamps()
    _write(tmp_path / "fwd", sim, st)
    _write(tmp_path / "rev", sim, st, log_times=st[::-1].copy())
    for name in ("fwd", "rev"):
        r = seca("analyze", str(tmp_path / name), "--out", str(tmp_path / f"o_{name}"))
        assert r.returncode == 0, r.stderr
        assert "seca: warning" not in r.stderr, r.stderr
        assert "0 non-finite and 0 out-of-order/duplicate rejected" in r.stdout, r.stdout
    assert ((tmp_path / "o_rev" / "estimates.csv").read_bytes()
            == (tmp_path / "o_fwd" / "estimates.csv").read_bytes())


def test_one_bag_reached_twice_is_analysed_once(sim, tmp_path, monkeypatch):
    write_run_bag(tmp_path / "x", sim.stamps_ns + T0, sim)
    mcap = next((tmp_path / "x").glob("*.mcap"))
    (tmp_path / "link").symlink_to(tmp_path / "x")
    (tmp_path / "other").mkdir()
    (tmp_path / "other" / "y.mcap").write_bytes(mcap.read_bytes())   # a copy: its own bag
    monkeypatch.chdir(tmp_path)
    given = ["x", str(mcap), "./x", "x/", str(tmp_path / "x"), "link", "other/y.mcap",
             os.path.join("x", mcap.name)]
    assert find_bags(given) == ["x", "other/y.mcap"]
    # the first spelling wins, whichever it is
    assert find_bags([str(mcap), "x"]) == [str(mcap)]
    r = seca("analyze", "x", str(mcap), "./x", "--out", str(tmp_path / "o"))
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "o" / "metrics.json").exists()           # one bag: a single report
    assert not (tmp_path / "o" / "campaign.csv").exists()
