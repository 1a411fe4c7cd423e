"""Parameter groups of the SECA rig: frozen dataclasses loaded from the ROS 2
parameter file ``config/seca_params.yaml`` and validated once at load time.

The file is in ROS 2 parameter-file format so the nodes read the same file;
the core reads the ``/**`` section's ``ros__parameters``. Any missing, unknown,
non-finite or out-of-range value is a :class:`ParamError` naming the key and the
value. SI units throughout (REP-103).
"""

from __future__ import annotations

import math
import re
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import yaml
from ament_index_python.packages import PackageNotFoundError, get_package_share_directory

from seca_ros import inputs
from seca_ros.errors import ParamError
from seca_ros.fields import (
    BOOL,
    CHOICE,
    FINITE,
    FLOATS,
    INTEGER,
    NONNEGATIVE,
    POSITIVE,
    STRING,
    STRINGS,
    coerce,
    describe,
    has_default,
    limits,
    rule_field,
)

# The field rules are the nodes' too: they declare their own configuration with them.
__all__ = ["ParamError", "SecaParams", "GROUPS", "load_params", "params_from_dict",
           "BOOL", "CHOICE", "FINITE", "FLOATS", "INTEGER", "NONNEGATIVE", "POSITIVE",
           "STRING", "STRINGS", "coerce", "describe", "limits", "rule_field"]

# Most samples a run may have (scenario.duration / sensor.sample_period): 24 h at 1 kHz.
# Memory no longer bounds it (simulate and analyze stream in chunks, bench/bench_memory.py);
# time does: a day of samples is about a day of CPU for the simulated rig.
MAX_SAMPLES = 86_400_000
# Approach, engagement and release of one cycle (scenario/profile.py CycleTiming) [s].
CYCLE_MOVES_S = 2.0

# Explicit Euler, which carries the observers from one sample to the next, is stable
# for the error dynamics e_k = (1 - g Ts) e_{k-1} only while g Ts < 2 (g: gamma0,
# rise_ks, rise_alpha; rise_k1 enters as k1 Ts^2); beyond that the estimates diverge.
EULER_STABILITY_LIMIT = 2.0

# RK4, the plant's integrator (physics/plant.py), is stable for a real eigenvalue
# λ only while |λ| h < 2.78 (and for an oscillation ω while ω h < 2.83), h = 1 /
# simulation.internal_rate_hz; beyond that the simulated rig diverges to NaN.
RK4_STABILITY_LIMIT = 2.78
_RK4 = "each plant rate / simulation.internal_rate_hz < 2.78 (RK4 stability)"

_f = rule_field   # short: the declarations below use it 79 times

