"""Complete ``ros2msg`` message definitions, read from the installed interface packages.

MCAP files of the ``ros2`` profile carry, per schema, the ``.msg`` text of the
type followed by every type it uses, recursively. Readers that have no ROS
installation (Foxglove, ``mcap-ros2-support``, ``rosbags``) build their decoders
from that text, so it must be the real definition, never a hand-written copy.

The concatenation follows rosbag2_storage_mcap's ``MessageDefinitionCache``
exactly, so that our bags carry the very schema bytes ``ros2 bag record`` writes:
the root file's text, then for each dependency (the sorted set of non-primitive
field types, depth first, each type once) ``"\\n" + 80 "=" + "\\nMSG: <name>\\n"``
and that type's text, where ``<name>`` is the field type as written in the
``.msg`` file (``pkg/Type``; a bare ``Type`` gets the current package).

The ``.msg`` files are looked up as ``<prefix>/share/<pkg>/msg/<Type>.msg`` for
each prefix on ``AMENT_PREFIX_PATH`` (via ``ament_index_python`` when it is
importable) and then ``sys.prefix``: the ROS 2 wheels install them there.
"""

from __future__ import annotations

import functools
import json
import os
import re
import sys
from pathlib import Path

from ament_index_python.packages import PackageNotFoundError, get_package_share_directory

from seca_ros.errors import SecaError

SEPARATOR = "=" * 80 + "\n"
PRIMITIVE_TYPES = frozenset(
    {
        "bool", "byte", "char", "float32", "float64", "int8", "uint8",
        "int16", "uint16", "int32", "uint32", "int64", "uint64", "string",
    }
)  # fmt: skip
# the same patterns rosbag2_storage_mcap matches with std::regex
_TYPENAME = re.compile(r"^([a-zA-Z][a-zA-Z0-9_]*)/((?:msg|srv)/)?([a-zA-Z][a-zA-Z0-9_]*)$")
_FIELD_TYPE = re.compile(r"(?:^|\n)\s*([a-zA-Z0-9_/]+)(?:\[[^\]]*\])?\s+")
_MAX_DEPTH = 50


class MessageDefinitionError(SecaError, LookupError):
    """A type whose ``.msg`` file cannot be found or parsed; one-line message."""


def split_type(msgtype: str) -> tuple[str, str, str]:
    """``"pkg/msg/Type"`` or ``"pkg/Type"`` -> ``(pkg, "msg", Type)``."""
    match = _TYPENAME.match(msgtype)
    if match is None:
        raise MessageDefinitionError(f"message type name {msgtype!r} is not pkg/msg/Type")
    return match.group(1), (match.group(2) or "msg/").rstrip("/"), match.group(3)


def normalize_type(msgtype: str) -> str:
    """The ``pkg/msg/Type`` form rosbag2 stores in metadata and MCAP schema names."""
    pkg, ns, name = split_type(msgtype)
    return f"{pkg}/{ns}/{name}"


def _prefixes() -> list[Path]:
    prefixes = [Path(p) for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep) if p]
    prefixes.append(Path(sys.prefix))
    return prefixes


def _share_dir(package: str) -> Path | None:
    if os.environ.get("AMENT_PREFIX_PATH"):
        try:
            return Path(get_package_share_directory(package))
        except PackageNotFoundError:  # not indexed there: try the plain prefixes
            pass
    for prefix in _prefixes():
        share = prefix / "share" / package
        if share.is_dir():
            return share
    return None


@functools.lru_cache(maxsize=256)
def message_text(msgtype: str) -> str:
    """The verbatim text of one ``.msg`` file (no dependencies)."""
    pkg, ns, name = split_type(msgtype)
    share = _share_dir(pkg)
    if share is None:
        raise MessageDefinitionError(
            f"interface package {pkg!r} is not installed (no share/{pkg} on AMENT_PREFIX_PATH "
            f"or in {sys.prefix})"
        )
    path = share / ns / f"{name}.msg"
    try:
        return path.read_text(encoding="utf-8")
    except OSError as exc:
        raise MessageDefinitionError(f"no definition for {msgtype}: {path} unreadable") from exc


def dependencies(text: str, package: str) -> list[str]:
    """Non-primitive field types of a ``.msg`` text, sorted as std::set<std::string> sorts."""
    deps = set()
    for match in _FIELD_TYPE.finditer(text):
        ftype = match.group(1)
        if ftype in PRIMITIVE_TYPES:
            continue
        deps.add(ftype if "/" in ftype else f"{package}/{ftype}")
    return sorted(deps)  # byte-wise order, as std::string's operator<


@functools.lru_cache(maxsize=128)
def full_definition(msgtype: str) -> str:
    """The complete ``ros2msg`` schema text of ``msgtype`` (e.g. ``sensor_msgs/msg/JointState``)."""
    seen: set[str] = set()

    def append(name: str, depth: int) -> str:
        if depth <= 0:
            raise MessageDefinitionError(f"definition of {msgtype} nests deeper than {_MAX_DEPTH}")
        text = message_text(name)
        result = text
        for dep in dependencies(text, split_type(name)[0]):
            if dep not in seen:
                seen.add(dep)
                result += "\n" + SEPARATOR + f"MSG: {dep}\n" + append(dep, depth - 1)
        return result

    return append(msgtype, _MAX_DEPTH)


@functools.lru_cache(maxsize=128)
def type_description_hash(msgtype: str) -> str:
    """The RIHS01 type hash of ``msgtype`` (``RIHS01_<64 hex>``) as the installed
    interface package declares it (``share/<pkg>/msg/<Type>.json``, written by
    rosidl since Iron: the value rosbag2 records from the publishers' endpoint
    info); empty when the package ships no such file (as rosbag2 then records)."""

    try:
        pkg, ns, name = split_type(msgtype)
    except MessageDefinitionError:
        return ""
    share = _share_dir(pkg)
    if share is None:
        return ""
    try:
        doc = json.loads((share / ns / f"{name}.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return ""
    wanted = f"{pkg}/{ns}/{name}"
    for entry in doc.get("type_hashes", []) if isinstance(doc, dict) else []:
        if isinstance(entry, dict) and entry.get("type_name") == wanted:
            value = entry.get("hash_string", "")
            return value if isinstance(value, str) and value.startswith("RIHS01_") else ""
    return ""
