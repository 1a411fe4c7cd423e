"""The ``--ros-args`` of a node's command line, read before rclpy and before any node.

:func:`read_ros_args` checks the ``-p`` and ``-r`` rules and the ``--params-file``
files (each refusal one :class:`~seca_ros.errors.ParamError` naming the rule or the
file: rcl's own refusal names neither and has no public exception type), and keeps
what the node's configuration is made of. :meth:`RosArgs.overrides` gives the
parameter values that apply to one node, as rcl and rclpy select them: the params
files' sections whose name matches the node's fully qualified name (``/**``,
``/**/observer``, ``seca: observer:`` nested, ``/*`` one level), in the order the
sections first appear, a later value over an earlier one; then the ``-p`` rules,
which win over every file (rcl merges a ``-p`` into a file's value of another type
by setting a second field of the same variant, and rclpy then reads the first one
set: ``-p observer.gamma0:=abc`` over a file's ``100.0`` came out as 100.0; read
here, ``'abc'`` reaches the rule and is refused). Remaps ``__ns`` and ``__node``
move the name that is matched, as they move the node.
"""

from __future__ import annotations

import re
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from typing import Any

from seca_ros import params as params_mod
from seca_ros.errors import ParamError

# flags of --ros-args that take one argument (rcl's arguments.c)
ROS_FLAGS_WITH_ARG = frozenset({"-r", "--remap", "-p", "--param", "--params-file", "-e",
                                "--enclave", "--log-level", "--log-config-file",
                                "--log-file-name"})


def ros_flags(argv: Sequence[str]) -> Iterator[tuple[str, str | None]]:
    """``(flag, argument)`` of every flag with an argument inside ``--ros-args`` ...
    ``--`` sections of ``argv`` (argument None where the command line ends first)."""
    in_ros, k = False, 0
    while k < len(argv):
        tok = argv[k]
        if tok == "--ros-args":
            in_ros = True
        elif tok == "--" and in_ros:
            in_ros = False
        elif in_ros and tok in ROS_FLAGS_WITH_ARG:
            yield tok, argv[k + 1] if k + 1 < len(argv) else None
            k += 1
        k += 1


def param_cli_args(argv: Sequence[str]) -> list[str] | None:
    """``["--ros-args", "-p", "k:=v", ...]``: the ``-p`` overrides of ``argv`` in order,
    None if there are none. Handed to the node as its own arguments, so that rclpy's
    own parameters (``use_sim_time``) follow a ``-p`` over a file, as :class:`RosArgs`
    reads it."""
    out: list[str] = []
    for flag, arg in ros_flags(argv):
        if flag in ("-p", "--param") and arg is not None:
            out += ["-p", arg]
    return ["--ros-args", *out] if out else None


def check_params_file(path: str) -> dict:
    """A ``--params-file`` in the shape rcl's parser accepts (node name -> mapping with
    ``ros__parameters``, or namespaces holding such), read as rcl reads it; else a
    :class:`ParamError` naming the file."""
    doc = params_mod.read_yaml_file(path)
    if not isinstance(doc, dict) or not doc:
        raise ParamError(f"{path}: expected a ROS 2 parameter file (node name: "
                         f"ros__parameters: ...)")
    _check_section(path, doc, "")
    return doc


def _check_section(path: str, doc: dict, above: str) -> None:
    """Each key is a node name with ``ros__parameters``, or a namespace holding more
    (``seca: observer: ros__parameters:``, as rcl reads nested namespaces)."""
    for name, section in doc.items():
        where = f"{above}/{name}" if above else str(name)
        if not isinstance(section, dict) or not section:
            raise ParamError(f"{path}: section {where!r} has no ros__parameters mapping")
        if "ros__parameters" in section:
            if not isinstance(section["ros__parameters"], dict):
                raise ParamError(f"{path}: section {where!r} has no ros__parameters mapping")
        else:
            _check_section(path, section, where)


def _sections(doc: dict, above: str = "") -> Iterator[tuple[str, dict]]:
    """``(node name, ros__parameters)`` of a checked file, nested namespaces joined."""
    for name, section in doc.items():
        where = f"{above}/{name}" if above else str(name)
        if "ros__parameters" in section:
            yield where, section["ros__parameters"]
        else:
            yield from _sections(section, where)


