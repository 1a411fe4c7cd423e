"""Motor-angle reference of SECA_MODEL.md §3: two quintic segments, C² at tc.

[0, tc]: rest to θk, arriving with speed vc and zero acceleration;
[tc, te]: θk to θf starting at vc, ending at rest with zero acceleration;
θf held after te. vc = 2 (θf − θk) / (te − tc).
θk = Ng (x_kiss/β + fca/ka): the motor angle at which the disks touch while
the plate friction is carried by the link; θf = Ng ((x_kiss + Fn*/kp)/β +
ξ Fn*/ka) with Fn* = Tc* / (μ Rc): the angle that holds the target torque.
The profile is designed from the nominal parameters, as a rig engineer would.
"""

from __future__ import annotations

import bisect
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from seca_ros.params import PlantParams, ScenarioParams


def _quintic(t0: float, t1: float, start: tuple[float, float, float],
             end: tuple[float, float, float]) -> np.ndarray:
    """Coefficients (ascending powers of τ = t − t0) matching (θ, θ̇, θ̈) at both ends."""
    T = t1 - t0
    A = np.array([
        [1, 0, 0, 0, 0, 0],
        [0, 1, 0, 0, 0, 0],
        [0, 0, 2, 0, 0, 0],
        [1, T, T**2, T**3, T**4, T**5],
        [0, 1, 2 * T, 3 * T**2, 4 * T**3, 5 * T**4],
        [0, 0, 2, 6 * T, 12 * T**2, 20 * T**3],
    ], dtype=float)
    return np.linalg.solve(A, np.array([*start, *end], dtype=float))


@dataclass(frozen=True)
class ReferenceProfile:
    """θref(t), θ̇ref(t), θ̈ref(t) [rad, rad/s, rad/s²]."""

    t_contact: float
    t_engaged: float
    theta_kiss: float
    theta_final: float
    speed_contact: float
    c1: tuple[float, ...]
    c2: tuple[float, ...]

    @classmethod
    def design(cls, plant: PlantParams, sc: ScenarioParams) -> ReferenceProfile:
        beta, xi = plant.beta, plant.xi()
        theta_k = plant.Ng * (plant.x_kiss / beta + plant.fca / plant.ka)
        f_star = sc.clutch_torque_target / (plant.mu * plant.Rc)
        theta_f = plant.Ng * ((plant.x_kiss + f_star / plant.kp) / beta + xi * f_star / plant.ka)
        vc = 2.0 * (theta_f - theta_k) / (sc.t_engaged - sc.t_contact)
        c1 = _quintic(0.0, sc.t_contact, (0.0, 0.0, 0.0), (theta_k, vc, 0.0))
        c2 = _quintic(sc.t_contact, sc.t_engaged, (theta_k, vc, 0.0), (theta_f, 0.0, 0.0))
        return cls(sc.t_contact, sc.t_engaged, theta_k, theta_f, vc,
                   tuple(float(c) for c in c1), tuple(float(c) for c in c2))

    def __call__(self, t: float) -> tuple[float, float, float]:
        if t <= 0.0:
            return 0.0, 0.0, 0.0
        if t >= self.t_engaged:
            return self.theta_final, 0.0, 0.0
        if t < self.t_contact:
            c, tau = self.c1, t
        else:
            c, tau = self.c2, t - self.t_contact
        th = c[0] + tau * (c[1] + tau * (c[2] + tau * (c[3] + tau * (c[4] + tau * c[5]))))
        dth = c[1] + tau * (2 * c[2] + tau * (3 * c[3] + tau * (4 * c[4] + tau * 5 * c[5])))
        ddth = 2 * c[2] + tau * (6 * c[3] + tau * (12 * c[4] + tau * 20 * c[5]))
        return th, dth, ddth


@dataclass(frozen=True)
class CycleTiming:
    """One engage/hold/release cycle [s]: approach to the kiss point, engagement, hold,
    release back to the open position, dwell there."""

    approach: float = 0.5
    engage: float = 1.0
    hold: float = 0.8
    release: float = 0.5
    dwell: float = 0.5

    @property
    def period(self) -> float:
        return self.approach + self.engage + self.hold + self.release + self.dwell


