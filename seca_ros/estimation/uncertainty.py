"""How far to trust T̂c: σ(T̂c) and σ(F̂n) of the fused estimator, SECA_MODEL.md §9.

First-order propagation of what is uncertain through the fused estimator's equations
(fusion.py), the terms taken as independent, with k = dF/dpen the pack's local stiffness
(kp, or the table's segment). The estimator has two modes, told by its own hold flag
(fusion's U_HOLD), and σ follows the one that formed the sample.

Slip (and any sample with the gate open but not a hold's)::

    x̂p = β (θm/Ng − Ng τ̂L/ka)      F̂n = F(x̂p − x̂kiss)      T̂c = β F̂n − Ng τ̂L + T̂fa

- the pack force at the present travel, relative ``fusion.pack_tolerance`` ρp:
  ∂F̂n = ρp F̂n, ∂T̂c = β ρp F̂n (only ξ(μ)·kp is observable from the motor side, §7);
- the link stiffness, relative ``fusion.link_tolerance`` ρk: the twist Ng τ̂L/ka moves
  x̂p by β Ng τ̂L ρk/ka, so ∂F̂n = k β Ng τ̂L ρk/ka, ∂T̂c = β ∂F̂n;
- the learned kiss point, its fit's own 1σ spread σx (fusion.kiss_spread): ∂F̂n = k σx,
  ∂T̂c = β k σx;
- the load estimate τ̂L, through both terms of T̂c (§8): ∂T̂c/∂τ̂L = −Ng (1 + β² k/ka),
  ∂F̂n/∂τ̂L = −k β Ng/ka, with σ(τ̂L)² its measured free-motion noise (fusion's var,
  never below half the RISE step), plus at standstill (fusion's own detector: no move of
  two counts for n_hold samples) the motor's static band: τL is known only within
  ±fsm there, uniform, σ = fsm/√3. (The gate open at standstill without a hold: μ of
  this engagement not learned yet, as after a start inside an engagement.)
- the plate friction T̂fa at standstill (|ω̂a| below the plate's Stribeck speed): anywhere
  in ±fsa (§7), σ = fsa/√3; in sliding the model's own level, no extra term.

Hold (§8)::

    F̂n = F(x0 − c F̂n),  x0 = β θm/Ng − β T̂fa/ka − x̂kiss,  c = β ξ(μ̂)/ka,  T̂c = μ̂ Rc F̂n

τ̂L does not enter: its static band costs nothing here. What does:

- the pack, the link and the kiss point as in slip, ∂T̂c = β ∂F̂n: μ̂ was learned with
  the same force error (ξ(μ̂) F̂n = Ta at the slip's end, so at that travel the hold's
  F̂n and T̂c are the slip's, errors included); the link's torque is the hold's
  Ng τ̂L = ξ(μ̂) F̂n + T̂fa;
- μ̂ of the last slip, its least-squares standard error σμ (fit T̂c = μ Rc F̂n over the
  slip: σμ² = (ΣT̂c² − (ΣT̂c F̂n)²/ΣF̂n²)/((n − 1) Rc² ΣF̂n²), the sums and n weighted
  as fusion forgets them, time constant free_tau_s), with D = 1 + k c:
  ∂F̂n/∂μ = F̂n k β Rc/(ka D), ∂T̂c/∂μ = Rc F̂n + μ̂ Rc ∂F̂n/∂μ;
- the plate's static friction, anywhere in ±fsa while T̂fa is held from the stop, only
  through the link's twist: ∂F̂n/∂Tfa = k β/(ka D), ∂T̂c = μ̂ Rc ∂F̂n (±0.7 % of Tc, §8).

A change of μ during the hold is not in the band: it moves the load by less than the
motor's static band for |Δμ| up to about 0.04 (§8), so nothing measured bounds it; the
estimate holds the last slip's μ̂, says so by the hold flag, and does not wander.

0 while the clutch is open. Numba-compiled and called by the bank's step, so the live
node and the offline analysis give the same bits.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from seca_ros.estimation.fusion import U_FN, U_GATE, U_HOLD, U_KISS, U_LOAD, U_MU
from seca_ros.estimation.records import new_record
from seca_ros.params import SecaParams
from seca_ros.physics import wedge

f8 = np.float64
# Configuration (pack_uncertainty).
SIGMA_CONFIG = np.dtype([
    ("beta", f8),
    ("ng", f8),
    ("ka", f8),
    ("rc", f8),        # mean friction radius Rc [m]
    ("pack_tol", f8),  # fusion.pack_tolerance (relative)
    ("link_tol", f8),  # fusion.link_tolerance (relative)
    ("fsm_sd", f8),    # σ over the motor's static band ±fsm [N m]
    ("fsa_sd", f8),    # σ over ±fsa at standstill [N m]
    ("omega_as", f8),  # plate Stribeck speed [rad/s]
    ("floor", f8),     # least noise of τ̂L [N m]
    ("n_hold", f8),    # the fusion's standstill count [samples]
])
# Outputs.
V_TC, V_FN = range(2)
V_SIZE = 2

SQRT3 = math.sqrt(3.0)


def pack_uncertainty(params: SecaParams, fg: np.void) -> np.void:
    """Configuration record; ``fg`` the fused estimator's (fusion.pack_fusion): the load
    estimate's least noise and its standstill detector are its own."""
    pl, fu = params.plant, params.fusion
    g = new_record(SIGMA_CONFIG)
    g["beta"], g["ng"], g["ka"], g["rc"] = pl.beta, pl.Ng, pl.ka, pl.Rc
    g["pack_tol"], g["link_tol"] = fu.pack_tolerance, fu.link_tolerance
    g["fsm_sd"] = pl.fsm / SQRT3       # uniform over the static band ±fsm (§8)
    g["fsa_sd"] = pl.fsa / SQRT3       # uniform over ±fsa at standstill (§7)
    g["omega_as"] = pl.omega_as
    g["floor"] = fg["floor"]
    g["n_hold"] = fg["n_hold"]
    return g


