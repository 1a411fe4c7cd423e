"""rosbag2 metadata: ``metadata.yaml``, the MCAP ``rosbag2`` record and QoS profiles.

Written exactly as rosbag2 of Jazzy writes them (``ros2/rosbag2``, branch
``jazzy``): ``rosbag2_storage/include/rosbag2_storage/yaml.hpp`` (the keys of
``convert<BagMetadata>``, ``convert<TopicMetadata>``, version 9),
``rosbag2_storage/src/rosbag2_storage/qos.cpp`` (a QoS profile: policy names in
lower case, durations as ``sec``/``nsec``) and
``rosbag2_storage_mcap/src/mcap_storage.cpp``:

- ``metadata.yaml`` and the MCAP metadata record ``rosbag2``
  (``serialized_metadata``) hold ``offered_qos_profiles`` as a YAML *sequence*
  (version >= 9 is decoded as one);
- each MCAP channel's ``offered_qos_profiles`` stays the YAML *string* of that
  sequence (``serialize_rclcpp_qos_vector``), beside ``topic_type_hash``;
- ``type_description_hash`` is the RIHS01 hash of the type, ``ros_distro`` the
  distribution the bag was made on.

Reading is lenient: versions <= 8 (QoS as a string, policies as rmw enum
integers) and broken or foreign ``metadata.yaml`` files are accepted, the latter
with a warning (the MCAP files are the authority on what a bag holds).
"""

from __future__ import annotations

import copy
import functools
import os
from collections.abc import Iterable
from dataclasses import dataclass
from importlib import metadata
from pathlib import Path
from typing import Any

import yaml

from seca_ros import inputs
from seca_ros.outdir import write_file_atomically

METADATA_VERSION = 9
STORAGE_IDENTIFIER = "mcap"
METADATA_FILE = "metadata.yaml"
# rmw's "infinite" duration (RMW_DURATION_INFINITE) as rosbag2 writes it: INT64_MAX ns
INFINITE = {"sec": 9223372036, "nsec": 854775807}
# rmw enum values (rmw/types.h), for bags of metadata version <= 8
_HISTORY = {0: "system_default", 1: "keep_last", 2: "keep_all", 3: "unknown"}
_RELIABILITY = {0: "system_default", 1: "reliable", 2: "best_effort", 3: "unknown",
                4: "best_available"}  # fmt: skip
_DURABILITY = {0: "system_default", 1: "transient_local", 2: "volatile", 3: "unknown",
               4: "best_available"}  # fmt: skip
_LIVELINESS = {0: "system_default", 1: "automatic", 3: "manual_by_topic", 4: "unknown",
               5: "best_available"}  # fmt: skip


@functools.lru_cache(maxsize=1)
def ros_distro() -> str:
    """The ROS 2 distribution this process runs on: ``ROS_DISTRO`` (what rosbag2
    stores), else the one of the installed rclpy wheel (``ros-<distro>-rclpy``),
    else empty (rosbag2 also stores an empty string then)."""
    env = os.environ.get("ROS_DISTRO", "").strip()
    if env:
        return env
    # The first distribution on sys.path named ros-<distro>-rclpy, by its metadata's
    # Name (case-blind, "_" as "-", as pip normalises names); reading the installed
    # distributions' metadata costs 0.05-0.09 s, once per process (lru_cache).
    for dist in metadata.distributions():
        try:
            name = (dist.metadata.get("Name") or "").lower().replace("_", "-")
        except OSError:     # a folder without metadata: importlib_metadata's finder raises
            continue
        if name.startswith("ros-") and name.endswith("-rclpy") and name.count("-") == 2:
            return name.split("-")[1]
    return ""


