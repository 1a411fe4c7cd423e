"""How far to trust T̂c: σ(T̂c) and σ(F̂n) of the fused estimator, SECA_MODEL.md §9.

First-order propagation of what is uncertain through the fused estimator's equations
(fusion.py)::

    x̂p = β (θm/Ng − Ng τ̂L/ka)      F̂n = F(x̂p − x̂kiss)      T̂c = β F̂n − Ng τ̂L + T̂fa

    σ(T̂c)² = Σ (∂T̂c/∂p · σp)²,   σ(F̂n)² = Σ (∂F̂n/∂p · σp)²

with k = dF/dpen the pack's local stiffness (kp, or the table's segment) and p over

- the pack force at the present travel, relative ``fusion.pack_tolerance`` ρp:
  ∂F̂n = ρp F̂n, ∂T̂c = β ρp F̂n (only ξ(μ)·kp is observable from the motor side, §7);
- the link stiffness, relative ``fusion.link_tolerance`` ρk: the twist Ng τ̂L/ka moves
  x̂p by β Ng τ̂L ρk/ka, so ∂F̂n = k β Ng τ̂L ρk/ka, ∂T̂c = β ∂F̂n;
- the learned kiss point, its fit's own 1σ spread σx (fusion.kiss_spread): ∂F̂n = k σx,
  ∂T̂c = β k σx;
- the load estimate τ̂L, through both terms of T̂c (§8):
  ∂T̂c/∂τ̂L = −Ng (1 + β² k/ka), ∂F̂n/∂τ̂L = −k β Ng/ka, with σ(τ̂L)² = its measured
  free-motion noise (fusion's F_VAR, never below half the RISE step) plus, in a hold
  whose friction memory is lost, the motor's static band: a count reversal at no more
  than one count per sample is dither across a count boundary or a real reversal, which
  the measurement cannot tell apart, and it steps the modelled bristle state across the
  band (§8); from then until the motor moves again (two counts or more in a sample drive
  the true and the modelled bristles to the same steady state) τL is known only within
  ±fsm: uniform, σ = fsm/√3;
- the plate friction T̂fa at standstill (|ω̂a| below the plate's Stribeck speed): anywhere
  in ±fsa (§7), σ = fsa/√3; in sliding the model's own level, no extra term.

The terms are taken as independent. 0 while the clutch is open. Numba-compiled and called
by the bank's step, so the live node and the offline analysis give the same bits.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from seca_ros.estimation.fusion import F_KISS_SD, F_VAR, F_WA, U_FN, U_GATE, U_KISS
from seca_ros.params import SecaParams
from seca_ros.physics import wedge

# Configuration vector.
(SG_BETA, SG_NG, SG_KA, SG_PACK_TOL, SG_LINK_TOL, SG_FSM_SD, SG_FSA_SD, SG_WAS, SG_COUNT,
 SG_FLOOR) = range(10)
SG_SIZE = 10
# State vector: sign of the last motor count seen, the hold band in force (0 or 1).
S_DIR, S_HOLD = range(2)
S_SIZE = 2
# Outputs.
V_TC, V_FN = range(2)
V_SIZE = 2

SQRT3 = math.sqrt(3.0)


def pack_uncertainty(params: SecaParams, floor: float) -> np.ndarray:
    """Configuration vector; ``floor`` the load estimate's least noise [N m] (fusion's)."""
    pl, fu = params.plant, params.fusion
    g = np.zeros(SG_SIZE)
    g[SG_BETA], g[SG_NG], g[SG_KA] = pl.beta, pl.Ng, pl.ka
    g[SG_PACK_TOL], g[SG_LINK_TOL] = fu.pack_tolerance, fu.link_tolerance
    g[SG_FSM_SD] = pl.fsm / SQRT3       # uniform over the static band ±fsm (§8)
    g[SG_FSA_SD] = pl.fsa / SQRT3       # uniform over ±fsa at standstill (§7)
    g[SG_WAS] = pl.omega_as
    # one encoder count in one sample, as a speed [rad/s] (the measurement model §4)
    g[SG_COUNT] = params.sensor.count_speed
    g[SG_FLOOR] = floor
    return g


def initial_state() -> np.ndarray:
    return np.zeros(S_SIZE)


@njit(cache=True)
def sigma_step(st: np.ndarray, g: np.ndarray, px: np.ndarray, pf: np.ndarray,
               st_fu: np.ndarray, fu_out: np.ndarray, theta: float, x2: float, tau: float,
               out: np.ndarray) -> None:
    """σ(T̂c) [N m] and σ(F̂n) [N] of the sample fusion_step has just estimated
    (``fu_out``, its state ``st_fu``); θm [rad], ωm [rad/s], τ̂L [N m]."""
    # Hold band (§8): a slow count reversal loses the friction memory; motion restores it.
    if x2 != 0.0:
        d = 1.0 if x2 > 0.0 else -1.0
        if abs(x2) > 1.5 * g[SG_COUNT]:
            st[S_HOLD] = 0.0
        elif st[S_DIR] != 0.0 and d != st[S_DIR]:
            st[S_HOLD] = 1.0
        st[S_DIR] = d
    if fu_out[U_GATE] == 0.0:
        out[V_TC] = 0.0
        out[V_FN] = 0.0
        return
    beta, ng, ka = g[SG_BETA], g[SG_NG], g[SG_KA]
    fn = fu_out[U_FN]
    xp = wedge.plate_travel(theta, tau, beta, ng, ka)      # (4), (8), as fusion_step
    k = wedge.pack_slope(xp - fu_out[U_KISS], px, pf)
    var_tau = max(st_fu[F_VAR], g[SG_FLOOR] ** 2)
    if st[S_HOLD] != 0.0:
        var_tau += g[SG_FSM_SD] ** 2
    d_pack = g[SG_PACK_TOL] * fn
    d_link = k * beta * ng * tau * g[SG_LINK_TOL] / ka
    d_kiss = k * st_fu[F_KISS_SD]
    dfn_dtau = k * beta * ng / ka
    var_fn = d_pack**2 + d_link**2 + d_kiss**2 + dfn_dtau**2 * var_tau
    dtc_dtau = ng * (1.0 + beta * beta * k / ka)
    var_tc = beta**2 * (d_pack**2 + d_link**2 + d_kiss**2) + dtc_dtau**2 * var_tau
    if abs(st_fu[F_WA]) < g[SG_WAS]:
        var_tc += g[SG_FSA_SD] ** 2
    out[V_TC] = math.sqrt(var_tc)
    out[V_FN] = math.sqrt(var_fn)
