"""Parameter groups of the SECA rig: frozen dataclasses loaded from the ROS 2
parameter file ``config/seca_params.yaml`` and validated once at load time.

The file is in ROS 2 parameter-file format so the nodes read the same file;
the core reads the ``/**`` section's ``ros__parameters``. Any missing, unknown,
non-finite or out-of-range value is a :class:`ParamError` naming the key and the
value. SI units throughout (REP-103).
"""

from __future__ import annotations

import math
from dataclasses import MISSING, dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import yaml

POSITIVE = "positive"
NONNEGATIVE = "nonnegative"
INTEGER = "integer"
CHOICE = "choice"
FLOAT_LIST = "float_list"   # a non-empty list of finite numbers
TEXT = "text"               # any string (e.g. a file path; may be empty)


class ParamError(ValueError):
    """A bad parameter value; ``str()`` is a one-line message naming the key."""


def _f(rule: str = POSITIVE, choices: tuple[str, ...] = (), default: Any = MISSING) -> Any:
    if default is MISSING:
        return field(metadata={"rule": rule, "choices": choices})
    if isinstance(default, list):
        return field(default_factory=lambda: tuple(default),
                     metadata={"rule": rule, "choices": choices})
    return field(default=default, metadata={"rule": rule, "choices": choices})


@dataclass(frozen=True)
class PlantParams:
    """Full-model parameters of SECA_MODEL.md §1-§2."""

    Rm: float = _f()
    Lm: float = _f()
    kt: float = _f()
    km: float = _f()
    Jm: float = _f()
    fcm: float = _f()
    fsm: float = _f()
    omega_ms: float = _f()
    sigma0m: float = _f()
    sigma1m: float = _f(NONNEGATIVE)
    sigma2m: float = _f(NONNEGATIVE)
    Ng: float = _f()
    ka: float = _f()
    Ja: float = _f()
    fca: float = _f()
    fsa: float = _f()
    omega_as: float = _f()
    sigma0a: float = _f()
    sigma1a: float = _f(NONNEGATIVE)
    sigma2a: float = _f(NONNEGATIVE)
    rp: float = _f()
    alpha_wedge: float = _f()
    mu: float = _f()
    mu_min: float = _f()
    mu_max: float = _f()
    Rc: float = _f()
    kp: float = _f()
    x_kiss: float = _f(NONNEGATIVE)
    u_max: float = _f()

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

    sample_period: float = _f()
    encoder_counts: int = _f(INTEGER)
    voltage_noise_rms: float = _f(NONNEGATIVE)
    noise_seed: int = _f(INTEGER)


@dataclass(frozen=True)
class ControllerParams:
    """Pole-placement PID of SECA_MODEL.md §3."""

    pole_real: float = _f()
    zeta: float = _f()
    omega_n: float = _f()
    ff_tanh_speed: float = _f()


@dataclass(frozen=True)
class ObserverParams:
    """Observer gains of SECA_MODEL.md §5 and the nominal μ0 of the map (12)."""

    mu0: float = _f()
    gamma0: float = _f()
    rise_ks: float = _f()
    rise_alpha: float = _f()
    rise_k1: float = _f()
    gap_reset: float = _f()
    # "static": the paper's Tf = φ1 sgn(ω) + φ2 ω; "lugre": friction with memory
    # (nominal motor LuGre driven by the measured speed), beyond the paper.
    friction_model: str = _f(CHOICE, ("static", "lugre"))


@dataclass(frozen=True)
class ScenarioParams:
    """Reference-profile timing of SECA_MODEL.md §3."""

    t_contact: float = _f()
    t_engaged: float = _f()
    duration: float = _f()
    clutch_torque_target: float = _f()


@dataclass(frozen=True)
class SimulationParams:
    internal_rate_hz: float = _f()


@dataclass(frozen=True)
class FusionParams:
    """Fused clutch-torque estimator of SECA_MODEL.md §7 (beyond the paper).

    Every field has a default, so parameter files without a ``fusion`` group stay valid.
    Thresholds are in units of the measured noise of the load estimate, not absolute.
    """

    # Contact gate: opens when the load estimate rises gate_sigma standard deviations of
    # its own free-motion noise above the free-motion level, for gate_samples samples.
    gate_sigma: float = _f(default=6.0)
    gate_samples: int = _f(INTEGER, default=5)
    # Time constant of the free-motion level and noise estimate [s].
    free_tau_s: float = _f(default=0.1)
    # Low-pass time constant of the plate speed estimate ωm/Ng for the plate friction [s].
    plate_speed_tau_s: float = _f(default=0.01)
    # Touch-point fit: the load rise over this much plate travel after the gate opens [m].
    # Long enough that the observer's response to the contact kink (a few 1/(K0+1))
    # averages out; a third of the reference rig's engagement travel.
    fit_travel: float = _f(default=5.0e-4)
    fit_min_samples: int = _f(INTEGER, default=20)
    # A learned kiss point further than this from the current one needs a second
    # engagement that agrees with it (one bad engagement cannot move it) [m].
    kiss_jump: float = _f(default=5.0e-5)
    # μ̂ = T̂c / (Rc F̂n) only where F̂n is at least this [N].
    mu_min_force: float = _f(default=1000.0)
    # Pack characteristic: "linear" (plant.kp) or "table" (force over penetration).
    pack_model: str = _f(CHOICE, ("linear", "table"), default="linear")
    pack_travel: tuple = _f(FLOAT_LIST, default=[0.0, 1.0e-3])       # [m], increasing
    pack_force: tuple = _f(FLOAT_LIST, default=[0.0, 5000.0])        # [N]
    # Where the observer node keeps the learned kiss point ("" = no persistence).
    state_file: str = _f(TEXT, default="")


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
            meta = known[key].metadata
            checked[key] = _coerce(f"{group}.{key}", meta["rule"], value, meta["choices"])
        new = replace(self, **{group: replace(obj, **checked)})
        validate(new)
        return new

    def as_ros_parameters(self) -> dict[str, Any]:
        """Flat ``group.key`` mapping, as rclpy declares nested parameters."""
        out: dict[str, Any] = {}
        for group in GROUPS:
            obj = getattr(self, group)
            for f in fields(obj):
                v = getattr(obj, f.name)
                out[f"{group}.{f.name}"] = list(v) if isinstance(v, tuple) else v
        return out


