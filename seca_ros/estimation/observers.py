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
Model, gains and state are named records (:mod:`~seca_ros.estimation.records`);
:class:`PIObserver` and :class:`RISEObserver` hold them, and the bank composes the two
classes from its own records, so its compiled step is their code path.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from seca_ros.estimation.records import assign, new_buffer, new_record, record
from seca_ros.params import ParamError, PlantParams
from seca_ros.physics import lugre
from seca_ros.physics.lugre import LuGre

f8 = np.float64
# Nominal model (18)-(19), then the motor's LuGre (2) for the optional friction with memory.
MODEL = np.dtype([("J_bar", f8), ("p", f8), ("q", f8), ("phi1", f8), ("phi2", f8),
                  ("sigma0", f8), ("fc", f8), ("fs", f8), ("omega_s", f8)])
# Gains: PI (21), RISE (27) with ks = K0 + 1 and the sign of d̂ in (24).
PI_GAINS = np.dtype([("gamma0", f8)])
RISE_GAINS = np.dtype([("ks", f8), ("alpha", f8), ("k1", f8), ("sign24", f8)])
# State. The values of sample k−1 carry the interval (ZOH) to sample k; ``started`` is 0
# before the first sample (the state is zero then: a fresh or a reset observer).
PI_STATE = np.dtype([("z", f8), ("d_hat", f8), ("x2_prev", f8), ("u_prev", f8),
                     ("started", f8), ("tf_prev", f8)])
RISE_STATE = np.dtype([("x2_hat", f8), ("integral", f8), ("e2_0", f8), ("d_hat", f8),
                       ("x2_prev", f8), ("u_prev", f8), ("started", f8), ("e2", f8),
                       ("tf_prev", f8)])
# The friction with memory: the motor's bristle deflection z [rad].
FRICTION_STATE = np.dtype([("z", f8)])
FRICTION_MODELS = ("static", "lugre")


def pack_model(plant: PlantParams) -> np.void:
    """Nominal model (18)-(19): J̄m = Jm + Ja/Ng², p = kt/Rm, q = kt km/Rm, φ1 = fcm, φ2 = σ2m;
    plus the nominal motor LuGre parameters for the optional friction with memory."""
    m = new_record(MODEL)
    m["J_bar"], m["p"], m["q"], m["phi1"], m["phi2"] = (plant.J_bar, plant.p, plant.q,
                                                        plant.fcm, plant.sigma2m)
    m["sigma0"], m["fc"], m["fs"], m["omega_s"] = (plant.sigma0m, plant.fcm, plant.fsm,
                                                   plant.omega_ms)
    return m


@njit(cache=True)
def static_friction(x2: float, m: np.void) -> float:
    """(19): Tf(ω) = φ1 sgn(ω) + φ2 ω, with sgn(0) = 0 (the paper's model)."""
    sgn = 1.0 if x2 > 0.0 else (-1.0 if x2 < 0.0 else 0.0)
    return m.phi1 * sgn + m.phi2 * x2


@njit(cache=True)
def motor_lugre(m: np.void) -> LuGre:
    """The nominal motor LuGre (2) of the friction with memory. σ1 = 0: the σ1 ż term,
    formed from a quantized ω, would only inject noise."""
    return LuGre(m.fc, m.fs, m.omega_s, m.sigma0, 0.0, m.phi2)


@njit(cache=True)
def lugre_friction(fr: np.void, dt: float, x2: float, m: np.void) -> float:
    """Friction with memory (beyond the paper): the nominal motor LuGre (2) driven by
    the measured speed. ωk is the mean speed over the last interval, so the bristle
    state takes the exact step of ż = ω − |ω| z/g(ω) with ω = ωk frozen (it is stiff:
    |ω| σ0/fc ≈ 1e5 1/s). Tf = σ0 z + σ2 ω (:func:`motor_lugre`: no σ1 ż). At rest z
    keeps its last value, which is what carries the holding friction the static model
    cannot see."""
    lg = motor_lugre(m)
    if dt > 0.0 and x2 != 0.0:
        fr.z = lugre.bristle_step(fr.z, x2, lugre.g_of(x2, lg), dt)
    return lugre.torque(fr.z, 0.0, x2, lg)


@njit(cache=True)
def friction(fr: np.void, with_memory: bool, dt: float, x2: float, m: np.void) -> float:
    """Tf of the nominal model at x2: the friction with memory, or the paper's (19)."""
    if with_memory:
        return lugre_friction(fr, dt, x2, m)
    return static_friction(x2, m)


