"""Full 7-state SECA plant of SECA_MODEL.md §1 and its fixed-step integrator.

State vector ``x = [i, theta_m, omega_m, z_m, theta_a, omega_a, z_a]``:
motor current [A], motor angle [rad], motor speed [rad/s], motor bristle
deflection [rad], plate angle [rad], plate speed [rad/s], plate bristle
deflection [rad].

Numerics: the LuGre bristle states relax at |ω| σ0 / fc, up to 1e5-1e6 1/s, far
beyond what an explicit step at 10-20 kHz tolerates. We use Strang splitting:
half a step of the exact exponential z update with ω frozen
(``z ← zss + (z − zss) exp(−|ω| h / g)``, ``zss = sign(ω) g``), one RK4 step of
the five other states with z frozen, then the second half step of z. LuGre
(physics/lugre.py) and the link, wedge and pack (physics/wedge.py) are the ones the
estimators call too. The
kernels are compiled with numba (plain Python costs ~30 µs per RK4 step, which
would make the plant slower than real time at 10 kHz); ``fastmath`` stays off
so results are IEEE-exact and repeatable.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from seca_ros.params import PlantParams
from seca_ros.physics import lugre, wedge
from seca_ros.physics.lugre import LuGre

N_STATES = 7
I_CUR, TH_M, W_M, Z_M, TH_A, W_A, Z_A = range(N_STATES)

# Packed parameter vector for the compiled kernels (order matters).
_P_NAMES = ("Rm", "Lm", "kt", "km", "Jm", "fcm", "fsm", "omega_ms", "sigma0m", "sigma1m",
            "sigma2m", "Ng", "ka", "Ja", "fca", "fsa", "omega_as", "sigma0a", "sigma1a",
            "sigma2a", "mu", "Rc", "kp", "x_kiss", "u_max")
(P_RM, P_LM, P_KT, P_KM, P_JM, P_FCM, P_FSM, P_WMS, P_S0M, P_S1M, P_S2M, P_NG, P_KA, P_JA,
 P_FCA, P_FSA, P_WAS, P_S0A, P_S1A, P_S2A, P_MU, P_RC, P_KP, P_XK, P_UMAX) = range(len(_P_NAMES))
P_BETA = len(_P_NAMES)


def pack_plant(params: PlantParams) -> np.ndarray:
    """Parameter vector of the kernels: the fields of ``_P_NAMES`` then β."""
    return np.array([float(getattr(params, n)) for n in _P_NAMES] + [params.beta])


@njit(cache=True)
def motor_lugre(P: np.ndarray) -> LuGre:
    """The motor's LuGre parameters (2) out of the packed vector."""
    return LuGre(P[P_FCM], P[P_FSM], P[P_WMS], P[P_S0M], P[P_S1M], P[P_S2M])


@njit(cache=True)
def plate_lugre(P: np.ndarray) -> LuGre:
    """The plate's LuGre parameters (5) out of the packed vector."""
    return LuGre(P[P_FCA], P[P_FSA], P[P_WAS], P[P_S0A], P[P_S1A], P[P_S2A])


@njit(cache=True)
def normal_force(theta_a: float, P: np.ndarray) -> float:
    """(8)-(9) with the kiss point: Fn = kp max(0, β θa − x_kiss)  [N]."""
    return wedge.linear_force(theta_a, P[P_BETA], P[P_KP], P[P_XK])


@njit(cache=True)
def _friction(omega: float, z: float, fr: LuGre) -> float:
    """LuGre torque (2)/(5): σ0 z + σ1 ż + σ2 ω with ż from the frozen z."""
    zdot = lugre.bristle_rate(z, omega, lugre.g_of(omega, fr))
    return lugre.torque(z, zdot, omega, fr)


@njit(cache=True)
def _deriv5(i: float, th_m: float, w_m: float, th_a: float, w_a: float, z_m: float, z_a: float,
            u: float, P: np.ndarray) -> tuple[float, float, float, float, float]:
    t_fm = _friction(w_m, z_m, motor_lugre(P))                      # (2)
    t_fa = _friction(w_a, z_a, plate_lugre(P))                      # (5)
    t_a = wedge.link_torque(th_m, th_a, P[P_NG], P[P_KA])           # (4)
    f_n = normal_force(th_a, P)
    di = (u - P[P_RM] * i - P[P_KM] * w_m) / P[P_LM]                 # (1a)
    dw_m = (P[P_KT] * i - t_fm - t_a / P[P_NG]) / P[P_JM]           # (1b)
    dw_a = (t_a + P[P_MU] * P[P_RC] * f_n - P[P_BETA] * f_n - t_fa) / P[P_JA]   # (10)
    return di, w_m, dw_m, w_a, dw_a


@njit(cache=True)
def _rk4_5(x: np.ndarray, u: float, h: float, P: np.ndarray) -> None:
    """One RK4 step of (i, θm, ωm, θa, ωa) with the bristle states frozen."""
    i0, thm0, wm0, tha0, wa0 = x[I_CUR], x[TH_M], x[W_M], x[TH_A], x[W_A]
    zm, za = x[Z_M], x[Z_A]
    k1 = _deriv5(i0, thm0, wm0, tha0, wa0, zm, za, u, P)
    h2 = 0.5 * h
    k2 = _deriv5(i0 + h2 * k1[0], thm0 + h2 * k1[1], wm0 + h2 * k1[2], tha0 + h2 * k1[3],
                 wa0 + h2 * k1[4], zm, za, u, P)
    k3 = _deriv5(i0 + h2 * k2[0], thm0 + h2 * k2[1], wm0 + h2 * k2[2], tha0 + h2 * k2[3],
                 wa0 + h2 * k2[4], zm, za, u, P)
    k4 = _deriv5(i0 + h * k3[0], thm0 + h * k3[1], wm0 + h * k3[2], tha0 + h * k3[3],
                 wa0 + h * k3[4], zm, za, u, P)
    h6 = h / 6.0
    x[I_CUR] = i0 + h6 * (k1[0] + 2.0 * k2[0] + 2.0 * k3[0] + k4[0])
    x[TH_M] = thm0 + h6 * (k1[1] + 2.0 * k2[1] + 2.0 * k3[1] + k4[1])
    x[W_M] = wm0 + h6 * (k1[2] + 2.0 * k2[2] + 2.0 * k3[2] + k4[2])
    x[TH_A] = tha0 + h6 * (k1[3] + 2.0 * k2[3] + 2.0 * k3[3] + k4[3])
    x[W_A] = wa0 + h6 * (k1[4] + 2.0 * k2[4] + 2.0 * k3[4] + k4[4])


