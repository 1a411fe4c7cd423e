"""The motor-state source contract (seca_ros/sources): every implementation yields the
same samples as the code it wraps, in chunks of the size asked, as an iterator and a
context manager; the suffix registry picks the reader; pacing keeps the recorded
intervals (as ratios of the scheduled time, never absolute timings)."""

from __future__ import annotations

import time

import can
import numpy as np
import pytest

from seca_ros.io.can_emitter import CanEmitter
from seca_ros.io.session import write_run_bag
from seca_ros.params import load_params
from seca_ros.scenario.rig import run_scenario
from seca_ros.scenario.scenarios import get_scenario
from seca_ros.sources.bag import BagSource
from seca_ros.sources.base import MotorChunk, MotorSample
from seca_ros.sources.can import CanBusSource, CanLogSource
from seca_ros.sources.pacing import START_MARGIN_S, Paced, paced_samples
from seca_ros.sources.registry import open_source
from seca_ros.sources.simulator import SimulatorSource


@pytest.fixture(scope="module")
def nominal():
    sc = get_scenario("nominal", load_params())
    return sc, run_scenario(sc)


def _joined(chunks: list[MotorChunk]) -> MotorChunk:
    extra = {k: np.concatenate([c.extra[k] for c in chunks]) for k in chunks[0].extra}
    return MotorChunk(*(np.concatenate([getattr(c, f) for c in chunks])
                        for f in ("stamps_ns", "theta_m", "omega_m", "u_volts")), extra)


def test_simulator_source_is_the_rig_run(nominal):
    sc, run = nominal
    with SimulatorSource(sc) as source:
        chunks = list(source.chunks(700))
    assert [len(c) for c in chunks] == [700, 700, 700, 400]
    got = _joined(chunks)
    for name in ("stamps_ns", "theta_m", "omega_m", "u_volts"):
        np.testing.assert_array_equal(getattr(got, name), getattr(run, name), err_msg=name)
    np.testing.assert_array_equal(got.extra["truth_clutch"], run.clutch_torque)
    np.testing.assert_array_equal(got.extra["truth_load"], run.tau_load)
    np.testing.assert_array_equal(got.extra["truth_kiss"], run.kiss_point)
    # sample iteration: the same values, one MotorSample each, stamped t0 + k Ts
    samples = list(SimulatorSource(sc, t0_ns=5_000_000_000, truth=False))
    assert len(samples) == 2500 and isinstance(samples[0], MotorSample)
    assert samples[10] == MotorSample(5_000_000_000 + 10_000_000, float(run.theta_m[10]),
                                      float(run.omega_m[10]), float(run.u_volts[10]))


def test_bag_source_and_registry(nominal, tmp_path):
    sc, run = nominal
    write_run_bag(tmp_path / "b", run.stamps_ns, run)
    source = open_source(tmp_path / "b")
    assert isinstance(source, BagSource)
    with source:
        got = _joined(list(source.chunks(1000)))
    np.testing.assert_array_equal(got.stamps_ns, run.stamps_ns)
    np.testing.assert_array_equal(got.theta_m, run.theta_m)
    np.testing.assert_array_equal(got.extra["truth_clutch"], run.clutch_torque)
    log = tmp_path / "rig.ASC"                 # the suffix decides, in any case
    with CanEmitter(log) as em:
        for k in range(50):
            em.emit(k, 100.0 + k * 1e-3, 0.01 * k, 1.0)
    with open_source(log) as can_source:
        assert isinstance(can_source, CanLogSource)
        samples = list(can_source)
    assert len(samples) == 50 and can_source.decoder.counts["samples"] == 50
    assert [s.stamp_ns - samples[0].stamp_ns for s in samples] == [k * 1_000_000
                                                                     for k in range(50)]
    assert samples[-1].theta_m == pytest.approx(0.49, abs=2 * np.pi / 4096)


def test_can_bus_source_on_a_virtual_bus():
    """Frames sent on a python-can virtual bus come out of the source as the samples,
    in chunks; it ends after the idle timeout and shuts its bus down on close."""
    channel = f"seca_src_{time.monotonic_ns()}"
    opened = []

    def open_bus():
        opened.append(can.Bus(interface="virtual", channel=channel,
                              receive_own_messages=False))
        return opened[-1]

    tx = can.Bus(interface="virtual", channel=channel, receive_own_messages=False)
    try:
        with CanBusSource(open_bus, idle_timeout_s=1.0, flush_s=0.02) as source:
            deadline = time.monotonic() + 5.0
            while not opened and time.monotonic() < deadline:
                time.sleep(0.01)
            time.sleep(0.05)                      # the receive thread is on the bus
            em = CanEmitter(tx)
            for _target, k in Paced(range(300), lambda k: k * 1_000_000):   # 1 kHz
                em.emit(k, time.time(), 2 * np.pi * k / 4096, 0.5)
            chunks = list(source.chunks(128))
        assert sum(len(c) for c in chunks) == 300 and max(len(c) for c in chunks) <= 128
        got = _joined(chunks)
        np.testing.assert_allclose(got.theta_m, 2 * np.pi * np.arange(300) / 4096, atol=1e-12)
        # stamps from the counter (the decoder's: test/io/test_can_codec.py pins the grid;
        # on a loaded machine a late first frame re-anchors it here)
        assert np.all(np.diff(got.stamps_ns) > 0)
        assert source.dropped == 0
        with pytest.raises(can.CanError):         # closed with the source
            opened[0].recv(0)
    finally:
        tx.shutdown()


def test_paced_keeps_the_recorded_intervals():
    """200 items 1 ms apart at rate 2 take 100 ms; each is handed out at its target,
    never before, and a late one does not shift the rest (the targets are fixed from
    the start, as MessageSync's); the schedule survives a restart."""
    items = [(k * 1_000_000, k) for k in range(200)]
    paced = Paced(items, lambda it: it[0], rate=2.0)
    assert paced.time_left() == pytest.approx(0.05, abs=0.02)    # the start margin
    t_begin = time.monotonic()
    targets = []
    for target, (_t, _k) in paced:
        assert time.monotonic() >= target
        targets.append(target)
    wall = time.monotonic() - t_begin
    np.testing.assert_allclose(np.diff(targets), 0.0005, rtol=1e-6)
    assert wall >= targets[-1] - targets[0]                   # paced, not passed through
    assert paced.time_left() is None
    paced.restart()
    assert [item[1] for _i, (_target, item) in zip(range(3), paced, strict=False)] == [0, 1, 2]
    with pytest.raises(ValueError, match="rate"):
        Paced(items, lambda it: it[0], rate=0.0)


def test_paced_samples_of_a_source(nominal):
    sc, _run = nominal
    samples, times = [], []
    t0 = time.monotonic()
    for s in paced_samples(SimulatorSource(sc, truth=False), rate=25.0):
        samples.append(s)
        times.append(time.monotonic())
        if len(samples) == 250:            # 249 ms of the run at 25x: 9.96 ms
            break
    # never early: the last is due START_MARGIN_S + 9.96 ms after the first fetch (after
    # t0); a late first sample (the machine busy) is caught up, so no bound between them
    due = START_MARGIN_S + 0.249 / 25.0
    assert 1.0 <= (times[-1] - t0) / due < 10.0
    assert [s.stamp_ns for s in samples[:3]] == [0, 1_000_000, 2_000_000]