@dataclass(frozen=True)
class PlantParams:
    """Full-model parameters of SECA_MODEL.md §1-§2."""

    Rm: float = _f(doc="armature resistance", unit="ohm")
    Lm: float = _f(doc="armature inductance", unit="H", constraint=_RK4)
    kt: float = _f(doc="torque constant", unit="N m/A")
    km: float = _f(doc="back-EMF constant", unit="V s/rad")
    Jm: float = _f(doc="motor inertia", unit="kg m^2", constraint=_RK4)
    fcm: float = _f(doc="motor Coulomb friction", unit="N m")
    fsm: float = _f(doc="motor static friction", unit="N m", constraint="fsm >= fcm")
    omega_ms: float = _f(doc="motor Stribeck speed", unit="rad/s")
    sigma0m: float = _f(doc="motor bristle stiffness", unit="N m/rad")
    sigma1m: float = _f(NONNEGATIVE, doc="motor bristle damping", unit="N m s/rad")
    sigma2m: float = _f(NONNEGATIVE, doc="motor viscous friction", unit="N m s/rad")
    Ng: float = _f(doc="gear ratio motor -> plate", unit="1")
    ka: float = _f(doc="link stiffness, plate side", unit="N m/rad")
    Ja: float = _f(doc="plate inertia", unit="kg m^2", constraint=_RK4)
    fca: float = _f(doc="plate Coulomb friction", unit="N m")
    fsa: float = _f(doc="plate static friction", unit="N m", constraint="fsa >= fca")
    omega_as: float = _f(doc="plate Stribeck speed", unit="rad/s")
    sigma0a: float = _f(doc="plate bristle stiffness", unit="N m/rad")
    sigma1a: float = _f(NONNEGATIVE, doc="plate bristle damping", unit="N m s/rad")
    sigma2a: float = _f(NONNEGATIVE, doc="plate viscous friction", unit="N m s/rad")
    rp: float = _f(doc="pinion radius", unit="m")
    # tan α must stay finite: below 90 degrees (1.5 rad = 86 degrees)
    alpha_wedge: float = _f(doc="wedge angle", unit="rad", hi=1.5)
    mu: float = _f(doc="clutch friction coefficient of the plant", unit="1", hi=2.0,
                   constraint="mu_min <= mu <= mu_max")
    mu_min: float = _f(doc="lower end of the configured mu range", unit="1", hi=2.0)
    mu_max: float = _f(doc="upper end of the configured mu range (no self-locking up to it)",
                       unit="1", hi=2.0,
                       constraint="mu_min <= mu_max; 2 rp tan(alpha_wedge) - mu_max Rc > 0")
    Rc: float = _f(doc="effective clutch radius", unit="m")
    kp: float = _f(doc="clutch pack stiffness", unit="N/m", constraint=_RK4)
    x_kiss: float = _f(NONNEGATIVE, doc="free travel before the disks touch", unit="m")
    u_max: float = _f(doc="supply voltage limit", unit="V")

    @property
    def beta(self) -> float:
        """Wedge ratio β = 2 rp tan α [m] (8)-(9)."""
        return 2.0 * self.rp * math.tan(self.alpha_wedge)

    def xi(self, mu: float | None = None) -> float:
        """Self-energizing margin ξ(μ) = β − μ Rc [m]; ≤ 0 means self-locking."""
        return self.beta - (self.mu if mu is None else mu) * self.Rc

    @property
    def J_bar(self) -> float:
        """Reflected inertia J̄m = Jm + Ja/Ng² [kg m²] (18)."""
        return self.Jm + self.Ja / self.Ng**2

    @property
    def p(self) -> float:
        """Voltage-to-torque gain p = kt/Rm [N m/V] (18)."""
        return self.kt / self.Rm

    @property
    def q(self) -> float:
        """Back-EMF damping q = kt km/Rm [N m s/rad] (18)."""
        return self.kt * self.km / self.Rm


@dataclass(frozen=True)
class SensorParams:
    """Measurement model of SECA_MODEL.md §4."""

    # 1 MHz .. 1 Hz: the CAN frames of one sample need ~0.25 ms at 1 Mbit/s; slower
    # than 1 Hz no observer of §5 follows the clutch.
    sample_period: float = _f(doc="sample period Ts", unit="s", lo=1e-6, hi=1.0)
    encoder_counts: int = _f(INTEGER, doc="encoder counts per motor revolution", unit="1",
                             lo=1, hi=2**31 - 1)
    voltage_noise_rms: float = _f(NONNEGATIVE, doc="noise on the measured voltage",
                                  unit="V rms")
    # numpy's SeedSequence takes non-negative integers only
    noise_seed: int = _f(INTEGER, doc="seed of the measurement noise", unit="1", lo=0,
                         hi=2**63 - 1)
    # SECA_MODEL.md §9: a torque sensor for calibration (scenario/reference.py)
    reference_clutch: bool = _f(BOOL, doc="simulated rig: publish/record a measured clutch "
                                          "torque on reference/clutch", default=False)
    reference_noise_rms: float = _f(NONNEGATIVE, doc="noise of that torque sensor",
                                    unit="N m rms", hi=1e4, default=0.5)

    @property
    def count_speed(self) -> float:
        """One encoder count in one sample as a difference velocity [rad/s] (§4)."""
        return 2.0 * math.pi / self.encoder_counts / self.sample_period