@njit(cache=True)
def f2(x2: float, u: float, tf: float, m: np.void) -> float:
    """(19): f2 = (p u − q x2 − Tf) / J̄m for the friction torque Tf at x2."""
    return (m.p * u - m.q * x2 - tf) / m.J_bar


@njit(cache=True)
def _f2_mean(x2_prev: float, x2: float, u_prev: float, tf_prev: float, tf: float,
             m: np.void) -> float:
    """Mean of f2 over the interval: trapezoid in x2, exact in u (held at u_prev, ZOH)."""
    return 0.5 * (f2(x2_prev, u_prev, tf_prev, m) + f2(x2, u_prev, tf, m))


@njit(cache=True)
def pi_step(s: np.void, k: np.void, dt: float, x2: float, u: float, tf: float,
            m: np.void) -> float:
    """PI observer (21)-(22): d̂ = γ0 (x2 − z), ż = f2(x2, u) + d̂. Returns d̂."""
    if s.started == 0.0:
        s.z = x2                                                    # z(0) = x2(0): d̂(0) = 0
        s.started = 1.0
    else:
        # (22) ż = f2(x2, u) + d̂, over the interval from sample k−1
        s.z += dt * (_f2_mean(s.x2_prev, x2, s.u_prev, s.tf_prev, tf, m) + s.d_hat)
    # (21) d̂ = γ0 (x2 − z)
    s.d_hat = k.gamma0 * (x2 - s.z)
    s.x2_prev = x2
    s.u_prev = u
    s.tf_prev = tf
    return s.d_hat


@njit(cache=True)
def rise_step(s: np.void, k: np.void, dt: float, x2: float, u: float, tf: float,
              m: np.void) -> float:
    """RISE observer (24)-(27). Returns d̂.

    (24) dx̂2/dt = f2(x2, u) + d̂ (``sign24 = +1``; the paper prints −d̂,
         ``sign24 = −1`` reproduces that misprint, which diverges)
    (26) e2 = x2 − x̂2
    (27) d̂(t) = (K0+1)(e2(t) − e2(0)) + ∫0^t [(K0+1) α e2 + K1 sgn(e2)] dτ
    with x̂2(0) = 0 (Remark 1) and ks = K0 + 1.
    """
    if s.started == 0.0:
        s.x2_hat = 0.0                                              # Remark 1
        e2 = x2
        s.e2_0 = e2
        s.integral = 0.0
        s.started = 1.0
    else:
        fm = _f2_mean(s.x2_prev, x2, s.u_prev, s.tf_prev, tf, m)
        # (24) dx̂2/dt = f2(x2, u) + d̂
        s.x2_hat += dt * (fm + k.sign24 * s.d_hat)
        # (26) e2 = x2 − x̂2
        e2 = x2 - s.x2_hat
        sgn = 1.0 if e2 > 0.0 else (-1.0 if e2 < 0.0 else 0.0)
        # (27), the integral: ∫ [(K0+1) α e2 + K1 sgn(e2)] dτ
        s.integral += dt * (k.ks * k.alpha * e2 + k.k1 * sgn)
    # (27) d̂ = (K0+1)(e2 − e2(0)) + ∫
    s.d_hat = k.ks * (e2 - s.e2_0) + s.integral
    s.e2 = e2
    s.x2_prev = x2
    s.u_prev = u
    s.tf_prev = tf
    return s.d_hat


@njit(cache=True)
def restart(s: np.void) -> None:
    """Start the observer (PI or RISE) again at the next sample, as at its first: that
    sample writes every field of its state."""
    s.started = 0.0


@njit(cache=True)
def pi_update(s_buf: np.ndarray, k_buf: np.ndarray, fr_buf: np.ndarray, with_memory: bool,
              dt: float, x2: float, u: float, m_buf: np.ndarray) -> float:
    """One sample of :class:`PIObserver` (its records' buffers): τ̂L = −J̄m d̂ [N m]."""
    m = m_buf.view(MODEL)[0]
    tf = friction(fr_buf.view(FRICTION_STATE)[0], with_memory, dt, x2, m)
    return -m.J_bar * pi_step(s_buf.view(PI_STATE)[0], k_buf.view(PI_GAINS)[0], dt, x2, u,
                              tf, m)


