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
  free-motion noise (fusion's var, never below half the RISE step) plus, in a hold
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

from seca_ros.estimation.fusion import U_FN, U_GATE, U_KISS
from seca_ros.estimation.records import new_record
from seca_ros.params import SecaParams
from seca_ros.physics import wedge

f8 = np.float64
# Configuration (pack_uncertainty).
SIGMA_CONFIG = np.dtype([
    ("beta", f8),
    ("ng", f8),
    ("ka", f8),
    ("pack_tol", f8),   # fusion.pack_tolerance (relative)
    ("link_tol", f8),   # fusion.link_tolerance (relative)
    ("fsm_sd", f8),     # σ over the motor's static band ±fsm [N m]
    ("fsa_sd", f8),     # σ over ±fsa at standstill [N m]
    ("omega_as", f8),   # plate Stribeck speed [rad/s]
    ("count_speed", f8),  # one count in one sample [rad/s]
    ("floor", f8),      # least noise of τ̂L [N m]
])
# State: the sign of the last count, the hold band in force (0 or 1).
SIGMA_STATE = np.dtype([
    ("direction", f8),  # sign of the last motor count seen
    ("hold_band", f8),  # 1: the hold band in force
])
# Outputs.
V_TC, V_FN = range(2)
V_SIZE = 2

SQRT3 = math.sqrt(3.0)


def pack_uncertainty(params: SecaParams, floor: float) -> np.void:
    """Configuration record; ``floor`` the load estimate's least noise [N m] (fusion's)."""
    pl, fu = params.plant, params.fusion
    g = new_record(SIGMA_CONFIG)
    g["beta"], g["ng"], g["ka"] = pl.beta, pl.Ng, pl.ka
    g["pack_tol"], g["link_tol"] = fu.pack_tolerance, fu.link_tolerance
    g["fsm_sd"] = pl.fsm / SQRT3       # uniform over the static band ±fsm (§8)
    g["fsa_sd"] = pl.fsa / SQRT3       # uniform over ±fsa at standstill (§7)
    g["omega_as"] = pl.omega_as
    # one encoder count in one sample, as a speed [rad/s] (the measurement model §4)
    g["count_speed"] = params.sensor.count_speed
    g["floor"] = floor
    return g


def initial_state() -> np.void:
    return new_record(SIGMA_STATE)


@njit(cache=True)
def sigma_step(st: np.void, g: np.void, px: np.ndarray, pf: np.ndarray,
               st_fu: np.void, fu_out: np.ndarray, theta: float, x2: float, tau: float,
               out: np.ndarray) -> None:
    """σ(T̂c) [N m] and σ(F̂n) [N] of the sample fusion_step has just estimated
    (``fu_out``, its state ``st_fu``); θm [rad], ωm [rad/s], τ̂L [N m]."""
    # Hold band (§8): a slow count reversal loses the friction memory; motion restores it.
    if x2 != 0.0:
        d = 1.0 if x2 > 0.0 else -1.0
        if abs(x2) > 1.5 * g.count_speed:
            st.hold_band = 0.0
        elif st.direction != 0.0 and d != st.direction:
            st.hold_band = 1.0
        st.direction = d
    if fu_out[U_GATE] == 0.0:
        out[V_TC] = 0.0
        out[V_FN] = 0.0
        return
    beta, ng, ka = g.beta, g.ng, g.ka
    fn = fu_out[U_FN]
    xp = wedge.plate_travel(theta, tau, beta, ng, ka)      # (4), (8), as fusion_step
    k = wedge.pack_slope(xp - fu_out[U_KISS], px, pf)
    var_tau = max(st_fu.var, g.floor ** 2)
    if st.hold_band != 0.0:
        var_tau += g.fsm_sd ** 2
    d_pack = g.pack_tol * fn
    d_link = k * beta * ng * tau * g.link_tol / ka
    d_kiss = k * st_fu.kiss_sd
    dfn_dtau = k * beta * ng / ka
    var_fn = d_pack**2 + d_link**2 + d_kiss**2 + dfn_dtau**2 * var_tau
    dtc_dtau = ng * (1.0 + beta * beta * k / ka)
    var_tc = beta**2 * (d_pack**2 + d_link**2 + d_kiss**2) + dtc_dtau**2 * var_tau
    if abs(st_fu.omega_a) < g.omega_as:
        var_tc += g.fsa_sd ** 2
    out[V_TC] = math.sqrt(var_tc)
    out[V_FN] = math.sqrt(var_fn)