@dataclass(frozen=True)
class ControllerParams:
    """Pole-placement PID of SECA_MODEL.md §3."""

    pole_real: float = _f(doc="real pole of (s + a)(s^2 + 2 zeta wn s + wn^2)", unit="1/s")
    zeta: float = _f(doc="damping ratio of the complex pole pair", unit="1")
    omega_n: float = _f(doc="natural frequency of the complex pole pair", unit="rad/s")
    ff_tanh_speed: float = _f(doc="tanh smoothing of sgn in the feed-forward", unit="rad/s")


@dataclass(frozen=True)
class ObserverParams:
    """Observer gains of SECA_MODEL.md §5 and the nominal μ0 of the map (12)."""

    mu0: float = _f(doc="nominal mu of the clutch-torque map (12)", unit="1", hi=2.0,
                    constraint="plant.mu_min <= mu0 <= plant.mu_max")
    gamma0: float = _f(doc="PI observer gain", unit="1/s",
                       constraint="gamma0 * sensor.sample_period < 2 (Euler stability)")
    rise_ks: float = _f(doc="RISE K0 + 1", unit="1/s",
                        constraint="rise_ks * sensor.sample_period < 2 (Euler stability)")
    rise_alpha: float = _f(doc="RISE alpha", unit="1/s",
                           constraint="rise_alpha * sensor.sample_period < 2 "
                                      "(Euler stability)")
    rise_k1: float = _f(doc="RISE K1", unit="rad/s^3",
                        constraint="rise_k1 * sensor.sample_period^2 < 2 (Euler stability)")
    gap_reset: float = _f(doc="a stamp gap longer than this restarts both observers", unit="s")
    # "static": the paper's Tf = φ1 sgn(ω) + φ2 ω; "lugre": friction with memory
    # (nominal motor LuGre driven by the measured speed), beyond the paper.
    friction_model: str = _f(CHOICE, ("static", "lugre"),
                             doc="friction of the observers' model: static (the paper's "
                                 "phi1 sgn(w) + phi2 w) or lugre (with memory)")


@dataclass(frozen=True)
class ScenarioParams:
    """Reference-profile timing of SECA_MODEL.md §3."""

    t_contact: float = _f(doc="contact time tc of the reference profile", unit="s",
                          constraint="t_contact < t_engaged")
    t_engaged: float = _f(doc="engagement time te of the reference profile", unit="s",
                          constraint="t_contact < t_engaged <= duration")
    duration: float = _f(doc="length of the run", unit="s",
                         constraint=f"duration / sensor.sample_period <= {MAX_SAMPLES} samples")
    clutch_torque_target: float = _f(doc="clutch torque at full engagement, sets theta_f",
                                     unit="N m")
    # Long runs (scenario/schedule.py). Defaults: the single engagement of today.
    cycles: int = _f(INTEGER, doc="engage/hold/release cycles (1: one engagement held to "
                                  "duration; more: the run lasts as long as its cycles)",
                     unit="-", lo=1, hi=100_000, default=1)
    hold_s: float = _f(doc="hold at full engagement of each cycle (cycles > 1)", unit="s",
                       lo=1e-3, hi=1e5, default=0.8)
    hold_max_s: float = _f(NONNEGATIVE, doc="if above hold_s: each hold drawn log-uniformly "
                                            "in [hold_s, hold_max_s] (seeded)", unit="s",
                           hi=1e5, default=0.0)
    long_hold_s: float = _f(NONNEGATIVE, doc="a long hold of this length every "
                                             "long_hold_every cycles (0: none)", unit="s",
                            hi=1e5, default=0.0)
    long_hold_every: int = _f(INTEGER, doc="cycles between long holds (0: none)", unit="-",
                              lo=0, hi=100_000, default=0)
    open_s: float = _f(doc="open dwell between cycles", unit="s", lo=1e-3, hi=1e5,
                       default=0.5)
    open_max_s: float = _f(NONNEGATIVE, doc="if above open_s: the dwell lengthens "
                                            "log-linearly from open_s to open_max_s over the "
                                            "second half of the cycles (seeded jitter)",
                           unit="s", hi=1e5, default=0.0)
    seed: int = _f(INTEGER, doc="seed of the drawn hold and open times", unit="-", lo=0,
                   hi=2**31 - 1, default=0)
    mu_drift: float = _f(FINITE, doc="plant mu change over the run, linear in time",
                         unit="1", lo=-1.0, hi=1.0, default=0.0)
    kiss_drift: float = _f(FINITE, doc="plant kiss point change over the run (wear), a step "
                                       "at each approach", unit="m", lo=-0.01, hi=0.01,
                           default=0.0)
    mu_hot: float = _f(NONNEGATIVE, doc="thermal fade (0: none): plant mu of the hot "
                                        "clutch; cold: plant.mu", unit="1", hi=2.0,
                       default=0.0, constraint="mu_min <= mu_hot <= mu_max")
    heat_per_engagement: float = _f(NONNEGATIVE, doc="temperature rise of one engagement's "
                                                     "slip, in units of the fade temperature",
                                    unit="1", hi=100.0, default=0.05)
    cool_tau_s: float = _f(doc="cooling time constant of the open clutch", unit="s",
                           lo=1e-3, hi=1e6, default=60.0)
    fade_width: float = _f(doc="width of the fade of mu around the fade temperature, in its "
                               "units", unit="1", lo=1e-3, hi=10.0, default=0.15)