@njit(cache=True)
def _z_half(x: np.ndarray, h2: float, P: np.ndarray) -> None:
    gm = lugre.g_of(x[W_M], motor_lugre(P))
    ga = lugre.g_of(x[W_A], plate_lugre(P))
    x[Z_M] = lugre.bristle_step(x[Z_M], x[W_M], gm, h2)
    x[Z_A] = lugre.bristle_step(x[Z_A], x[W_A], ga, h2)


@njit(cache=True)
def advance(x: np.ndarray, u: float, h: float, n_steps: int, P: np.ndarray) -> None:
    """Advance the state in place by ``n_steps`` Strang steps of ``h`` at voltage u.

    u is saturated at ±u_max here, as the supply does (1a).
    """
    u_sat = min(max(u, -P[P_UMAX]), P[P_UMAX])
    for _ in range(n_steps):
        _z_half(x, 0.5 * h, P)
        _rk4_5(x, u_sat, h, P)
        _z_half(x, 0.5 * h, P)


@njit(cache=True)
def observe(x: np.ndarray, P: np.ndarray, out: np.ndarray) -> None:
    """Ground truth into ``out``: τL = Ta/Ng [N m], Fn [N], Tc = μ Rc Fn [N m], i [A]."""
    t_a = wedge.link_torque(x[TH_M], x[TH_A], P[P_NG], P[P_KA])
    f_n = normal_force(x[TH_A], P)
    out[0] = t_a / P[P_NG]
    out[1] = f_n
    out[2] = P[P_MU] * P[P_RC] * f_n
    out[3] = x[I_CUR]


@njit(cache=True)
def advance_observe(x: np.ndarray, u: float, h: float, n_steps: int, P: np.ndarray,
                    out: np.ndarray) -> None:
    """:func:`advance` then :func:`observe`: one compiled call per sample."""
    advance(x, u, h, n_steps, P)
    observe(x, P, out)


@njit(cache=True)
def full_rhs(x: np.ndarray, u: float, P: np.ndarray) -> np.ndarray:
    """All seven derivatives (1)-(10): the reference ODE for implicit solvers."""
    d5 = _deriv5(x[I_CUR], x[TH_M], x[W_M], x[TH_A], x[W_A], x[Z_M], x[Z_A], u, P)
    gm = lugre.g_of(x[W_M], motor_lugre(P))
    ga = lugre.g_of(x[W_A], plate_lugre(P))
    out = np.empty(N_STATES)
    out[I_CUR], out[TH_M], out[W_M], out[TH_A], out[W_A] = d5
    out[Z_M] = lugre.bristle_rate(x[Z_M], x[W_M], gm)
    out[Z_A] = lugre.bristle_rate(x[Z_A], x[W_A], ga)
    return out


@dataclass(frozen=True, slots=True)
class PlantOutputs:
    """Ground truth at one instant. Load torque at the motor shaft τL = Ta/Ng [N m]."""

    tau_load: float
    normal_force: float
    clutch_torque: float
    current: float


class SecaPlant:
    """The full model as an object: state, parameters and the integrator rate."""

    def __init__(self, params: PlantParams, internal_rate_hz: float) -> None:
        self.params = params
        self._P = pack_plant(params)
        self.h = 1.0 / internal_rate_hz
        self.x = np.zeros(N_STATES)
        self._out = np.zeros(4)
        observe(self.x, self._P, self._out)
        # Load (or compile: seconds, on a cold numba cache) the stepping kernel now, on a
        # scratch state, not on the first sample of a live run paced by the wall clock.
        advance_observe(self.x.copy(), 0.0, self.h, 1, self._P, np.zeros(4))

    @property
    def packed(self) -> np.ndarray:
        return self._P

    def advance(self, u_volts: float, duration: float) -> None:
        """Hold ``u_volts`` (zero-order hold) for ``duration`` seconds."""
        n = max(1, int(round(duration / self.h)))
        advance_observe(self.x, float(u_volts), duration / n, n, self._P, self._out)

    def outputs(self) -> PlantOutputs:
        """Ground truth of the current state (computed by the last advance)."""
        o = self._out.tolist()
        return PlantOutputs(o[0], o[1], o[2], o[3])

    @property
    def theta_m(self) -> float:
        return float(self.x[TH_M])

    @property
    def mu(self) -> float:
        """The clutch friction coefficient in force now."""
        return float(self._P[P_MU])

    @property
    def x_kiss(self) -> float:
        """The kiss point in force now [m of plate travel]."""
        return float(self._P[P_XK])

    def set_condition(self, mu: float, x_kiss: float) -> None:
        """Change μ (heat) and the kiss point (wear) from the next advance on."""
        self._P[P_MU] = float(mu)
        self._P[P_XK] = float(x_kiss)
