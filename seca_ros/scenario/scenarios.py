"""Named scenarios of SECA_MODEL.md §3. A scenario changes the *plant* (or the
sensor, or the timing); the observers and the reference profile always use the
nominal parameters, as a real rig would."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

from seca_ros.errors import ScenarioError
from seca_ros.params import SecaParams
from seca_ros.scenario.profile import CycleProfile, CycleTiming, ReferenceProfile
from seca_ros.scenario.schedule import (
    PlantCondition,
    cycle_plan,
    cycle_windows,
    describes_a_long_run,
    single_windows,
)

# A plant condition over time: t [s] -> (μ, x_kiss [m]). None: constant.
Condition = Callable[[float], tuple[float, float]]


@dataclass(frozen=True)
class Scenario:
    name: str
    description: str
    true_params: SecaParams      # the simulated plant and sensor
    nominal_params: SecaParams   # observers, controller design, reference profile
    cycles: int = 1              # engage/hold/release cycles (1: the paper's single engagement)
    condition: Condition | None = None   # μ and kiss point drifting over the run
    timings: tuple[CycleTiming, ...] | None = None   # per cycle (None: CycleTiming())

    @property
    def sample_period(self) -> float:
        return self.true_params.sensor.sample_period

    @property
    def n_samples(self) -> int:
        return int(round(self.duration / self.sample_period))

    @property
    def duration(self) -> float:
        if self.cycles > 1:
            return self.profile().duration
        return self.true_params.scenario.duration

    def profile(self) -> ReferenceProfile | CycleProfile:
        """The reference of the run, designed from the nominal parameters."""
        nom = self.nominal_params
        if self.cycles > 1:
            return CycleProfile.design(nom.plant, nom.scenario, self.cycles,
                                       self.timings or CycleTiming())
        return ReferenceProfile.design(nom.plant, nom.scenario)

    def plant_condition(self, t: float) -> tuple[float, float]:
        """(μ, x_kiss) of the plant at time t."""
        if self.condition is None:
            return self.true_params.plant.mu, self.true_params.plant.x_kiss
        return self.condition(t)

    @property
    def t_contact(self) -> float:
        return self.nominal_params.scenario.t_contact

    @property
    def t_engaged(self) -> float:
        return self.nominal_params.scenario.t_engaged


def _timing(p: SecaParams, **kw: float) -> tuple[SecaParams, SecaParams]:
    q = p.with_group("scenario", **kw)
    return q, q


_BUILDERS: dict[str, tuple[str, Callable[[SecaParams], tuple[SecaParams, SecaParams]]]] = {
    "nominal": ("reference rig, contact 0.7 s, engaged 1.7 s", lambda p: (p, p)),
    "mu_low": ("plant mu = 0.26, observers keep mu0 = 0.30",
               lambda p: (p.with_group("plant", mu=0.26), p)),
    "mu_high": ("plant mu = 0.34, observers keep mu0 = 0.30",
                lambda p: (p.with_group("plant", mu=0.34), p)),
    "kiss_late": ("kiss point 20 % later than nominal",
                  lambda p: (p.with_group("plant", x_kiss=p.plant.x_kiss * 1.2), p)),
    "coarse_encoder": ("1024 counts/rev encoder",
                       lambda p: (p.with_group("sensor", encoder_counts=1024), p)),
    "slow": ("contact 1.0 s, engaged 2.5 s, 3.5 s long",
             lambda p: _timing(p, t_contact=1.0, t_engaged=2.5, duration=3.5)),
    "voltage_noise": ("50 mV rms noise on the measured voltage (seeded)",
                      lambda p: (p.with_group("sensor", voltage_noise_rms=0.05), p)),
}

# `cycles`: endurance-like run, the clutch heating up and wearing (SECA_MODEL.md §7).
CYCLES = 8
CYCLES_MU = (0.32, 0.25)            # μ fades linearly over the run (heat)
CYCLES_WEAR = 6.0e-5                # kiss point +0.06 mm over the run, a step per cycle [m]


def _cycles(p: SecaParams) -> Scenario:
    timing = CycleTiming()
    first = p.scenario.t_contact + timing.period - timing.approach
    duration = first + (CYCLES - 1) * timing.period
    x0 = p.plant.x_kiss
    mu0, mu1 = CYCLES_MU
    # Valid for the whole range: the plant's own params are those at t = 0.
    true = p.with_group("plant", mu=mu0)

    def condition(t: float) -> tuple[float, float]:
        frac = min(max(t / duration, 0.0), 1.0)
        # Wear shows at each new approach: cycle i (i = 0 .. CYCLES-1) has i steps.
        i = 0 if t < first else min(CYCLES - 1, 1 + int(math.floor((t - first) / timing.period)))
        return mu0 + (mu1 - mu0) * frac, x0 + CYCLES_WEAR * i / (CYCLES - 1)

    return Scenario("cycles", f"{CYCLES} engage/hold/release cycles, plant mu {mu0} -> {mu1} "
                    f"(heat), kiss point +{CYCLES_WEAR * 1e3:.2f} mm (wear)", true, p,
                    cycles=CYCLES, condition=condition)


_BUILDERS.update({
    "hot_worn": ("hot and worn clutch: plant mu = 0.25, kiss point +0.10 mm",
                 lambda p: (p.with_group("plant", mu=0.25, x_kiss=p.plant.x_kiss + 1.0e-4), p)),
    "cold_new": ("cold new clutch: plant mu = 0.35, kiss point -0.10 mm",
                 lambda p: (p.with_group("plant", mu=0.35, x_kiss=p.plant.x_kiss - 1.0e-4), p)),
})
_SPECIAL: dict[str, tuple[str, Callable[[SecaParams], Scenario]]] = {
    "cycles": ("8 cycles, mu 0.32 -> 0.25, kiss +0.06 mm", _cycles),
}

# `endurance` (issue 18): half an hour and more of a rig's duty, with the scenario
# parameters of scenario/schedule.py: 190 cycles, holds 1-12 s and four of 65 s, open
# 0.5 s over the first half then up to 10 s (a cool-down), the clutch cold at μ = 0.35
# fading to about 0.24 as the engagements heat it and back as it cools (time constant
# 1 min open), the kiss point +0.1 mm by wear.
ENDURANCE_MU_COLD = 0.35
ENDURANCE = {"cycles": 190, "hold_s": 1.0, "hold_max_s": 12.0, "long_hold_s": 65.0,
             "long_hold_every": 45, "open_s": 0.5, "open_max_s": 10.0, "seed": 18,
             "mu_hot": 0.24, "heat_per_engagement": 0.05, "cool_tau_s": 60.0,
             "fade_width": 0.15, "kiss_drift": 1.0e-4}


def _endurance(p: SecaParams) -> Scenario:
    nominal = p.with_group("scenario", **ENDURANCE)
    true = nominal.with_group("plant", mu=ENDURANCE_MU_COLD)
    return described("endurance", _SPECIAL["endurance"][0], true, nominal)


def described(name: str, description: str, true_params: SecaParams,
              nominal: SecaParams) -> Scenario:
    """The scenario with the long run its (true) scenario parameters describe
    (scenario/schedule.py); today's single engagement when they are the defaults."""
    sc = true_params.scenario
    if not describes_a_long_run(sc):
        return Scenario(name, description, true_params, nominal)
    if sc.cycles > 1:
        plan = cycle_plan(sc)
        profile = CycleProfile.design(nominal.plant, nominal.scenario, sc.cycles, plan)
        condition = PlantCondition(true_params.plant, sc, cycle_windows(profile),
                                   profile.duration)
        return Scenario(name, description, true_params, nominal, cycles=sc.cycles,
                        condition=condition, timings=plan)
    condition = PlantCondition(true_params.plant, sc, single_windows(sc), sc.duration)
    return Scenario(name, description, true_params, nominal, condition=condition)