@dataclass(frozen=True)
class SimulationParams:
    # the plant's RK4 step; 10 MHz is beyond any use and bounds the work per sample
    internal_rate_hz: float = _f(doc="plant integrator rate", unit="Hz", hi=1e7,
                                 constraint="internal_rate_hz * sensor.sample_period >= 1")


@dataclass(frozen=True)
class FusionParams:
    """Fused clutch-torque estimator of SECA_MODEL.md §7 (beyond the paper).

    Every field has a default, so parameter files without a ``fusion`` group stay
    valid. The gate thresholds are in units of the measured noise of the load
    estimate, not absolute torques.
    """

    gate_sigma: float = _f(doc="contact gate: rise of the load estimate above its free level, "
                               "in standard deviations of its free-motion noise", unit="-",
                           lo=1.0, hi=1e3, default=6.0)
    gate_samples: int = _f(INTEGER, doc="low-pass length of the gate signal, and samples "
                                        "below half the threshold that close it", unit="-",
                           lo=1, hi=1000, default=5)
    free_tau_s: float = _f(doc="time constant of the free-motion level and noise estimate",
                           unit="s", lo=1e-3, hi=100.0, default=0.1)
    plate_speed_tau_s: float = _f(doc="low-pass time constant of the plate speed estimate "
                                      "(plate friction)", unit="s", lo=1e-4, hi=10.0,
                                  default=0.01)
    fit_travel: float = _f(doc="touch-point fit: plate travel after the gate opens over which "
                               "the load rise is fitted", unit="m", lo=1e-6, hi=0.1,
                           default=5.0e-4)
    fit_min_samples: int = _f(INTEGER, doc="fewest samples of a usable touch-point fit",
                              unit="-", lo=2, hi=1_000_000, default=20)
    kiss_jump: float = _f(doc="a learned kiss point further than this from the current one "
                              "needs a second engagement agreeing with it", unit="m",
                          lo=1e-7, hi=0.1, default=5.0e-5)
    mu_min_force: float = _f(doc="mu-hat = Tc-hat / (Rc Fn-hat) only where Fn-hat is at least "
                                 "this", unit="N", lo=1e-3, hi=1e9, default=1000.0)
    pack_model: str = _f(CHOICE, ("linear", "table"), doc="pack characteristic: linear "
                         "(plant.kp) or table (fusion.pack_travel -> fusion.pack_force)",
                         default="linear")
    pack_travel: list = _f(FLOATS, doc="pack table: penetration past the kiss point, "
                                       "increasing", unit="m", default=[0.0, 1.0e-3],
                           constraint="with pack_model table: increasing, as many values as "
                                      "fusion.pack_force, at least 2")
    pack_force: list = _f(FLOATS, doc="pack table: normal force at each penetration",
                          unit="N", default=[0.0, 5000.0],
                          constraint="with pack_model table: non-decreasing, first segment "
                                     "rising")
    # SECA_MODEL.md §9: 1σ tolerances propagated into σ(T̂c) (estimation/uncertainty.py).
    pack_tolerance: float = _f(NONNEGATIVE, doc="relative 1-sigma uncertainty of the pack "
                                                "force at a given travel (0.05: a data "
                                                "sheet; seca calibrate: the fit's residual)",
                               unit="-", hi=1.0, default=0.05)
    link_tolerance: float = _f(NONNEGATIVE, doc="relative 1-sigma uncertainty of plant.ka, "
                                                "the link stiffness (0 once a calibrated "
                                                "pack table absorbs it)",
                               unit="-", hi=1.0, default=0.02)
    state_file: str = _f(STRING, doc="where the observer node keeps the learned kiss point "
                                     "('' = no persistence)", default="")