@njit(cache=True)
def mu_spread(st_fu: np.void, rc: float) -> float:
    """1σ of μ̂ from the least squares of T̂c = μ Rc F̂n over the slip (module docstring)."""
    n, sff = st_fu.mu_n, st_fu.mu_sff
    if n <= 1.0 or sff <= 0.0:
        return 0.0
    ssr = max(st_fu.mu_stt - st_fu.mu_stf ** 2 / sff, 0.0)
    return math.sqrt(ssr / ((n - 1.0) * sff)) / rc


@njit(cache=True)
def sigma_step(g: np.void, px: np.ndarray, pf: np.ndarray, st_fu: np.void,
               fu_out: np.ndarray, theta: float, tau: float, out: np.ndarray) -> None:
    """σ(T̂c) [N m] and σ(F̂n) [N] of the sample fusion_step has just estimated
    (``fu_out``, its state ``st_fu``); θm [rad], τ̂L [N m] of the fused observer."""
    if fu_out[U_GATE] == 0.0:
        out[V_TC] = 0.0
        out[V_FN] = 0.0
        return
    beta, ng, ka = g.beta, g.ng, g.ka
    fn = fu_out[U_FN]
    d_pack = g.pack_tol * fn
    if fu_out[U_HOLD] != 0.0:
        rc, mu = g.rc, fu_out[U_MU]
        c = beta * (beta - mu * rc) / ka
        x0 = beta * theta / ng - beta * st_fu.tfa_hold / ka - fu_out[U_KISS]
        k = wedge.pack_slope(x0 - c * fn, px, pf)
        d_link = k * beta * ng * fu_out[U_LOAD] * g.link_tol / ka
        d_kiss = k * st_fu.kiss_sd
        den = 1.0 + k * c
        sd_mu = mu_spread(st_fu, rc)
        dfn_dmu = fn * k * beta * rc / (ka * den)
        dtc_dmu = rc * fn + mu * rc * dfn_dmu
        dfn_dfa = k * beta / (ka * den)
        force = d_pack**2 + d_link**2 + d_kiss**2
        var_fn = force + (dfn_dmu * sd_mu) ** 2 + (dfn_dfa * g.fsa_sd) ** 2
        var_tc = (beta**2 * force + (dtc_dmu * sd_mu) ** 2
                  + (mu * rc * dfn_dfa * g.fsa_sd) ** 2)
        out[V_TC] = math.sqrt(var_tc)
        out[V_FN] = math.sqrt(var_fn)
        return
    xp = wedge.plate_travel(theta, tau, beta, ng, ka)      # (4), (8), as fusion_step
    k = wedge.pack_slope(xp - fu_out[U_KISS], px, pf)
    var_tau = max(st_fu.var, g.floor ** 2)
    if st_fu.n_still >= g.n_hold:
        var_tau += g.fsm_sd ** 2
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
