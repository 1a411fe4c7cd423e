"""The simulated rig as a motor-state source: :class:`~seca_ros.scenario.rig.SimulatedRig`
on its internal position controller, sample k stamped exactly ``t0 + k·Ts`` (as
``plant_sim`` stamps it), the truth beside the measurements as ``extra`` columns.

The rig's own :class:`~seca_ros.scenario.rig.RigSample` (truth, raw count, current)
stays the simulator's internal record; what leaves this source is a
:class:`~seca_ros.sources.base.MotorChunk`."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np

from seca_ros.scenario.rig import SimulatedRig
from seca_ros.scenario.scenarios import Scenario
from seca_ros.sources.base import CHUNK_SAMPLES, MotorChunk, MotorStateSource

#: extra column (its ``estimates.csv`` name) -> the RigSample field it holds
TRUTH_COLUMNS: dict[str, str] = {
    "truth_load": "tau_load", "truth_clutch": "clutch_torque",
    "truth_normal_force": "normal_force", "truth_kiss": "kiss_point", "truth_mu": "mu",
}


class SimulatorSource(MotorStateSource):
    """A scenario run to its end, in chunks. ``t0_ns``: the stamp of sample 0 [ns];
    ``truth``: carry the truth columns (:data:`TRUTH_COLUMNS`) in ``extra``."""

    def __init__(self, scenario: Scenario, *, t0_ns: int = 0, truth: bool = True) -> None:
        self.scenario = scenario
        self.rig = SimulatedRig(scenario)
        self.t0_ns = int(t0_ns)
        self.truth = truth
        self._period_ns = int(round(scenario.sample_period * 1e9))

    def chunks(self, size: int = CHUNK_SAMPLES) -> Iterator[MotorChunk]:
        if size < 1:
            raise ValueError(f"size: must be at least 1, got {size!r}")
        rig = self.rig
        while not rig.done:
            n = min(size, rig.n_samples - rig.k)
            k0 = rig.k
            theta, omega, u = np.empty(n), np.empty(n), np.empty(n)
            truth = {name: np.empty(n) for name in TRUTH_COLUMNS} if self.truth else {}
            for i in range(n):
                r = rig.step()
                theta[i], omega[i], u[i] = r.theta_m, r.omega_m, r.u_volts
                for name, col in truth.items():
                    col[i] = getattr(r, TRUTH_COLUMNS[name])
            stamps = self.t0_ns + (k0 + np.arange(n, dtype=np.int64)) * self._period_ns
            yield MotorChunk(stamps, theta, omega, u, truth)