GROUPS: dict[str, type] = {
    "plant": PlantParams,
    "sensor": SensorParams,
    "controller": ControllerParams,
    "observer": ObserverParams,
    "scenario": ScenarioParams,
    "simulation": SimulationParams,
    "fusion": FusionParams,
}


@dataclass(frozen=True)
class SecaParams:
    plant: PlantParams
    sensor: SensorParams
    controller: ControllerParams
    observer: ObserverParams
    scenario: ScenarioParams
    simulation: SimulationParams
    fusion: FusionParams = field(default_factory=FusionParams)

    def with_group(self, group: str, **changes: Any) -> SecaParams:
        """A copy with some values of one group changed, validated again."""
        obj = getattr(self, group)
        known = {f.name: f for f in fields(obj)}
        checked = {}
        for key, value in changes.items():
            if key not in known:
                raise ParamError(f"{group}.{key}: unknown parameter (value {value!r})")
            checked[key] = coerce(f"{group}.{key}", known[key].metadata, value, core=True)
        new = replace(self, **{group: replace(obj, **checked)})
        validate(new)
        return new

    def as_ros_parameters(self) -> dict[str, Any]:
        """Flat ``group.key`` mapping, as rclpy declares nested parameters."""
        out: dict[str, Any] = {}
        for group in GROUPS:
            obj = getattr(self, group)
            for f in fields(obj):
                out[f"{group}.{f.name}"] = getattr(obj, f.name)
        return out


def default_config_dir() -> Path:
    """``config/`` of the source tree, else ``share/seca_ros/config`` of an install."""
    here = Path(__file__).resolve().parent.parent / "config"
    if (here / "seca_params.yaml").is_file():
        return here
    try:
        return Path(get_package_share_directory("seca_ros")) / "config"
    except (PackageNotFoundError, OSError):  # not indexed, or no AMENT_PREFIX_PATH at all
        return Path(sys.prefix) / "share" / "seca_ros" / "config"


def default_params_file() -> Path:
    return default_config_dir() / "seca_params.yaml"


def _build_group(group: str, cls: type, raw: Any) -> Any:
    if not isinstance(raw, dict):
        raise ParamError(f"{group}: expected a mapping of parameters, got {raw!r}")
    known = {f.name: f for f in fields(cls)}
    for key in raw:
        if key not in known:
            raise ParamError(f"{group}.{key}: unknown parameter (value {raw[key]!r})")
    values = {}
    for name, f in known.items():
        if name not in raw:
            if has_default(f):
                continue  # the dataclass default
            raise ParamError(f"{group}.{name}: missing")
        values[name] = coerce(f"{group}.{name}", f.metadata, raw[name], core=True)
    return cls(**values)


