"""A torque sensor on the simulated rig: the measured clutch torque of
``/seca/reference/clutch`` (SECA_MODEL.md §9: what ``seca calibrate`` fits the pack to).

Truth plus white Gaussian noise of ``sensor.reference_noise_rms`` [N m], seeded from
``sensor.noise_seed`` (its own stream, so switching it on leaves the voltage noise as it
was). Off unless ``sensor.reference_clutch`` is true.
"""

from __future__ import annotations

import numpy as np

from seca_ros.params import SensorParams

STREAM = 19              # the reference's own SeedSequence child beside the voltage noise


class ReferenceSensor:
    """Per-sample (``measure``) or whole-run (``measure_all``) readings of one seeded
    sensor; the same seed gives the same noise either way."""

    def __init__(self, sensor: SensorParams):
        self.rms = sensor.reference_noise_rms
        self._rng = np.random.default_rng(np.random.SeedSequence([sensor.noise_seed, STREAM]))

    def measure(self, clutch_torque: float) -> float:
        return float(clutch_torque + self.rms * self._rng.standard_normal())

    def measure_all(self, clutch_torque: np.ndarray) -> np.ndarray:
        tc = np.asarray(clutch_torque, float)
        return tc + self.rms * self._rng.standard_normal(len(tc))
