"""PI and RISE disturbance observers of SECA_MODEL.md §5 (the paper's (18)-(27)).

Simplified model (18)-(19), ``x2 = ωm``::

    J̄m ẋ2 = p u − q x2 − Tf(x2) − τL,   Tf(ω) = φ1 sgn(ω) + φ2 ω
    ẋ2 = f2(x2, u) + d,   f2 = (p u − q x2 − Tf(x2)) / J̄m,   d = −τL / J̄m

Both observers estimate d; the load torque is ``τ̂L = −J̄m d̂``.

Discretization (one ``update()`` per sample, dt = the actual interval between
sample stamps): the observer's own state is carried from sample k−1 to k by
explicit Euler with the derivative of sample k−1, i.e. with u_{k−1}, the voltage
that was held over that interval (ZOH); then the output is formed from x2_k.

The step functions are numba-compiled so that the live node (one call per
sample) and the offline analyzer (a compiled loop over all samples) run the
very same machine code; ``fastmath`` is off, so both give identical bits.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from seca_ros.params import PlantParams
from seca_ros.physics import lugre
from seca_ros.physics.lugre import LuGre

# Nominal-model vector: J̄m, p, q, φ1, φ2, then the motor's LuGre σ0m, fcm, fsm, ωms.
M_J, M_P, M_Q, M_PHI1, M_PHI2, M_S0, M_FC, M_FS, M_WS = range(9)

# PI state: z, d̂, x2_{k−1}, u_{k−1}, started flag, Tf_{k−1}.
PI_Z, PI_D, PI_X2, PI_U, PI_ON, PI_TF = range(6)
PI_STATE = 6
# RISE state: x̂2, ∫, e2(0), d̂, x2_{k−1}, u_{k−1}, started flag, last e2, Tf_{k−1}.
R_XH, R_INT, R_E0, R_D, R_X2, R_U, R_ON, R_E, R_TF = range(9)
RISE_STATE = 9


def pack_model(plant: PlantParams) -> np.ndarray:
    """Nominal model (18)-(19): J̄m = Jm + Ja/Ng², p = kt/Rm, q = kt km/Rm, φ1 = fcm, φ2 = σ2m;
    plus the nominal motor LuGre parameters for the optional friction with memory."""
    return np.array([plant.J_bar, plant.p, plant.q, plant.fcm, plant.sigma2m, plant.sigma0m,
                     plant.fcm, plant.fsm, plant.omega_ms])


@njit(cache=True)
def static_friction(x2: float, m: np.ndarray) -> float:
    """(19): Tf(ω) = φ1 sgn(ω) + φ2 ω, with sgn(0) = 0 (the paper's model)."""
    sgn = 1.0 if x2 > 0.0 else (-1.0 if x2 < 0.0 else 0.0)
    return m[M_PHI1] * sgn + m[M_PHI2] * x2


@njit(cache=True)
def motor_lugre(m: np.ndarray) -> LuGre:
    """The nominal motor LuGre (2) of the friction with memory. σ1 = 0: the σ1 ż term,
    formed from a quantized ω, would only inject noise."""
    return LuGre(m[M_FC], m[M_FS], m[M_WS], m[M_S0], 0.0, m[M_PHI2])


@njit(cache=True)
def lugre_friction(z: np.ndarray, dt: float, x2: float, m: np.ndarray) -> float:
    """Friction with memory (beyond the paper): the nominal motor LuGre (2) driven by
    the measured speed. ωk is the mean speed over the last interval, so the bristle
    state takes the exact step of ż = ω − |ω| z/g(ω) with ω = ωk frozen (it is stiff:
    |ω| σ0/fc ≈ 1e5 1/s). Tf = σ0 z + σ2 ω (:func:`motor_lugre`: no σ1 ż). At rest z
    keeps its last value, which is what carries the holding friction the static model
    cannot see."""
    fr = motor_lugre(m)
    if dt > 0.0 and x2 != 0.0:
        z[0] = lugre.bristle_step(z[0], x2, lugre.g_of(x2, fr), dt)
    return lugre.torque(z[0], 0.0, x2, fr)


@njit(cache=True)
def f2(x2: float, u: float, tf: float, m: np.ndarray) -> float:
    """(19): f2 = (p u − q x2 − Tf) / J̄m for the friction torque Tf at x2."""
    return (m[M_P] * u - m[M_Q] * x2 - tf) / m[M_J]


@njit(cache=True)
def _f2_mean(x2_prev: float, x2: float, u_prev: float, tf_prev: float, tf: float,
             m: np.ndarray) -> float:
    """Mean of f2 over the interval: trapezoid in x2, exact in u (held at u_prev, ZOH)."""
    return 0.5 * (f2(x2_prev, u_prev, tf_prev, m) + f2(x2, u_prev, tf, m))


@njit(cache=True)
def pi_step(s: np.ndarray, gamma0: float, dt: float, x2: float, u: float, tf: float,
            m: np.ndarray) -> float:
    """PI observer (21)-(22): d̂ = γ0 (x2 − z), ż = f2(x2, u) + d̂. Returns d̂."""
    if s[PI_ON] == 0.0:
        s[PI_Z] = x2                      # z(0) = x2(0): d̂(0) = 0
        s[PI_ON] = 1.0
    else:
        s[PI_Z] += dt * (_f2_mean(s[PI_X2], x2, s[PI_U], s[PI_TF], tf, m) + s[PI_D])  # (22)
    s[PI_D] = gamma0 * (x2 - s[PI_Z])                              # (21)
    s[PI_X2] = x2
    s[PI_U] = u
    s[PI_TF] = tf
    return s[PI_D]


@njit(cache=True)
def rise_step(s: np.ndarray, ks: float, alpha: float, k1: float, sign24: float, dt: float,
              x2: float, u: float, tf: float, m: np.ndarray) -> float:
    """RISE observer (24)-(27). Returns d̂.

    (24) dx̂2/dt = f2(x2, u) + d̂ (``sign24 = +1``; the paper prints −d̂,
         ``sign24 = −1`` reproduces that misprint, which diverges)
    (26) e2 = x2 − x̂2
    (27) d̂(t) = (K0+1)(e2(t) − e2(0)) + ∫0^t [(K0+1) α e2 + K1 sgn(e2)] dτ
    with x̂2(0) = 0 (Remark 1) and ks = K0 + 1.
    """
    if s[R_ON] == 0.0:
        s[R_XH] = 0.0                                             # Remark 1
        e2 = x2
        s[R_E0] = e2
        s[R_INT] = 0.0
        s[R_ON] = 1.0
    else:
        fm = _f2_mean(s[R_X2], x2, s[R_U], s[R_TF], tf, m)
        s[R_XH] += dt * (fm + sign24 * s[R_D])                      # (24)
        e2 = x2 - s[R_XH]                                           # (26)
        sgn = 1.0 if e2 > 0.0 else (-1.0 if e2 < 0.0 else 0.0)
        s[R_INT] += dt * (ks * alpha * e2 + k1 * sgn)               # (27), integral
    s[R_D] = ks * (e2 - s[R_E0]) + s[R_INT]                         # (27)
    s[R_E] = e2
    s[R_X2] = x2
    s[R_U] = u
    s[R_TF] = tf
    return s[R_D]


class PIObserver:
    """Proportional-integral disturbance observer (21)-(22); τ̂L = −J̄m d̂."""

    def __init__(self, plant: PlantParams, gamma0: float):
        self.model = pack_model(plant)
        self.gamma0 = float(gamma0)
        self.state = np.zeros(PI_STATE)

    def reset(self) -> None:
        self.state[:] = 0.0

    def update(self, dt: float, omega_m: float, u_volts: float) -> float:
        """One sample; returns the load-torque estimate τ̂L [N m]."""
        tf = static_friction(omega_m, self.model)
        d_hat = pi_step(self.state, self.gamma0, dt, omega_m, u_volts, tf, self.model)
        return -self.model[M_J] * d_hat

    @property
    def d_hat(self) -> float:
        return float(self.state[PI_D])


class RISEObserver:
    """RISE nonlinear disturbance observer (24)-(27); τ̂L = −J̄m d̂.

    ``literal_eq24=True`` integrates the paper's printed (24) with −d̂, kept only
    to show that it diverges.
    """

    def __init__(self, plant: PlantParams, ks: float, alpha: float, k1: float,
                 literal_eq24: bool = False):
        self.model = pack_model(plant)
        self.ks, self.alpha, self.k1 = float(ks), float(alpha), float(k1)
        self.sign24 = -1.0 if literal_eq24 else 1.0
        self.state = np.zeros(RISE_STATE)

    def reset(self) -> None:
        self.state[:] = 0.0

    def update(self, dt: float, omega_m: float, u_volts: float) -> float:
        """One sample; returns the load-torque estimate τ̂L [N m]."""
        tf = static_friction(omega_m, self.model)
        d_hat = rise_step(self.state, self.ks, self.alpha, self.k1, self.sign24, dt, omega_m,
                          u_volts, tf, self.model)
        return -self.model[M_J] * d_hat

    @property
    def e2(self) -> float:
        return float(self.state[R_E])


def clutch_map(plant: PlantParams, mu0: float) -> tuple[float, float]:
    """Static map (12): F̂n = Ng τ̂L / ξ(μ0), T̂c = μ0 Rc F̂n. Returns the two factors.

    Only as good as μ0: the plant's real μ enters ξ, which the map cannot know.
    """
    xi0 = plant.xi(mu0)
    fn_per_tau = plant.Ng / xi0
    return fn_per_tau, mu0 * plant.Rc * fn_per_tau


def theorem1_check(t: np.ndarray, tau_load: np.ndarray, plant: PlantParams, k1: float,
                   alpha: float = 1.0, band_hz: float = 50.0) -> dict[str, float | bool]:
    """Estimate ρ1 ≥ |ḋ|, ρ2 ≥ |d̈| from a true load-torque trajectory (d = −τL/J̄m)
    and compare with Theorem 1's K1 > ρ1 + ρ2/α.

    Raw finite differences of a sampled trajectory make d̈ explode at the contact
    kink; the band-limited figures differentiate after a zero-phase moving average
    of 1/band_hz, which is what a sampled observer can actually follow.
    """
    d = -np.asarray(tau_load, float) / plant.J_bar
    t = np.asarray(t, float)
    out: dict[str, float | bool] = {"k1": float(k1)}
    for label, sig in (("raw", d), ("band", _smooth(d, t, band_hz))):
        d1 = np.gradient(sig, t)
        d2 = np.gradient(d1, t)
        rho1, rho2 = float(np.max(np.abs(d1))), float(np.max(np.abs(d2)))
        out[f"rho1_{label}"] = rho1
        out[f"rho2_{label}"] = rho2
        out[f"satisfied_{label}"] = bool(k1 > rho1 + rho2 / alpha)
    return out


def _smooth(x: np.ndarray, t: np.ndarray, band_hz: float) -> np.ndarray:
    if len(t) < 3:
        return x
    dt = float(np.median(np.diff(t)))
    n = max(1, int(round(1.0 / (band_hz * dt))))
    if n <= 1:
        return x
    kernel = np.ones(n) / n
    pad = np.pad(x, (n, n), mode="edge")
    once = np.convolve(pad, kernel, mode="same")
    twice = np.convolve(once[::-1], kernel, mode="same")[::-1]
    return twice[n:-n]


def finite(*values: float) -> bool:
    """True if every value is a finite float (the per-sample input check)."""
    return all(math.isfinite(v) for v in values)