def qos_profile(
    *,
    reliability: str = "reliable",
    durability: str = "volatile",
    history: str = "keep_last",
    depth: int = 10,
) -> dict[str, Any]:
    """One publisher profile as ``convert<rclcpp::QoS>::encode`` (version 9) writes it."""
    return {
        "history": history,
        "depth": int(depth),
        "reliability": reliability,
        "durability": durability,
        "deadline": dict(INFINITE),
        "lifespan": dict(INFINITE),
        "liveliness": "automatic",
        "liveliness_lease_duration": dict(INFINITE),
        "avoid_ros_namespace_conventions": False,
    }


def qos_list_yaml(profiles: Iterable[dict[str, Any]]) -> str:
    """The per-channel string form (``serialize_rclcpp_qos_vector``): the YAML of the
    sequence, block style; an empty list is ``[]``, as yaml-cpp emits it."""
    profiles = [dict(p) for p in profiles]
    if not profiles:
        return "[]"
    return yaml.safe_dump(profiles, sort_keys=False, default_flow_style=False).rstrip("\n")


def qos_profile_yaml(count: int = 1, **policies: Any) -> str:
    """``count`` identical profiles (see :func:`qos_profile`) as the per-channel string."""
    return qos_list_yaml([qos_profile(**policies)] * count)


DEFAULT_QOS = qos_profile_yaml()


def _policy(value: Any, names: dict[int, str]) -> str:
    if isinstance(value, bool):
        return "unknown"
    if isinstance(value, int):
        return names.get(value, "unknown")
    text = str(value).strip().lower()
    if text.isdigit():
        return names.get(int(text), "unknown")
    return text


def parse_qos(value: Any) -> list[dict[str, Any]]:
    """``offered_qos_profiles`` in any form rosbag2 ever wrote (a YAML sequence,
    its string, policies as names or rmw enum integers) as a list of profiles with
    policy names (``"reliable"``, ``"transient_local"``, ...). Unreadable: ``[]``."""
    if isinstance(value, str):
        return copy.deepcopy(_parse_qos_text(value))
    return _parse_qos_list(value)


@functools.lru_cache(maxsize=256)
def _parse_qos_text(text: str) -> list[dict[str, Any]]:
    # a bag repeats a few QoS strings on every channel and in two metadata copies:
    # parsed once each (pure-Python YAML costs 3 ms a string)
    if not text.strip():
        return []
    try:
        value = inputs.load_yaml(text, "offered_qos_profiles")   # a bag's text: limits
    except inputs.InputError:
        return []
    return _parse_qos_list(value)


def _parse_qos_list(value: Any) -> list[dict[str, Any]]:
    if not isinstance(value, list):
        return []
    out = []
    for p in value:
        if not isinstance(p, dict):
            continue
        q = dict(p)
        for key, names in (("history", _HISTORY), ("reliability", _RELIABILITY),
                           ("durability", _DURABILITY), ("liveliness", _LIVELINESS)):
            if key in q:
                q[key] = _policy(q[key], names)
        out.append(q)
    return out


@dataclass(eq=False)
class Connection:
    """One topic of a bag, as rosbags' ``Connection``: what
    :meth:`~seca_ros.io.bag.BagWriter.add_topic` returns and
    :meth:`~seca_ros.io.bag.BagWriter.write` takes, and what
    :meth:`~seca_ros.io.bag.BagReader.messages` yields with each message. ROS type
    (``pkg/msg/Type``), message count, the publishers' QoS (the per-channel YAML
    string) and the type's RIHS01 hash. Compared by identity (one object a topic of
    one bag)."""

    topic: str
    msgtype: str
    count: int = 0
    qos: str = ""
    serialization_format: str = "cdr"
    type_description_hash: str = ""

    @property
    def qos_profiles(self) -> list[dict[str, Any]]:
        """The offered QoS profiles, parsed (:func:`parse_qos`)."""
        return parse_qos(self.qos)


@dataclass
class FileStats:
    """Messages and log-time range [ns] of one ``.mcap`` file of a bag."""

    path: str
    count: int = 0
    start_ns: int | None = None
    end_ns: int | None = None

    def add(self, t: int) -> None:
        self.count += 1
        if self.start_ns is None or t < self.start_ns:
            self.start_ns = t
        if self.end_ns is None or t > self.end_ns:
            self.end_ns = t


