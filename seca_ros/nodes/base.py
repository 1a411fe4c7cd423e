"""The base class of the six nodes: a ``rclpy.node.Node`` built from checked settings.

A node class names itself (``NAME``), its own configuration (``Config``, a frozen
dataclass of :func:`~seca_ros.params.rule_field` fields), whether it takes the core
groups (``CORE``) and the parameters it accepts while it runs (``RUNTIME``).
:func:`~seca_ros.nodes.parameters.load_settings` checks the configuration from the
command line before the node exists; the node's ``__init__(settings, **node_kwargs)``
opens what it needs from ``settings.config`` (a bag, a bus, a state file: bad input
there is refused before the node exists too), then calls ``super().__init__``, which
builds the rclpy node, declares the parameters with their descriptors and checks
run-time changes by the same rules. :meth:`SecaNode.close` releases what the node
holds; the runtime calls it before it destroys the node.
"""

from __future__ import annotations

from dataclasses import fields
from typing import Any

from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter

from seca_ros import fields as rules
from seca_ros.errors import ParamError
from seca_ros.nodes.parameters import (
    NodeSettings,
    declare_parameters,
    ints_as_doubles,
    set_parameters_result,
)
from seca_ros.params import GROUPS, SecaParams


def steady_clock() -> Clock:
    """Wall-clock pacing for timers that must not follow ``/clock`` (diagnostics, queues)."""
    return Clock(clock_type=ClockType.STEADY_TIME)


class SecaNode(Node):
    """Base of the nodes: namespace ``/seca`` by default, the parameters of ``settings``
    declared once, run-time changes checked by the same rules.

    ``RUNTIME``: parameter names the node accepts while it runs; it applies them
    in :meth:`apply_runtime` (returning a reason refuses them). ``use_sim_time``
    is always settable, as rclpy's TimeSource handles it.
    """

    NAME: str
    Config: type
    CORE: bool = False
    RUNTIME: frozenset[str] = frozenset()

    def __init__(self, settings: NodeSettings, **node_kwargs: Any) -> None:
        super().__init__(settings.name, **{**settings.node_kwargs, **node_kwargs})
        self.cfg = settings.config
        self.params: SecaParams | None = settings.params
        declare_parameters(self, settings.declared)
        self.add_pre_set_parameters_callback(lambda ps: ints_as_doubles(self, ps))
        self.add_on_set_parameters_callback(self._on_set_parameters)

    def close(self) -> None:
        """Release what the node holds (a bag, a bus, ...); called once by the runtime
        (:func:`~seca_ros.nodes.runtime.teardown`) before the node is destroyed."""

    def hardware_id(self) -> str:
        """The ``hardware_id`` parameter, or the namespace without its leading slash."""
        return self.cfg.hardware_id or self.get_namespace().strip("/") or "seca"

    def _on_set_parameters(self, params: list[Parameter]) -> Any:
        changes: dict[str, Any] = {}
        for p in params:
            if p.name == "use_sim_time":
                continue  # rclpy's TimeSource applies it (type checked by its descriptor)
            if p.name not in self.RUNTIME:
                return set_parameters_result(False, f"{p.name}: not changeable at run time")
            try:
                changes[p.name] = rules.coerce(p.name, self._meta(p.name), p.value,
                                                    core=self.params is not None)
            except ParamError as exc:
                return set_parameters_result(False, str(exc))
        if changes:
            reason = self.apply_runtime(changes)
            if reason:
                self.get_logger().warn(f"parameter change refused: {reason}")
                return set_parameters_result(False, reason)
        return set_parameters_result(True)

    def _meta(self, name: str) -> Any:
        group, _, key = name.partition(".")
        if group in GROUPS:
            return next(f.metadata for f in fields(GROUPS[group]) if f.name == key)
        return next(f.metadata for f in fields(self.Config)
                    if f.metadata.get("ros_name", f.name) == name)

    def apply_runtime(self, changes: dict[str, Any]) -> str | None:
        """Apply checked run-time changes ``name -> value``; a reason refuses them all."""
        return f"{', '.join(changes)}: not changeable at run time"
