"""Position controller of SECA_MODEL.md §3 and the measurement model of §4."""

from __future__ import annotations

import math

import numpy as np

from seca_ros.params import ControllerParams, PlantParams, SensorParams


class PositionController:
    """PID by pole placement on J̄m s² + q s driven by p u, plus model feed-forward.

    Closed loop J̄ s³ + (q + p Kd) s² + p Kp s + p Ki matched to
    (s + a)(s² + 2ζωn s + ωn²) gives Kd = (J̄(a + 2ζωn) − q)/p,
    Kp = J̄(ωn² + 2ζωn a)/p, Ki = J̄ a ωn²/p. Feed-forward from the nominal
    model only: (J̄ θ̈ref + φ1 tanh(θ̇ref/v) + φ2 θ̇ref)/p + km θ̇ref.
    Saturation at ±u_max with conditional integration (the integrator holds
    while the output is saturated and the error would push it further).
    """

    def __init__(self, nominal: PlantParams, gains: ControllerParams, sample_period: float):
        j, p, q = nominal.J_bar, nominal.p, nominal.q
        a, z, wn = gains.pole_real, gains.zeta, gains.omega_n
        self.kd = (j * (a + 2.0 * z * wn) - q) / p
        self.kp = j * (wn * wn + 2.0 * z * wn * a) / p
        self.ki = j * a * wn * wn / p
        self._j, self._p = j, p
        self._phi1, self._phi2, self._km = nominal.fcm, nominal.sigma2m, nominal.km
        self._v = gains.ff_tanh_speed
        self._u_max = nominal.u_max
        self._ts = sample_period
        self.integral = 0.0

    def feed_forward(self, dth: float, ddth: float) -> float:
        tf = self._phi1 * math.tanh(dth / self._v) + self._phi2 * dth
        return (self._j * ddth + tf) / self._p + self._km * dth

    def __call__(self, ref: tuple[float, float, float], theta_meas: float,
                 omega_meas: float) -> float:
        th, dth, ddth = ref
        e = th - theta_meas
        de = dth - omega_meas
        base = self.feed_forward(dth, ddth) + self.kp * e + self.kd * de
        i_new = self.integral + e * self._ts
        u = base + self.ki * i_new
        if abs(u) > self._u_max and e * u > 0.0:
            u = base + self.ki * self.integral      # saturated: hold the integrator
        else:
            self.integral = i_new
        return min(max(u, -self._u_max), self._u_max)


class Encoder:
    """Quantized angle (round to the nearest count) and its backward difference."""

    def __init__(self, sensor: SensorParams):
        self.counts_per_rev = sensor.encoder_counts
        self.resolution = 2.0 * math.pi / sensor.encoder_counts
        self._ts = sensor.sample_period
        self._prev: int | None = None

    def count(self, theta: float) -> int:
        return int(round(theta / self.resolution))

    def measure(self, theta: float) -> tuple[int, float, float]:
        """(count, θ quantized [rad], ω = Δθ/Ts [rad/s]; 0 at the first sample)."""
        c = self.count(theta)
        omega = 0.0 if self._prev is None else (c - self._prev) * self.resolution / self._ts
        self._prev = c
        return c, c * self.resolution, omega


class VoltageSensor:
    """Measured voltage = applied voltage + seeded white noise of the given rms."""

    def __init__(self, sensor: SensorParams):
        self._rms = sensor.voltage_noise_rms
        self._rng = np.random.default_rng(sensor.noise_seed)

    def measure(self, u_applied: float) -> float:
        if self._rms == 0.0:
            return u_applied
        return u_applied + self._rms * float(self._rng.standard_normal())
