"""A node's configuration, checked before the node exists, and its ROS parameters.

:func:`load_settings` makes a :class:`NodeSettings` from the command line (the
``--params-file`` files and ``-p`` rules that apply to the node,
:mod:`seca_ros.nodes.arguments`) and the constructor's ``parameter_overrides``: every
value checked by its field's rule (one message ``key: reason, got value``), then the
node's own cross-field checks (``Config.check``) and, for a node of the core groups,
:func:`seca_ros.params.params_from_dict`. A key the node does not know is refused,
except the core groups' keys of the shared ``/**`` section. So bad input is refused
before any DDS entity is made, and a node is built from values that are known good.

The node then declares each value with its own ``ParameterDescriptor``
(:func:`declare_parameters`): type, description with unit, ranges from the field's
limits, ``read_only`` unless the node changes it at run time. Integers given for a
floating-point parameter are stored as doubles (params file, ``-p``, and ``ros2
param set`` through a pre-set callback, :func:`ints_as_doubles`).
"""

from __future__ import annotations

import array
import math
from collections.abc import Iterable, Sequence
from dataclasses import MISSING, dataclass, fields
from typing import Any

from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    SetParametersResult,
)
from rclpy.node import Node
from rclpy.parameter import Parameter

from seca_ros import fields as rules
from seca_ros.errors import ParamError
from seca_ros.fields import limits, rule_field
from seca_ros.nodes.arguments import RosArgs, param_cli_args, read_ros_args
from seca_ros.nodes.qos import DEFAULT_NAMESPACE
from seca_ros.params import GROUPS, SecaParams, load_params, params_from_dict

_TYPE_OF_RULE = {
    rules.POSITIVE: Parameter.Type.DOUBLE,
    rules.NONNEGATIVE: Parameter.Type.DOUBLE,
    rules.FINITE: Parameter.Type.DOUBLE,
    rules.INTEGER: Parameter.Type.INTEGER,
    rules.CHOICE: Parameter.Type.STRING,
    rules.STRING: Parameter.Type.STRING,
    rules.BOOL: Parameter.Type.BOOL,
    rules.STRINGS: Parameter.Type.STRING_ARRAY,
    rules.FLOATS: Parameter.Type.DOUBLE_ARRAY,
}
INT64_MIN, INT64_MAX = -(2**63), 2**63 - 1
# rclpy's own parameters, declared by every Node (TimeSource, TypeDescriptionService)
RCLPY_PARAMETERS = {"use_sim_time": rules.BOOL,
                    "start_type_description_service": rules.BOOL}


def hardware_id_field() -> Any:
    """The ``hardware_id`` parameter every node has (``/diagnostics``)."""
    return rule_field(rules.STRING, doc="hardware_id of this node's /diagnostics; "
                      "empty: the namespace without its slash (seca)", default="")


def diagnostics_period_field(default: float = 1.0) -> Any:
    """The period of ``/diagnostics`` [s]: 10 ms .. 1 h."""
    return rule_field(doc="period of /diagnostics", unit="s", lo=0.01, hi=3600.0,
                      default=default)


@dataclass(frozen=True)
class Declared:
    """One parameter as the node declares it: checked value and its field's metadata."""

    name: str
    meta: Any
    value: Any
    read_only: bool
    core: bool


@dataclass(frozen=True)
class NodeSettings:
    """Everything a node is built from, checked: its name and namespace, its own
    configuration ``config`` (the node class's ``Config``), the core groups ``params``
    (None for a node without them), the parameters to declare, and the keyword
    arguments for ``rclpy.node.Node``."""

    name: str
    namespace: str
    config: Any
    params: SecaParams | None
    declared: tuple[Declared, ...]
    node_kwargs: dict[str, Any]


def _plain(value: Any) -> Any:
    return value.tolist() if isinstance(value, array.array) else value