def _all_defaults(cls: type) -> bool:
    return all(has_default(f) for f in fields(cls))


def validate(params: SecaParams) -> None:
    """Cross-field checks: the ones a single value cannot show."""
    pl = params.plant
    if pl.mu_min > pl.mu_max:
        raise ParamError(f"plant.mu_min: {pl.mu_min!r} exceeds plant.mu_max {pl.mu_max!r}")
    for key, mu in (("plant.mu", pl.mu), ("observer.mu0", params.observer.mu0)):
        if not pl.mu_min <= mu <= pl.mu_max:
            raise ParamError(f"{key}: {mu!r} outside the configured range "
                             f"[{pl.mu_min!r}, {pl.mu_max!r}]")
    # ξ(μ) is decreasing in μ: the worst case of the range is μ_max.
    if pl.xi(pl.mu_max) <= 0.0:
        raise ParamError(f"plant.mu_max: {pl.mu_max!r} makes the wedge self-locking "
                         f"(xi = beta - mu Rc = {pl.xi(pl.mu_max):.6g} m <= 0)")
    if pl.fsm < pl.fcm:
        raise ParamError(f"plant.fsm: {pl.fsm!r} below plant.fcm {pl.fcm!r}")
    if pl.fsa < pl.fca:
        raise ParamError(f"plant.fsa: {pl.fsa!r} below plant.fca {pl.fca!r}")
    if params.sensor.encoder_counts <= 0:
        raise ParamError(f"sensor.encoder_counts: must be positive, got "
                         f"{params.sensor.encoder_counts!r}")
    sc = params.scenario
    if not 0.0 < sc.t_contact < sc.t_engaged <= sc.duration:
        raise ParamError(f"scenario.t_engaged: need 0 < t_contact < t_engaged <= duration, got "
                         f"{sc.t_contact!r}, {sc.t_engaged!r}, {sc.duration!r}")
    ts = params.sensor.sample_period
    n_samples = sc.duration / ts
    if sc.cycles > 1:
        # the run lasts as long as its cycles (scenario/schedule.py): at most this long
        n_long = 0
        if sc.long_hold_every > 0 and sc.long_hold_s > 0.0:
            n_long = len(range(sc.long_hold_every // 2, sc.cycles, sc.long_hold_every))
        longest = (sc.t_contact + sc.cycles * (CYCLE_MOVES_S + max(sc.open_s, sc.open_max_s))
                   + n_long * sc.long_hold_s
                   + (sc.cycles - n_long) * max(sc.hold_s, sc.hold_max_s))
        n_samples = max(n_samples, longest / ts)
    if sc.mu_hot > 0.0 and not pl.mu_min <= sc.mu_hot <= pl.mu_max:
        raise ParamError(f"scenario.mu_hot: {sc.mu_hot!r} outside the configured range "
                         f"[{pl.mu_min!r}, {pl.mu_max!r}]")
    if not pl.mu_min <= pl.mu + sc.mu_drift <= pl.mu_max:
        raise ParamError(f"scenario.mu_drift: plant.mu + {sc.mu_drift!r} outside the "
                         f"configured range [{pl.mu_min!r}, {pl.mu_max!r}]")
    if pl.x_kiss + sc.kiss_drift < 0.0:
        raise ParamError(f"scenario.kiss_drift: {sc.kiss_drift!r} makes the kiss point "
                         f"negative")
    if n_samples > MAX_SAMPLES:
        key = "scenario.cycles" if sc.cycles > 1 else "scenario.duration"
        what = f"{sc.cycles!r} cycles" if sc.cycles > 1 else f"{sc.duration!r} s"
        raise ParamError(f"{key}: {what} is up to {n_samples:.3g} samples at "
                         f"sensor.sample_period {ts!r} s, above the limit of {MAX_SAMPLES} "
                         f"(24 h at 1 kHz)")
    check_gains(params.observer, ts)
    check_plant_step(pl, params.simulation.internal_rate_hz)
    fu = params.fusion
    if fu.pack_model == "table":
        xs, fs = fu.pack_travel, fu.pack_force
        if len(xs) != len(fs) or len(xs) < 2:
            raise ParamError(f"fusion.pack_force: needs as many values as fusion.pack_travel "
                             f"(at least 2), got {len(fs)} and {len(xs)}")
        rising = all(b > a for a, b in zip(xs, xs[1:], strict=False))
        if not rising or any(b < a for a, b in zip(fs, fs[1:], strict=False)):
            raise ParamError(f"fusion.pack_travel: must increase and fusion.pack_force must "
                             f"not decrease, got {list(xs)!r} / {list(fs)!r}")
        if fs[1] <= fs[0]:
            raise ParamError(f"fusion.pack_force: the first segment must rise, got {list(fs)!r}")
    if params.simulation.internal_rate_hz * params.sensor.sample_period < 1.0 - 1e-9:
        raise ParamError(f"simulation.internal_rate_hz: {params.simulation.internal_rate_hz!r} "
                         f"is below the sample rate")


def check_plant_step(pl: PlantParams, internal_rate_hz: float) -> None:
    """The plant's fastest linear rates (SECA_MODEL.md §1-§2, bristle states frozen
    as the integrator freezes them) against the RK4 step 1/internal_rate_hz
    (:data:`RK4_STABILITY_LIMIT`); a :class:`ParamError` naming the key of the
    fastest one. Nominal rig at 10 kHz: the plate damping, 0.56."""
    h = 1.0 / internal_rate_hz
    rates = (
        ("plant.Lm", pl.Rm / pl.Lm, "Rm/Lm"),
        ("plant.Jm", (pl.sigma1m + pl.sigma2m) / pl.Jm, "(sigma1m + sigma2m)/Jm"),
        ("plant.Jm", math.sqrt(pl.kt * pl.km / (pl.Lm * pl.Jm)), "sqrt(kt km/(Lm Jm))"),
        ("plant.Jm", math.sqrt(pl.ka / (pl.Ng**2 * pl.Jm)), "sqrt(ka/(Ng^2 Jm))"),
        ("plant.Ja", (pl.sigma1a + pl.sigma2a) / pl.Ja, "(sigma1a + sigma2a)/Ja"),
        ("plant.Ja", math.sqrt(pl.ka / pl.Ja), "sqrt(ka/Ja)"),
        ("plant.kp", math.sqrt(pl.kp * pl.beta**2 / pl.Ja), "sqrt(kp beta^2/Ja)"),
    )
    key, rate, what = max(rates, key=lambda r: r[1])
    if rate * h >= RK4_STABILITY_LIMIT:
        need = rate / RK4_STABILITY_LIMIT
        value = getattr(pl, key.split(".", 1)[1])
        raise ParamError(f"{key}: {value!r} makes {what} = {rate:.3g} 1/s, too fast for the "
                         f"plant's RK4 step of {h:.3g} s (rate x step = {rate * h:.3g} >= "
                         f"{RK4_STABILITY_LIMIT}); check the value or raise "
                         f"simulation.internal_rate_hz to at least {need:.3g}")


def check_gains(obs: ObserverParams, sample_period: float) -> None:
    """The Euler stability limit of the observers' error dynamics at ``sample_period``
    (:data:`EULER_STABILITY_LIMIT`); a :class:`ParamError` naming the gain."""
    for name, product, what in (
            ("gamma0", obs.gamma0 * sample_period, "gamma0 Ts"),
            ("rise_ks", obs.rise_ks * sample_period, "rise_ks Ts"),
            ("rise_alpha", obs.rise_alpha * sample_period, "rise_alpha Ts"),
            ("rise_k1", obs.rise_k1 * sample_period**2, "rise_k1 Ts^2")):
        if not product < EULER_STABILITY_LIMIT:
            value = getattr(obs, name)
            raise ParamError(f"observer.{name}: {value!r} makes {what} = {product:.3g} at "
                             f"sensor.sample_period {sample_period!r} s; the observer is "
                             f"stable only below {EULER_STABILITY_LIMIT:g}")


def params_from_dict(section: dict[str, Any]) -> SecaParams:
    """Build and validate from the ``ros__parameters`` mapping."""
    if not isinstance(section, dict):
        raise ParamError(f"ros__parameters: expected a mapping, got {section!r}")
    for group in section:
        if group not in GROUPS:
            raise ParamError(f"{group}: unknown parameter group")
    groups = {}
    for group, cls in GROUPS.items():
        if group not in section and _all_defaults(cls):
            groups[group] = cls()  # an optional group: every field has a default
            continue
        if group not in section:
            raise ParamError(f"{group}: missing parameter group")
        groups[group] = _build_group(group, cls, section[group])
    params = SecaParams(**groups)
    validate(params)
    return params


class _RosYamlLoader(yaml.SafeLoader):
    """YAML as ROS 2 reads a parameter file: ``1e300`` and ``1.0e3`` are doubles (rcl's
    parser takes any strtod number; YAML 1.1 wants a dot and a signed exponent), so the
    core and the nodes see the same value."""


_RosYamlLoader.yaml_implicit_resolvers = {
    k: list(v) for k, v in yaml.SafeLoader.yaml_implicit_resolvers.items()}
_RosYamlLoader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:[0-9][0-9_]*)(?:\.[0-9_]*)?[eE][-+]?[0-9]+$"),
    list("-+0123456789"))


