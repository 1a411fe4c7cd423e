"""Link, wedge and disk pack of SECA_MODEL.md §1 (4), (8)-(9) and the hold solution of
§8: the one implementation of the plant and the fused estimator::

    Ta = ka (θm/Ng − θa)                 (4) link torque  [N m]
    xp = β θa,  β = 2 rp tan α           (8) plate travel  [m]
    Fn = kp max(0, xp − x_kiss)          (9) pack, linear (the plant's), or
    Fn = F(xp − x_kiss)                  a force-over-travel table (the estimator's option)

The estimator inverts (4) for the plate angle, θ̂a = θm/Ng − Ng τ̂L/ka with Ta = Ng τL.
Compiled with numba (``fastmath`` off: the same bits live and offline).
"""

from __future__ import annotations

import numpy as np
from numba import njit


@njit(cache=True)
def link_torque(theta_m: float, theta_a: float, ng: float, ka: float) -> float:
    """(4): Ta = ka (θm/Ng − θa)  [N m]."""
    return ka * (theta_m / ng - theta_a)


@njit(cache=True)
def plate_travel(theta_m: float, tau_load: float, beta: float, ng: float, ka: float) -> float:
    """x̂p = β θ̂a, θ̂a = θm/Ng − Ng τL/ka: (8) with the link (4) inverted  [m]."""
    return beta * (theta_m / ng - ng * tau_load / ka)


@njit(cache=True)
def linear_force(theta_a: float, beta: float, kp: float, x_kiss: float) -> float:
    """(8)-(9) with the kiss point: Fn = kp max(0, β θa − x_kiss)  [N]."""
    pen = beta * theta_a - x_kiss
    return kp * pen if pen > 0.0 else 0.0


@njit(cache=True)
def pack_force(pen: float, px: np.ndarray, pf: np.ndarray) -> float:
    """Pack force [N] at penetration ``pen`` [m]: the table, linear beyond its ends."""
    if pen <= 0.0:
        return 0.0
    n = len(px)
    if pen >= px[n - 1]:
        k = (pf[n - 1] - pf[n - 2]) / (px[n - 1] - px[n - 2])
        return pf[n - 1] + k * (pen - px[n - 1])
    if pen < px[0]:        # a table starting past 0: no force before its first point
        return 0.0
    i = 1
    while px[i] < pen:
        i += 1
    w = (pen - px[i - 1]) / (px[i] - px[i - 1])
    return pf[i - 1] + w * (pf[i] - pf[i - 1])


@njit(cache=True)
def pack_slope(pen: float, px: np.ndarray, pf: np.ndarray) -> float:
    """dF/dpen [N/m] of :func:`pack_force`'s table at penetration ``pen`` (the segment
    there, the end segments beyond the ends; 0 before a table that starts past 0)."""
    n = len(px)
    if pen < px[0]:
        return 0.0 if px[0] > 0.0 else (pf[1] - pf[0]) / (px[1] - px[0])
    i = 1
    while i < n - 1 and px[i] < pen:
        i += 1
    return (pf[i] - pf[i - 1]) / (px[i] - px[i - 1])


@njit(cache=True)
def hold_force(x0: float, c: float, px: np.ndarray, pf: np.ndarray) -> float:
    """Normal force [N] in a hold (SECA_MODEL.md §8): the root of F = pack(x0 − c F), with
    x0 = β θm/Ng − β T̂fa/ka − x̂kiss the penetration the link would allow untwisted and
    c = β ξ(μ)/ka the travel the link's twist under Ta = ξ(μ) F + T̂fa takes back a newton.
    Exact on each segment of the (piecewise linear, non-decreasing) pack: on segment i,
    F = (pf_i + k_i (x0 − px_i)) / (1 + k_i c); the one whose penetration lies in it."""
    if x0 <= 0.0 or x0 < px[0]:
        return 0.0
    n = len(px)
    for i in range(n - 1):
        k = (pf[i + 1] - pf[i]) / (px[i + 1] - px[i])
        f = (pf[i] + k * (x0 - px[i])) / (1.0 + k * c)
        pen = x0 - c * f
        if pen <= px[i + 1] or i == n - 2:
            return f if f > 0.0 else 0.0
    return 0.0