def load_settings(node_class: type, args: Sequence[str] | None = None, *,
                  namespace: str = DEFAULT_NAMESPACE,
                  parameter_overrides: Iterable[Parameter] = (),
                  use_global_arguments: bool = True,
                  defaults: SecaParams | None = None) -> NodeSettings:
    """The checked settings of a node of ``node_class`` (``NAME``, ``Config``, ``CORE``,
    ``RUNTIME``) from the command line ``args`` (its ``--ros-args``; ignored as rclpy
    ignores them with ``use_global_arguments=False``) and ``parameter_overrides``
    (which win, as in ``rclpy.node.Node``). Core defaults: the shipped
    ``config/seca_params.yaml`` (or ``defaults``). Raises :class:`ParamError`."""
    argv = list(args or []) if use_global_arguments else []
    ros: RosArgs = read_ros_args(argv)
    given = ros.overrides(node_class.NAME, namespace)
    given.update({p.name: _plain(p.value) for p in parameter_overrides})
    runtime = set(node_class.RUNTIME)
    declared: list[Declared] = []

    def take(name: str, meta: Any, default: Any, core: bool) -> Any:
        present = name in given
        raw = given.pop(name, None)
        if present and raw is None and meta["rule"] == rules.STRING:
            raw = ""  # `output: ~` in a file, as rcl reads it: an empty text
        value = rules.coerce(name, meta, raw if present else default, core)
        declared.append(Declared(name, meta, value, name not in runtime, core))
        return value

    values = {}
    for f in fields(node_class.Config):
        default = f.default if f.default is not MISSING else f.default_factory()
        values[f.name] = take(f.metadata.get("ros_name", f.name), f.metadata, default, False)
    config = node_class.Config(**values)
    check = getattr(config, "check", None)
    if check is not None:
        check()
    params = None
    if node_class.CORE:
        base = defaults or load_params()
        nested = {group: {f.name: take(f"{group}.{f.name}", f.metadata,
                                       getattr(getattr(base, group), f.name), True)
                          for f in fields(cls)}
                  for group, cls in GROUPS.items()}
        params = params_from_dict(nested)
    for name, value in given.items():
        group, _, key = name.partition(".")
        if name in RCLPY_PARAMETERS:
            rules.coerce(name, {"rule": RCLPY_PARAMETERS[name], "choices": ()}, value)
        elif not (group in GROUPS and key in {f.name for f in fields(GROUPS[group])}):
            raise ParamError(f"{name}: unknown parameter (value {value!r})")
    node_kwargs: dict[str, Any] = {"namespace": namespace,
                                   "use_global_arguments": use_global_arguments}
    cli = param_cli_args(argv)
    if cli is not None:
        node_kwargs["cli_args"] = cli
    overrides = list(parameter_overrides)
    if overrides:
        node_kwargs["parameter_overrides"] = overrides
    return NodeSettings(node_class.NAME, namespace, config, params, tuple(declared),
                        node_kwargs)


def descriptor(name: str, meta: Any, read_only: bool, core: bool = False) -> ParameterDescriptor:
    """The ``ParameterDescriptor`` of one field: type, description with unit, range
    from its limits (for the rule's own bound, e.g. >= 0), read-only flag."""
    rule = meta["rule"]
    ptype = _TYPE_OF_RULE[rule]
    text = rules.describe(meta)
    if rule == rules.CHOICE:
        text += f" (one of: {', '.join(meta['choices'])})"
    elif rule == rules.POSITIVE and limits(meta, core)[0] is None:
        text += " (> 0)"
    d = ParameterDescriptor(name=name, type=ptype.value, description=text, read_only=read_only,
                            additional_constraints=meta.get("constraint", ""))
    lo, hi = limits(meta, core)
    if rule == rules.NONNEGATIVE and lo is None:
        lo = 0.0
    if ptype == Parameter.Type.DOUBLE and (lo is not None or hi is not None):
        d.floating_point_range = [FloatingPointRange(
            from_value=-math.inf if lo is None else float(lo),
            to_value=math.inf if hi is None else float(hi), step=0.0)]
    elif ptype == Parameter.Type.INTEGER and (lo is not None or hi is not None):
        d.integer_range = [IntegerRange(from_value=INT64_MIN if lo is None else int(lo),
                                        to_value=INT64_MAX if hi is None else int(hi), step=1)]
    return d


def declare_parameters(node: Node, declared: Iterable[Declared]) -> None:
    """Declare each checked value with its own descriptor, ignoring rclpy's copy of the
    overrides (the checked value is the one in force)."""
    for d in declared:
        desc = descriptor(d.name, d.meta, d.read_only, d.core)
        if d.meta["rule"] == rules.STRINGS and not d.value:
            # rclpy infers a byte array from [], and a parameter declared by type alone
            # stays "not set": declare the type, set [] while writable, then the real
            # descriptor
            writable = ParameterDescriptor(name=d.name, type=desc.type,
                                           description=desc.description)
            node.declare_parameter(d.name, Parameter.Type.STRING_ARRAY, writable,
                                   ignore_override=True)
            node.set_parameters([Parameter(d.name, Parameter.Type.STRING_ARRAY, [])])
            node.set_descriptor(d.name, desc)
        else:
            node.declare_parameter(d.name, d.value, desc, ignore_override=True)


def ints_as_doubles(node: Node, params: list[Parameter]) -> list[Parameter]:
    """Pre-set callback: an integer for a floating-point parameter becomes a double
    (``ros2 param set ... observer.gamma0 30000`` stores 30000.0)."""
    out = []
    for p in params:
        if p.type_ == Parameter.Type.INTEGER and node.has_parameter(p.name) and (
                node.describe_parameter(p.name).type == Parameter.Type.DOUBLE.value):
            p = Parameter(p.name, Parameter.Type.DOUBLE, float(p.value))
        out.append(p)
    return out


def set_parameters_result(successful: bool, reason: str = "") -> SetParametersResult:
    """``SetParametersResult`` for an ``add_on_set_parameters_callback``."""
    return SetParametersResult(successful=successful, reason=reason)
