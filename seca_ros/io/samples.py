"""One motor-controller sample, and a block of them as columns: the shapes every
motor-state source yields (:mod:`seca_ros.sources`) and a bag's chunked reading
(:func:`seca_ros.io.session.iter_run_chunks`) produces. Here, below both, so that io and
the sources share one type."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True, slots=True)
class MotorSample:
    """One motor-controller sample: header stamp [ns], θm [rad], ωm [rad/s], u [V]."""

    stamp_ns: int
    theta_m: float
    omega_m: float
    u_volts: float


@dataclass
class MotorChunk:
    """Consecutive samples as columns (int64 stamps, float64 values), in source order.

    ``extra``: further columns of the same length, keyed by their ``estimates.csv``
    name (``truth_load``, ``truth_clutch``, ``reference_clutch``, ...)."""

    stamps_ns: np.ndarray
    theta_m: np.ndarray
    omega_m: np.ndarray
    u_volts: np.ndarray
    extra: dict[str, np.ndarray] = field(default_factory=dict)

    def __len__(self) -> int:
        return len(self.stamps_ns)

    def samples(self) -> Iterator[MotorSample]:
        for s, th, om, u in zip(self.stamps_ns.tolist(), self.theta_m.tolist(),
                                self.omega_m.tolist(), self.u_volts.tolist(), strict=True):
            yield MotorSample(s, th, om, u)
