"""Long runs a user describes with the ``scenario`` parameters: the plan of the cycles (the
hold and open time of each) and the plant's condition over the run (μ: a linear drift and a
thermal fade; the kiss point: wear).

Cycle i (CycleTiming): approach 0.5 s, engagement 1 s, hold, release 0.5 s, open dwell.
- hold: ``hold_s``, or log-uniform in [hold_s, hold_max_s]; every ``long_hold_every``-th
  cycle (the middle one of each block) ``long_hold_s``.
- open dwell: ``open_s``; with ``open_max_s`` above it, open_s over the first half of the
  cycles (heavy duty), then lengthening log-linearly to open_max_s over the second half
  (a cool-down), each with a seeded jitter of ±15 % of the log range.

Thermal fade (``mu_hot`` > 0). A temperature θ in units of the clutch's fade temperature:
each engagement's slip heats it by ``heat_per_engagement`` (linearly over the engagement),
the open clutch (approach, release, dwell) cools as exp(−t/cool_tau_s), a held clutch keeps
its heat (locked: no slip, and the pack is pressed: no cooling flow). μ follows a fade curve
of the friction material, cold plant.mu down to mu_hot around θ = 1:
``μ(θ) = mu_hot + (mu − mu_hot) L(θ)/L(0)``, ``L(θ) = 1/(1 + exp((θ − 1)/fade_width))``.
``mu_drift`` adds a change linear in time; ``kiss_drift`` moves the kiss point by equal
steps at each new approach (wear shows when the disks next touch).
"""

from __future__ import annotations

import bisect
import math

import numpy as np

from seca_ros.params import PlantParams, ScenarioParams
from seca_ros.scenario.profile import CycleProfile, CycleTiming

OPEN_JITTER = 0.15          # of the log range of the open time, either way
HEAT, KEEP, COOL = 0, 1, 2


def cycle_plan(sc: ScenarioParams) -> tuple[CycleTiming, ...]:
    """The timing of each of ``sc.cycles`` cycles, seeded by ``sc.seed``."""
    rng = np.random.default_rng(sc.seed)
    n = sc.cycles
    plan = []
    for i in range(n):
        u_hold, u_open = rng.random(2)      # drawn whatever is used: one plan per seed
        hold = sc.hold_s
        if sc.hold_max_s > sc.hold_s:
            hold = sc.hold_s * (sc.hold_max_s / sc.hold_s) ** float(u_hold)
        every = sc.long_hold_every
        if every > 0 and sc.long_hold_s > 0.0 and i % every == every // 2:
            hold = sc.long_hold_s
        dwell = sc.open_s
        if sc.open_max_s > sc.open_s and n > 1:
            ramp = min(max(2.0 * i / (n - 1) - 1.0, 0.0), 1.0)
            f = min(max(ramp + 2.0 * OPEN_JITTER * (float(u_open) - 0.5), 0.0), 1.0)
            dwell = sc.open_s * (sc.open_max_s / sc.open_s) ** f
        plan.append(CycleTiming(hold=hold, dwell=dwell))
    return tuple(plan)


def cycle_windows(profile: CycleProfile) -> list[tuple[float, float, float, float, float]]:
    """(approach start, contact, engaged, release start, release end) of every cycle."""
    seg = profile.segments
    return [(seg[3 * i][0], seg[3 * i][1], seg[3 * i + 1][1], seg[3 * i + 2][0],
             seg[3 * i + 2][1]) for i in range(len(seg) // 3)]


class PlantCondition:
    """t [s] → (μ, x_kiss [m]) of the plant over a run of cycles (module docstring)."""

    def __init__(self, plant: PlantParams, sc: ScenarioParams,
                 windows: list[tuple[float, float, float, float, float]], duration: float):
        self.mu_cold, self.mu_hot = plant.mu, sc.mu_hot
        self.width = sc.fade_width
        self.tau = sc.cool_tau_s
        self.mu_drift, self.duration = sc.mu_drift, duration
        self.x0, self.kiss_step = plant.x_kiss, sc.kiss_drift / max(len(windows) - 1, 1)
        self.approaches = [w[0] for w in windows]
        # piecewise thermal history: (start, mode, θ at start, end, heat of a HEAT piece)
        knots: list[tuple[float, int, float, float, float]] = []
        theta, t = 0.0, 0.0
        for a, c, e, h, _r in windows:
            if a > t:
                theta = self._append(knots, t, a, COOL, theta)
            theta = self._append(knots, a, c, COOL, theta)
            theta = self._append(knots, c, e, HEAT, theta, sc.heat_per_engagement)
            theta = self._append(knots, e, h, KEEP, theta)
            t = h
        self._append(knots, t, math.inf, COOL, theta)
        self.knots = knots
        self.starts = [k[0] for k in knots]

    def _append(self, knots: list, t0: float, t1: float, mode: int, theta: float,
                heat: float = 0.0) -> float:
        knots.append((t0, mode, theta, t1, heat))
        return self._theta_in(knots[-1], t1)

    def _theta_in(self, knot: tuple, t: float) -> float:
        t0, mode, theta, t1, heat = knot
        if mode == HEAT:
            return theta + heat * min((t - t0) / (t1 - t0), 1.0)
        if mode == COOL:
            return theta * math.exp(-(t - t0) / self.tau) if math.isfinite(t) else 0.0
        return theta

    def theta(self, t: float) -> float:
        """Temperature in units of the fade temperature at t."""
        k = max(bisect.bisect_right(self.starts, t) - 1, 0)
        return self._theta_in(self.knots[k], max(t, 0.0))

    def _fade(self, theta: float) -> float:
        return 1.0 / (1.0 + math.exp(min((theta - 1.0) / self.width, 700.0)))

    def __call__(self, t: float) -> tuple[float, float]:
        mu = self.mu_cold
        if self.mu_hot > 0.0:
            mu = self.mu_hot + (self.mu_cold - self.mu_hot) * (
                self._fade(self.theta(t)) / self._fade(0.0))
        if self.mu_drift != 0.0:
            mu += self.mu_drift * min(max(t / self.duration, 0.0), 1.0)
        i = max(bisect.bisect_right(self.approaches, t) - 1, 0)
        return mu, self.x0 + self.kiss_step * i


def single_windows(sc: ScenarioParams) -> list[tuple[float, float, float, float, float]]:
    """The one engagement of a single-engagement run, held to its end."""
    return [(0.0, sc.t_contact, sc.t_engaged, math.inf, math.inf)]


def describes_a_long_run(sc: ScenarioParams) -> bool:
    """Whether the scenario parameters ask for more than today's single engagement."""
    return sc.cycles > 1 or sc.mu_hot > 0.0 or sc.mu_drift != 0.0 or sc.kiss_drift != 0.0
