"""Named scenarios of SECA_MODEL.md §3. A scenario changes the *plant* (or the
sensor, or the timing); the observers and the reference profile always use the
nominal parameters, as a real rig would."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from seca_ros.errors import ScenarioError
from seca_ros.params import SecaParams


@dataclass(frozen=True)
class Scenario:
    name: str
    description: str
    true_params: SecaParams      # the simulated plant and sensor
    nominal_params: SecaParams   # observers, controller design, reference profile

    @property
    def sample_period(self) -> float:
        return self.true_params.sensor.sample_period

    @property
    def n_samples(self) -> int:
        return int(round(self.true_params.scenario.duration / self.sample_period))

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

SCENARIO_NAMES: tuple[str, ...] = tuple(_BUILDERS)


def get_scenario(name: str, params: SecaParams) -> Scenario:
    """The named scenario built on ``params`` (the nominal rig); ScenarioError if unknown."""
    if name not in _BUILDERS:
        raise ScenarioError(f"unknown scenario {name!r} (known: {', '.join(SCENARIO_NAMES)})")
    description, build = _BUILDERS[name]
    true_params, nominal = build(params)
    return Scenario(name, description, true_params, nominal)