def _flatten(values: dict, prefix: str = "") -> Iterator[tuple[str, Any]]:
    """``plant: {Rm: 0.35}`` -> ``("plant.Rm", 0.35)``, as rcl names nested parameters."""
    for key, value in values.items():
        name = f"{prefix}{key}"
        if isinstance(value, dict):
            yield from _flatten(value, name + ".")
        else:
            yield name, value


def matches(section: str, fqn: str) -> bool:
    """Does params-file section ``section`` apply to the node ``fqn``? rclcpp's rule
    (parameter_map.cpp): a leading ``/`` added, ``/*`` is one name, ``/**`` any
    number of them."""
    if not section.startswith("/"):
        section = "/" + section
    pattern = re.escape(section).replace(r"/\*\*", "(?:/\\w+)*").replace(r"/\*", "(?:/\\w+)")
    return re.fullmatch(pattern, fqn) is not None


@dataclass(frozen=True)
class RosArgs:
    """What ``--ros-args`` say about parameters and names, checked."""

    #: (section name, {parameter: value}) in the order the sections first appear
    sections: list[tuple[str, dict[str, Any]]] = field(default_factory=list)
    #: (node name or "", parameter, value) of each ``-p``, in order
    rules: list[tuple[str, str, Any]] = field(default_factory=list)
    #: (node name or "", from, to) of each ``-r``, in order
    remaps: list[tuple[str, str, str]] = field(default_factory=list)

    def names(self, name: str, namespace: str) -> tuple[str, str]:
        """``(name, namespace)`` of a node after the ``__node``/``__ns`` remaps (the
        first that applies, as rcl takes it)."""
        new_name = new_ns = None
        for node, src, dst in self.remaps:
            if node and node != name:
                continue
            if src in ("__node", "__name") and new_name is None:
                new_name = dst
            elif src == "__ns" and new_ns is None:
                new_ns = dst
        return new_name or name, new_ns or namespace

    def overrides(self, name: str, namespace: str) -> dict[str, Any]:
        """The parameter values given to node ``name`` in ``namespace``: the matching
        file sections, then the ``-p`` rules (see the module docstring)."""
        name, namespace = self.names(name, namespace)
        ns = "/" + namespace.strip("/") if namespace.strip("/") else ""
        fqn = f"{ns}/{name}"
        values: dict[str, Any] = {}
        for section, section_values in self.sections:
            if matches(section, fqn):
                values.update(section_values)
        for node, key, value in self.rules:
            if not node or node == name:
                values[key] = value
        return values


def read_ros_args(argv: Sequence[str]) -> RosArgs:
    """The ``-p``, ``-r`` and ``--params-file`` of ``argv``, checked before rcl sees them
    (``-p interface:=`` is rcl's "Couldn't parse parameter override rule"; here each
    refusal is a :class:`ParamError` naming the key, the rule or the file)."""
    merged: dict[str, dict[str, Any]] = {}
    rules: list[tuple[str, str, Any]] = []
    remaps: list[tuple[str, str, str]] = []
    for flag, arg in ros_flags(argv):
        if arg is None:
            continue
        if flag in ("-p", "--param"):
            name, sep, text = arg.partition(":=")
            if not sep or not name:
                raise ParamError(f"-p {arg}: expected name:=value")
            node, _, key = name.rpartition(":")
            if not text.strip():
                raise ParamError(f"{key}: empty value in -p {arg} "
                                 f"(an empty text is -p \"{name}:=''\")")
            rules.append((node, key, params_mod.read_yaml_value(text, f"-p {arg}")))
        elif flag in ("-r", "--remap"):
            lhs, sep, rhs = arg.partition(":=")
            if not sep or not lhs or not rhs:
                raise ParamError(f"-r {arg}: expected from:=to")
            node, _, src = lhs.rpartition(":")
            remaps.append((node, src, rhs))
        elif flag == "--params-file":
            for section, values in _sections(check_params_file(arg)):
                merged.setdefault(section, {}).update(_flatten(values))
    return RosArgs(list(merged.items()), rules, remaps)


def check_ros_args(argv: Sequence[str]) -> None:
    """:func:`read_ros_args` for its refusals only."""
    read_ros_args(argv)