@njit(cache=True)
def rise_update(s_buf: np.ndarray, k_buf: np.ndarray, fr_buf: np.ndarray, with_memory: bool,
                dt: float, x2: float, u: float, m_buf: np.ndarray) -> float:
    """One sample of :class:`RISEObserver` (its records' buffers): τ̂L = −J̄m d̂ [N m]."""
    m = m_buf.view(MODEL)[0]
    tf = friction(fr_buf.view(FRICTION_STATE)[0], with_memory, dt, x2, m)
    return -m.J_bar * rise_step(s_buf.view(RISE_STATE)[0], k_buf.view(RISE_GAINS)[0], dt, x2,
                                u, tf, m)


class _Observer:
    """What PI and RISE share: the nominal model, the gains, the state and the friction
    memory, each a named record (:mod:`~seca_ros.estimation.records`) in its own byte
    buffer. The bank composes observers from slices of its own buffers, so its compiled
    step and ``update()`` write the same memory through the same step functions."""

    GAINS: np.dtype
    STATE: np.dtype

    def __init__(self, plant: PlantParams, friction_model: str, buffers: dict | None) -> None:
        if friction_model not in FRICTION_MODELS:
            raise ParamError(f"observer.friction_model: one of {', '.join(FRICTION_MODELS)}, "
                             f"got {friction_model!r}")
        self.friction_model = friction_model
        self.with_memory = friction_model == "lugre"
        # ``buffers``: the bank's slices for "model", "gains", "state", "friction"; the
        # bank fills its model record itself
        own = buffers is None
        b = buffers or {}
        self._buf = {"model": b.get("model", new_buffer(MODEL)),
                     "gains": b.get("gains", new_buffer(self.GAINS)),
                     "state": b.get("state", new_buffer(self.STATE)),
                     "friction": b.get("friction", new_buffer(FRICTION_STATE))}
        self.model = record(self._buf["model"], MODEL)
        self.gains = record(self._buf["gains"], self.GAINS)
        self.state = record(self._buf["state"], self.STATE)
        self.friction = record(self._buf["friction"], FRICTION_STATE)
        if own:
            assign(self.model, pack_model(plant))

    def _args(self) -> tuple:
        b = self._buf
        return b["state"], b["gains"], b["friction"], self.with_memory

    def reset(self) -> None:
        """Forget the state and the friction memory: the next sample starts again."""
        self._buf["state"][:] = 0
        self._buf["friction"][:] = 0

    @property
    def d_hat(self) -> float:
        return float(self.state["d_hat"])


class PIObserver(_Observer):
    """Proportional-integral disturbance observer (21)-(22); τ̂L = −J̄m d̂.

    State (:data:`PI_STATE`): z and d̂, with x2, u and Tf of the last sample.
    """

    GAINS, STATE = PI_GAINS, PI_STATE

    def __init__(self, plant: PlantParams, gamma0: float, friction_model: str = "static",
                 buffers: dict | None = None) -> None:
        super().__init__(plant, friction_model, buffers)
        self.gains["gamma0"] = float(gamma0)

    def update(self, dt: float, omega_m: float, u_volts: float) -> float:
        """One sample; returns the load-torque estimate τ̂L [N m]."""
        return pi_update(*self._args(), dt, omega_m, u_volts, self._buf["model"])


class RISEObserver(_Observer):
    """RISE nonlinear disturbance observer (24)-(27); τ̂L = −J̄m d̂.

    State (:data:`RISE_STATE`): x̂2, the integral of (27), e2(0), d̂ and e2, with x2, u and
    Tf of the last sample. ``literal_eq24=True`` integrates the paper's printed (24) with
    −d̂, kept only to show that it diverges.
    """

    GAINS, STATE = RISE_GAINS, RISE_STATE

    def __init__(self, plant: PlantParams, ks: float, alpha: float, k1: float,
                 literal_eq24: bool = False, friction_model: str = "static",
                 buffers: dict | None = None) -> None:
        super().__init__(plant, friction_model, buffers)
        self.gains["ks"], self.gains["alpha"], self.gains["k1"] = (float(ks), float(alpha),
                                                                   float(k1))
        self.gains["sign24"] = -1.0 if literal_eq24 else 1.0

    def update(self, dt: float, omega_m: float, u_volts: float) -> float:
        """One sample; returns the load-torque estimate τ̂L [N m]."""
        return rise_update(*self._args(), dt, omega_m, u_volts, self._buf["model"])

    @property
    def e2(self) -> float:
        return float(self.state["e2"])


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
