"""The simulated rig: plant + position controller + measurement, one sample at a time.

Sample k is taken at t_k = k Ts: the encoder and the truth are read at t_k, the
controller computes u_k from them, and u_k is held over [t_k, t_k+1) (ZOH).
The sample carries the *measured* u_k, as the motor controller reports it.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, fields

import numpy as np

from seca_ros.physics.plant import SecaPlant
from seca_ros.scenario.controller import Encoder, PositionController, VoltageSensor
from seca_ros.scenario.scenarios import Scenario


@dataclass(frozen=True, slots=True)
class RigSample:
    k: int
    t: float                # k Ts [s]
    theta_m: float          # quantized motor angle [rad]
    omega_m: float          # backward difference of theta_m [rad/s]
    u_volts: float          # measured applied voltage [V]
    encoder_count: int
    tau_load: float         # truth: Ta/Ng [N m]
    clutch_torque: float    # truth: mu Rc Fn [N m]
    normal_force: float     # truth [N]
    current: float          # truth [A]
    u_applied: float        # the voltage really applied (before measurement noise) [V]
    kiss_point: float = 0.0  # truth: the plant's kiss point now [m of plate travel]
    mu: float = 0.0          # truth: the plant's μ now


class SimulatedRig:
    def __init__(self, scenario: Scenario):
        self.scenario = scenario
        tp, nom = scenario.true_params, scenario.nominal_params
        self.sample_period = scenario.sample_period
        self.n_samples = scenario.n_samples
        self.plant = SecaPlant(tp.plant, tp.simulation.internal_rate_hz)
        self.profile = scenario.profile()
        self.controller = PositionController(nom.plant, nom.controller, self.sample_period)
        self.encoder = Encoder(tp.sensor)
        self.voltmeter = VoltageSensor(tp.sensor)
        self.k = 0

    @property
    def done(self) -> bool:
        return self.k >= self.n_samples

    def step(self, u_command: float | None = None) -> RigSample:
        """Take sample k, apply u_k over one period; None: the internal controller."""
        t = self.k * self.sample_period
        if self.scenario.condition is not None:
            self.plant.set_condition(*self.scenario.plant_condition(t))
        count, theta_q, omega = self.encoder.measure(self.plant.theta_m)
        truth = self.plant.outputs()
        if u_command is None:
            u = self.controller(self.profile(t), theta_q, omega)
        else:
            u_max = self.plant.params.u_max
            u = min(max(float(u_command), -u_max), u_max)
        sample = RigSample(self.k, t, theta_q, omega, self.voltmeter.measure(u), count,
                           truth.tau_load, truth.clutch_torque, truth.normal_force,
                           truth.current, u, self.plant.x_kiss, self.plant.mu)
        self.plant.advance(u, self.sample_period)
        self.k += 1
        return sample


@dataclass
class ScenarioRun:
    """A whole simulated run as columns; stamps are k Ts in integer nanoseconds."""

    stamps_ns: np.ndarray
    t: np.ndarray
    theta_m: np.ndarray
    omega_m: np.ndarray
    u_volts: np.ndarray
    encoder_count: np.ndarray
    tau_load: np.ndarray
    clutch_torque: np.ndarray
    normal_force: np.ndarray
    current: np.ndarray
    u_applied: np.ndarray
    kiss_point: np.ndarray | None = None
    mu: np.ndarray | None = None


_COLUMNS = ("t", "theta_m", "omega_m", "u_volts", "encoder_count", "tau_load",
            "clutch_torque", "normal_force", "current", "u_applied", "kiss_point", "mu")


CHUNK_SAMPLES = 4_096           # samples per chunk of iter_scenario (io.session's size)


def iter_scenario(scenario: Scenario, size: int = CHUNK_SAMPLES) -> Iterator[ScenarioRun]:
    """Run the scenario to its end on the internal controller, ``size`` samples at a
    time: each chunk a ScenarioRun of consecutive samples (stamps k Ts in integer
    nanoseconds, t = k Ts from the run's start), in memory that does not grow with the
    run's length."""
    rig = SimulatedRig(scenario)
    ts_ns = int(round(scenario.sample_period * 1e9))
    while not rig.done:
        k0 = rig.k
        n = min(int(size), rig.n_samples - k0)
        # Columns filled as the run goes: 8 bytes a value, not a Python object per sample
        # (a list of samples cost about 0.4 kB each).
        cols = {name: np.empty(n, dtype=np.int64 if name == "encoder_count" else float)
                for name in _COLUMNS}
        for k in range(n):
            r = rig.step()
            for name, col in cols.items():
                col[k] = getattr(r, name)
        yield ScenarioRun((k0 + np.arange(n, dtype=np.int64)) * ts_ns,
                          *(cols[c] for c in _COLUMNS))


def run_scenario(scenario: Scenario) -> ScenarioRun:
    """Run the scenario to its end on the internal controller: the whole run in memory
    (:func:`iter_scenario` joined)."""
    parts = list(iter_scenario(scenario))
    return ScenarioRun(*(np.concatenate([getattr(p, f.name) for p in parts])
                         for f in fields(ScenarioRun)))