_SPECIAL["endurance"] = (
    f"{ENDURANCE['cycles']} cycles over 30+ min, holds 1-65 s, open 0.5-10 s, mu "
    f"{ENDURANCE_MU_COLD} -> ~0.24 -> back (heat), kiss +0.1 mm (wear)", _endurance)

SCENARIO_NAMES: tuple[str, ...] = (*_BUILDERS, *_SPECIAL)
# Runs of half an hour and more: each has its own benchmark (bench/bench_endurance.py),
# not a place in every table and test that goes over all scenarios.
LONG_RUNS: tuple[str, ...] = ("endurance",)
SHORT_NAMES: tuple[str, ...] = tuple(n for n in SCENARIO_NAMES if n not in LONG_RUNS)


def get_scenario(name: str, params: SecaParams) -> Scenario:
    """The named scenario built on ``params`` (the nominal rig); ScenarioError if unknown.
    The ``scenario`` parameters of a long run (cycles, holds, drift) apply to every
    scenario but ``cycles`` and ``endurance``, which set their own."""
    if name in _SPECIAL:
        return _SPECIAL[name][1](params)
    if name not in _BUILDERS:
        raise ScenarioError(f"unknown scenario {name!r} (known: {', '.join(SCENARIO_NAMES)})")
    description, build = _BUILDERS[name]
    true_params, nominal = build(params)
    return described(name, description, true_params, nominal)