def default_config_dir() -> Path:
    """``config/`` of the source tree, else ``share/seca_ros/config`` of an install."""
    here = Path(__file__).resolve().parent.parent / "config"
    if (here / "seca_params.yaml").is_file():
        return here
    try:
        from ament_index_python.packages import get_package_share_directory

        return Path(get_package_share_directory("seca_ros")) / "config"
    except Exception:  # noqa: BLE001 - no ament index: fall back to the prefix
        import sys

        return Path(sys.prefix) / "share" / "seca_ros" / "config"


def default_params_file() -> Path:
    return default_config_dir() / "seca_params.yaml"


def _coerce(key: str, rule: str, value: Any, choices: tuple[str, ...] = ()) -> Any:
    if rule == TEXT:
        if not isinstance(value, str):
            raise ParamError(f"{key}: expected a string, got {value!r}")
        return value
    if rule == FLOAT_LIST:
        if not isinstance(value, (list, tuple)) or not value:
            raise ParamError(f"{key}: expected a non-empty list of numbers, got {value!r}")
        return tuple(_coerce(f"{key}[{i}]", NONNEGATIVE, v) for i, v in enumerate(value))
    if rule == CHOICE:
        if value not in choices:
            raise ParamError(f"{key}: expected one of {', '.join(choices)}, got {value!r}")
        return str(value)
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ParamError(f"{key}: expected a number, got {value!r}")
    if rule == INTEGER:
        if isinstance(value, float) and not value.is_integer():
            raise ParamError(f"{key}: expected an integer, got {value!r}")
        return int(value)
    v = float(value)
    if not math.isfinite(v):
        raise ParamError(f"{key}: must be finite, got {value!r}")
    if rule == POSITIVE and v <= 0.0:
        raise ParamError(f"{key}: must be positive, got {value!r}")
    if rule == NONNEGATIVE and v < 0.0:
        raise ParamError(f"{key}: must be non-negative, got {value!r}")
    return v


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
            if f.default is not MISSING or f.default_factory is not MISSING:
                continue                      # optional: the dataclass default
            raise ParamError(f"{group}.{name}: missing")
        values[name] = _coerce(f"{group}.{name}", f.metadata["rule"], raw[name],
                               f.metadata["choices"])
    return cls(**values)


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


def params_from_dict(section: dict[str, Any]) -> SecaParams:
    """Build and validate from the ``ros__parameters`` mapping."""
    if not isinstance(section, dict):
        raise ParamError(f"ros__parameters: expected a mapping, got {section!r}")
    for group in section:
        if group not in GROUPS:
            raise ParamError(f"{group}: unknown parameter group")
    groups = {}
    for group, cls in GROUPS.items():
        if group not in section:
            if all(f.default is not MISSING or f.default_factory is not MISSING
                   for f in fields(cls)):
                groups[group] = cls()           # an optional group: all defaults
                continue
            raise ParamError(f"{group}: missing parameter group")
        groups[group] = _build_group(group, cls, section[group])
    params = SecaParams(**groups)
    validate(params)
    return params


def load_params(path: str | Path | None = None) -> SecaParams:
    """Load ``path`` (default: the shipped ``config/seca_params.yaml``)."""
    path = Path(path) if path is not None else default_params_file()
    try:
        text = path.read_text()
    except OSError as exc:
        raise ParamError(f"cannot read parameter file {path}: {exc.strerror}") from None
    try:
        doc = yaml.safe_load(text)
    except yaml.YAMLError as exc:
        raise ParamError(f"{path}: not valid YAML ({str(exc).splitlines()[0]})") from None
    if not isinstance(doc, dict) or "/**" not in doc:
        raise ParamError(f"{path}: no '/**' section (ROS 2 parameter-file format expected)")
    section = doc["/**"]
    if not isinstance(section, dict) or "ros__parameters" not in section:
        raise ParamError(f"{path}: '/**' has no 'ros__parameters'")
    return params_from_dict(section["ros__parameters"])