def metadata_dict(
    topics: Iterable[Connection],
    files: list[FileStats],
    custom: dict[str, str] | None = None,
    compression_format: str = "",
) -> dict[str, Any]:
    """The ``rosbag2_bagfile_information`` mapping, keys in ``convert<BagMetadata>::encode``
    order. Times are unsigned in rosbag2's decoder: never negative here."""
    starts = [f.start_ns for f in files if f.start_ns is not None]
    ends = [f.end_ns for f in files if f.end_ns is not None]
    start = min(starts) if starts else 0
    duration = max(ends) - start if ends else 0
    return {
        "version": METADATA_VERSION,
        "storage_identifier": STORAGE_IDENTIFIER,
        "duration": {"nanoseconds": max(0, int(duration))},
        "starting_time": {"nanoseconds_since_epoch": max(0, int(start))},
        "message_count": int(sum(f.count for f in files)),
        "topics_with_message_count": [
            {
                "topic_metadata": {
                    "name": t.topic,
                    "type": t.msgtype,
                    "serialization_format": t.serialization_format,
                    "offered_qos_profiles": t.qos_profiles,
                    "type_description_hash": t.type_description_hash,
                },
                "message_count": int(t.count),
            }
            for t in topics
        ],
        # file-level compression only ("" with MCAP's own chunk compression, as rosbag2)
        "compression_format": compression_format,
        "compression_mode": "",
        "relative_file_paths": [f.path for f in files],
        "files": [
            {
                "path": f.path,
                "starting_time": {"nanoseconds_since_epoch": max(0, int(f.start_ns or 0))},
                "duration": {"nanoseconds": max(0, int((f.end_ns or 0) - (f.start_ns or 0)))},
                "message_count": int(f.count),
            }
            for f in files
        ],
        "custom_data": dict(custom) if custom else None,  # yaml-cpp writes an empty map as ~
        "ros_distro": ros_distro(),
    }


def dump(info: dict[str, Any]) -> str:
    """YAML text of a metadata mapping (block style, keys in order)."""
    return yaml.safe_dump(info, sort_keys=False, default_flow_style=False)


def write_metadata_yaml(directory: Path, info: dict[str, Any]) -> None:
    """Atomically replace ``metadata.yaml``: a crash or a full disk never leaves half a
    file, nor a temporary one (:func:`seca_ros.outdir.write_file_atomically`;
    an :class:`OSError` if it cannot be written)."""
    write_file_atomically(directory / METADATA_FILE,
                          dump({"rosbag2_bagfile_information": info}), fsync=False)


def read_metadata_yaml(directory: Path) -> tuple[dict[str, Any] | None, str | None]:
    """``(rosbag2_bagfile_information, problem)``: the mapping when it is one, else
    ``None`` and a one-line reason (missing file: ``(None, None)``)."""
    path = directory / METADATA_FILE
    if not os.path.lexists(path):
        return None, None
    try:
        doc = inputs.read_yaml(path, "", inputs.METADATA_FILE_MAX)
    except inputs.InputError as exc:
        reason = str(exc).removeprefix(f"{inputs.shown(path)}: ")
        return None, f"{inputs.shown(path)}: unreadable ({reason}); using the .mcap files"
    info = doc.get("rosbag2_bagfile_information") if isinstance(doc, dict) else None
    if not isinstance(info, dict):
        return None, f"{path}: not rosbag2 metadata (no rosbag2_bagfile_information mapping); using the .mcap files"  # noqa: E501
    return info, None


def listed_files(info: dict[str, Any]) -> list[str] | None:
    """File names a metadata mapping lists (``relative_file_paths``), or ``None``."""
    paths = info.get("relative_file_paths")
    if not isinstance(paths, list) or not all(isinstance(p, str) for p in paths):
        return None
    return [Path(p).name for p in paths]
