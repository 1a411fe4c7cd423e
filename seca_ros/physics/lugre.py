"""LuGre friction (2)/(5) of SECA_MODEL.md §1: the one implementation that the plant,
the observers' friction with memory and the fused estimator's plate friction call::

    σ0 g(ω) = fc + (fs − fc) exp(−(ω/ωs)²)       (2) Stribeck curve  [g in rad]
    ż = ω − |ω| z / g(ω)                          (2) bristle deflection
    Tf = σ0 z + σ1 ż + σ2 ω                       (2) friction torque  [N m]

The bristle state is stiff (|ω| σ0/fc reaches 1e5-1e6 1/s), so it is never integrated
explicitly: for ω frozen over a step h the ODE is linear in z and has the exact
solution ``z ← zss + (z − zss) exp(−|ω| h / g)``, zss = sign(ω) g (:func:`bristle_step`).

Compiled with numba (``fastmath`` off: the plant, the live node and the offline
analyzer get the same bits from the same machine code).
"""

from __future__ import annotations

import math
from typing import NamedTuple

from numba import njit

# Past (ω/ωs)² = 60, (fs − fc) exp(−(ω/ωs)²) < 1e-26 (fs − fc) is below half an ulp of fc
# for any fs/fc < 1e10: fc + it rounds to fc, so skipping the exponential there gives the
# same bits and saves it in sliding, where the speed is far past the Stribeck speed.
STRIBECK_R2_MAX = 60.0


class LuGre(NamedTuple):
    """Parameters of one LuGre contact (2)/(5): Coulomb and static level [N m], Stribeck
    speed [rad/s], bristle stiffness [N m/rad], bristle damping and viscous coefficient
    [N m s/rad]. A numba tuple: built per call from a packed vector at no cost."""

    fc: float
    fs: float
    omega_s: float
    sigma0: float
    sigma1: float
    sigma2: float


@njit(cache=True)
def g_of(omega: float, fr: LuGre) -> float:
    """g(ω) of (2): σ0 g(ω) = fc + (fs − fc) exp(−(ω/ωs)²)  [rad]."""
    r2 = (omega / fr.omega_s) ** 2
    strib = (fr.fs - fr.fc) * math.exp(-r2) if r2 < STRIBECK_R2_MAX else 0.0
    return (fr.fc + strib) / fr.sigma0


@njit(cache=True)
def bristle_rate(z: float, omega: float, g: float) -> float:
    """ż = ω − |ω| z / g of (2) [rad/s]."""
    return omega - abs(omega) * z / g


@njit(cache=True)
def bristle_step(z: float, omega: float, g: float, h: float) -> float:
    """Exact solution of ż = ω − |ω| z / g over h [s] for frozen ω; z at rest is kept."""
    if omega == 0.0:
        return z
    zss = g if omega > 0.0 else -g
    return zss + (z - zss) * math.exp(-abs(omega) * h / g)


@njit(cache=True)
def torque(z: float, zdot: float, omega: float, fr: LuGre) -> float:
    """Tf = σ0 z + σ1 ż + σ2 ω of (2) [N m]."""
    return fr.sigma0 * z + fr.sigma1 * zdot + fr.sigma2 * omega