def read_yaml_file(path: str | Path) -> Any:
    """A YAML file read as ROS 2 reads a parameter file; :class:`ParamError` naming the
    file if it is not a regular file, is larger than 1 MiB, is not text, is not YAML
    or exceeds the YAML limits (:mod:`seca_ros.inputs`)."""
    return inputs.read_yaml(path, "", inputs.PARAM_FILE_MAX, ParamError, _RosYamlLoader)


def read_yaml_value(text: str, where: str) -> Any:
    """One ``-p name:=value`` value as rcl types it (YAML, ROS 2's numbers); a
    :class:`ParamError` naming ``where`` if it is not YAML."""
    return inputs.load_yaml(text, where, ParamError, _RosYamlLoader)


def _ros_parameters(path: Path) -> Any:
    doc = read_yaml_file(path)
    if not isinstance(doc, dict) or "/**" not in doc:
        raise ParamError(f"{path}: no '/**' section (ROS 2 parameter-file format expected)")
    section = doc["/**"]
    if not isinstance(section, dict) or "ros__parameters" not in section:
        raise ParamError(f"{path}: '/**' has no 'ros__parameters'")
    return section["ros__parameters"]


def load_params(path: str | Path | Sequence[str | Path] | None = None) -> SecaParams:
    """Load ``path`` (default: the shipped ``config/seca_params.yaml``).

    Several files (``--params`` given more than once): the first is the rig's file, each
    later one overrides it key by key (``group.key``), as several ``--params-file`` do
    for a ROS 2 node: a ``seca calibrate`` fragment goes on top of the rig's file."""
    if path is None or isinstance(path, (str, Path)):
        paths = [Path(path) if path is not None else default_params_file()]
    else:
        paths = [Path(p) for p in path] or [default_params_file()]
    merged = _ros_parameters(paths[0])
    for p in paths[1:]:
        layer = _ros_parameters(p)
        if not isinstance(layer, dict) or not isinstance(merged, dict):
            raise ParamError(f"{p}: ros__parameters: expected a mapping, got {layer!r}")
        merged = dict(merged)
        for group, values in layer.items():
            if isinstance(values, dict) and isinstance(merged.get(group), dict):
                merged[group] = {**merged[group], **values}
            else:
                merged[group] = values
    return params_from_dict(merged)