@dataclass(frozen=True)
class CycleProfile:
    """``cycles`` engage/hold/release cycles, each the two quintics of
    :class:`ReferenceProfile` (approach arriving at θk with speed vc, engagement to θf)
    followed by a hold at θf and a rest-to-rest quintic back to the open angle
    θo = open_fraction θk. The first approach starts from 0 and lasts ``first_approach``."""

    segments: tuple[tuple[float, float, tuple[float, ...]], ...]   # (t0, t1, coefficients)
    holds: tuple[tuple[float, float, float], ...]                   # (t0, t1, angle)
    contact_times: tuple[float, ...]                                # nominal contact per cycle
    engaged_times: tuple[float, ...]
    duration: float

    @classmethod
    def design(cls, plant: PlantParams, sc: ScenarioParams, cycles: int,
               timing: CycleTiming | Sequence[CycleTiming] = CycleTiming(),
               open_fraction: float = 0.5) -> CycleProfile:
        """``timing``: one for every cycle, or one per cycle."""
        timings = [timing] * cycles if isinstance(timing, CycleTiming) else list(timing)
        base = ReferenceProfile.design(plant, sc)
        theta_k, theta_f = base.theta_kiss, base.theta_final
        theta_o = open_fraction * theta_k
        segs, holds, tcs, tes = [], [], [], []
        t = 0.0
        start = 0.0
        for i in range(cycles):
            timing = timings[i]
            approach = sc.t_contact if i == 0 else timing.approach
            vc = 2.0 * (theta_f - theta_k) / timing.engage
            tc, te = t + approach, t + approach + timing.engage
            segs.append((t, tc, tuple(_quintic(t, tc, (start, 0.0, 0.0), (theta_k, vc, 0.0)))))
            segs.append((tc, te, tuple(_quintic(tc, te, (theta_k, vc, 0.0),
                                                (theta_f, 0.0, 0.0)))))
            th = te + timing.hold
            holds.append((te, th, theta_f))
            tr = th + timing.release
            segs.append((th, tr, tuple(_quintic(th, tr, (theta_f, 0.0, 0.0),
                                                (theta_o, 0.0, 0.0)))))
            td = tr + timing.dwell
            holds.append((tr, td, theta_o))
            tcs.append(tc)
            tes.append(te)
            t, start = td, theta_o
        return cls(tuple((a, b, tuple(float(x) for x in c)) for a, b, c in segs), tuple(holds),
                   tuple(tcs), tuple(tes), t)

    def __post_init__(self) -> None:
        # segment and hold starts, for a lookup in O(log n) (runs of hundreds of cycles)
        object.__setattr__(self, "_seg_starts", [s[0] for s in self.segments])
        object.__setattr__(self, "_hold_starts", [h[0] for h in self.holds])

    def __call__(self, t: float) -> tuple[float, float, float]:
        if t <= 0.0:
            return 0.0, 0.0, 0.0
        k = bisect.bisect_right(self._seg_starts, t) - 1
        if k >= 0:
            t0, t1, c = self.segments[k]
            if t0 <= t < t1:
                tau = t - t0
                th = c[0] + tau * (c[1] + tau * (c[2] + tau * (c[3] + tau * (c[4] + tau * c[5]))))
                dth = c[1] + tau * (2 * c[2] + tau * (3 * c[3] + tau * (4 * c[4] + tau * 5 * c[5])))
                ddth = 2 * c[2] + tau * (6 * c[3] + tau * (12 * c[4] + tau * 20 * c[5]))
                return th, dth, ddth
        k = bisect.bisect_right(self._hold_starts, t) - 1
        if k >= 0:
            t0, t1, angle = self.holds[k]
            if t0 <= t < t1:
                return angle, 0.0, 0.0
        return self.holds[-1][2], 0.0, 0.0
