"""rosbag2 Jazzy's metadata decoder, re-implemented in Python from its C++ sources.

Written from ros2/rosbag2, branch ``jazzy`` (not from our writer):

- ``rosbag2_storage/include/rosbag2_storage/yaml.hpp``: ``convert<BagMetadata>::decode``,
  ``convert<TopicInformation>``, ``convert<TopicMetadata>::decode`` (version switches:
  QoS a YAML sequence from version 9, a string from 4; ``type_description_hash``
  from 7; ``compression_*`` from 3, ``files`` from 5, ``custom_data`` from 6,
  ``ros_distro`` from 8), ``convert<FileInformation>``, ``convert<std::chrono::nanoseconds>``
  and the time point (``as<uint64_t>``), ``convert<std::unordered_map<...>>``;
- ``rosbag2_storage/include/rosbag2_storage/qos.hpp``: ``decode_for_version`` (an
  undefined node throws);
- ``rosbag2_storage/src/rosbag2_storage/qos.cpp``: ``convert<rclcpp::QoS>::decode``
  (history as an int means version 8 enums, else policy names through
  ``rmw_qos_*_policy_from_str``; ``depth`` only for keep_last; durations
  ``sec``/``nsec`` as ``uint64_t``; ``avoid_ros_namespace_conventions`` as bool),
  ``convert<std::vector<rclcpp::QoS>>::decode`` (must be a sequence),
  ``to_rclcpp_qos_vector`` (an empty string is no profile);
- ``rosbag2_storage/src/rosbag2_storage/metadata_io.cpp``: ``read_metadata``
  (``yaml_file["rosbag2_bagfile_information"].as<BagMetadata>()``);
- ``rosbag2_storage_mcap/src/mcap_storage.cpp``: ``read_metadata`` (the
  ``rosbag2`` metadata record's ``serialized_metadata``, then per channel a schema
  is required, ``offered_qos_profiles`` through ``to_rclcpp_qos_vector``,
  ``topic_type_hash``) and ``update_metadata`` (the record rosbag2 writes holds
  only ``serialized_metadata``).

yaml-cpp's conversions are mirrored on the YAML *node* graph (``yaml.compose``),
so that a null, an empty quoted string, a sequence and a scalar are told apart as
yaml-cpp tells them apart (``as<std::string>`` refuses a null or a map).
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field

import yaml

_NULLS = {"~", "null", "Null", "NULL", ""}
_TRUE = {"y", "Y", "yes", "Yes", "YES", "true", "True", "TRUE", "on", "On", "ON"}
_FALSE = {"n", "N", "no", "No", "NO", "false", "False", "FALSE", "off", "Off", "OFF"}
_INT = re.compile(r"^[-+]?(0x[0-9a-fA-F]+|0o?[0-7]+|[0-9]+)$")
# rmw/src/qos_string_conversions.c (rmw_qos_*_policy_from_str): anything else is UNKNOWN
HISTORY = {"system_default": 0, "keep_last": 1, "keep_all": 2}
RELIABILITY = {"system_default": 0, "reliable": 1, "best_effort": 2, "best_available": 4}
DURABILITY = {"system_default": 0, "transient_local": 1, "volatile": 2, "best_available": 4}
LIVELINESS = {"system_default": 0, "automatic": 1, "manual_by_topic": 3, "best_available": 5}
UNKNOWN = -1
INFINITE = (9223372036, 854775807)
_FOXY_INFINITE = {(0x7FFFFFFFFFFFFFFF // 1_000_000_000, 0x7FFFFFFFFFFFFFFF % 1_000_000_000),
                  (0x7FFFFFFF, 0xFFFFFFFF), (0x7FFFFFFF, 0x7FFFFFFF)}  # fmt: skip


class BadConversion(Exception):
    """yaml-cpp's TypedBadConversion / InvalidNode: what makes ``ros2 bag`` stop."""


class Node:
    """A yaml-cpp ``YAML::Node`` over a PyYAML node (``None``: undefined)."""

    def __init__(self, node: yaml.Node | None, where: str = "") -> None:
        self.node = node
        self.where = where

    def __getitem__(self, key: str) -> Node:
        if isinstance(self.node, yaml.MappingNode):
            for k, v in self.node.value:
                if isinstance(k, yaml.ScalarNode) and k.value == key:
                    return Node(v, f"{self.where}.{key}")
        return Node(None, f"{self.where}.{key}")

    @property
    def defined(self) -> bool:
        return self.node is not None

    @property
    def is_null(self) -> bool:
        return (
            isinstance(self.node, yaml.ScalarNode)
            and self.node.style is None
            and self.node.value in _NULLS
        )

    @property
    def is_scalar(self) -> bool:
        return isinstance(self.node, yaml.ScalarNode) and not self.is_null

    @property
    def is_sequence(self) -> bool:
        return isinstance(self.node, yaml.SequenceNode)

    @property
    def is_map(self) -> bool:
        return isinstance(self.node, yaml.MappingNode)

    def fail(self, what: str) -> BadConversion:
        return BadConversion(f"{self.where or '<root>'}: bad conversion to {what}")

    def as_str(self) -> str:
        if not self.defined or not self.is_scalar:
            raise self.fail("std::string")
        return self.node.value

    def as_int(self, bits: int = 32, unsigned: bool = False) -> int:
        if not self.defined or not self.is_scalar or not _INT.match(self.node.value):
            raise self.fail(f"{'u' if unsigned else ''}int{bits}")
        text = self.node.value
        if unsigned and text.startswith("-"):
            raise self.fail(f"uint{bits} (negative)")
        value = int(text, 0) if text.lstrip("+-").startswith("0x") else int(text)
        lo, hi = (0, 2**bits - 1) if unsigned else (-(2 ** (bits - 1)), 2 ** (bits - 1) - 1)
        if not lo <= value <= hi:
            raise self.fail(f"{'u' if unsigned else ''}int{bits} (out of range)")
        return value

    def try_int(self) -> int | None:
        """``convert<int>::decode`` (returns false instead of throwing)."""
        try:
            return self.as_int()
        except BadConversion:
            return None

    def as_bool(self) -> bool:
        if self.is_scalar and self.node.value in _TRUE:
            return True
        if self.is_scalar and self.node.value in _FALSE:
            return False
        raise self.fail("bool")

    def items(self) -> list[Node]:
        if not self.is_sequence:
            raise self.fail("std::vector (not a sequence)")
        return [Node(v, f"{self.where}[{i}]") for i, v in enumerate(self.node.value)]

    def as_str_list(self) -> list[str]:
        return [n.as_str() for n in self.items()]

    def as_str_map(self) -> dict[str, str]:
        if not self.defined:
            raise self.fail("std::unordered_map")
        if self.is_map:
            return {Node(k).as_str(): Node(v, f"{self.where}.{k.value}").as_str()
                    for k, v in self.node.value}  # fmt: skip
        if self.is_sequence and self.node.value:
            raise self.fail("std::unordered_map (a sequence)")
        return {}  # a null or scalar node iterates as empty


def load(text: str | bytes) -> Node:
    """``YAML::Load``."""
    return Node(yaml.compose(text))


@dataclass
class QoS:
    history: int
    depth: int
    reliability: int
    durability: int
    deadline: tuple[int, int]
    lifespan: tuple[int, int]
    liveliness: int
    liveliness_lease_duration: tuple[int, int]
    avoid_ros_namespace_conventions: bool


def _policy(node: Node, names: dict[str, int]) -> int:
    return names.get(node.as_str(), UNKNOWN)


def _time(node: Node) -> tuple[int, int]:
    t = (node["sec"].as_int(64, True), node["nsec"].as_int(64, True))
    return INFINITE if t in _FOXY_INFINITE else t


def decode_qos(node: Node) -> QoS:
    """``convert<rclcpp::QoS>::decode`` (qos.cpp)."""
    if not node.defined:
        raise node.fail("Rosbag2QoS (undefined)")
    history_int = node["history"].try_int()
    if history_int is not None and 0 <= history_int <= 3:
        history, version = history_int, 8
    else:
        history, version = _policy(node["history"], HISTORY), 9
    if version <= 8:
        reliability = node["reliability"].as_int()
        durability = node["durability"].as_int()
        liveliness = node["liveliness"].as_int()
    else:
        reliability = _policy(node["reliability"], RELIABILITY)
        durability = _policy(node["durability"], DURABILITY)
        liveliness = _policy(node["liveliness"], LIVELINESS)
    depth = node["depth"].as_int() if history == HISTORY["keep_last"] else 0
    return QoS(
        history, depth, reliability, durability,
        _time(node["deadline"]), _time(node["lifespan"]), liveliness,
        _time(node["liveliness_lease_duration"]),
        node["avoid_ros_namespace_conventions"].as_bool(),
    )  # fmt: skip


def decode_qos_vector(node: Node) -> list[QoS]:
    """``decode_for_version<std::vector<rclcpp::QoS>>``."""
    if not node.defined:
        raise node.fail("std::vector<rclcpp::QoS> (undefined)")
    return [decode_qos(n) for n in node.items()]


def to_rclcpp_qos_vector(serialized: str) -> list[QoS]:
    """qos.cpp ``to_rclcpp_qos_vector``: an empty string is no profile."""
    if serialized == "":
        return []
    return decode_qos_vector(load(serialized))


@dataclass
class TopicMetadata:
    name: str
    type: str
    serialization_format: str
    offered_qos_profiles: list[QoS]
    type_description_hash: str


def decode_topic_metadata(node: Node, version: int) -> TopicMetadata:
    """``convert<TopicMetadata>::decode`` (yaml.hpp)."""
    if not node.defined:
        raise node.fail("TopicMetadata (undefined)")
    name = node["name"].as_str()
    type_ = node["type"].as_str()
    fmt = node["serialization_format"].as_str()
    qos: list[QoS] = []
    if version >= 9:
        qos = decode_qos_vector(node["offered_qos_profiles"])
    elif version >= 4:
        qos = to_rclcpp_qos_vector(node["offered_qos_profiles"].as_str())
    type_hash = node["type_description_hash"].as_str() if version >= 7 else ""
    return TopicMetadata(name, type_, fmt, qos, type_hash)


@dataclass
class FileInformation:
    path: str
    starting_time_ns: int
    duration_ns: int
    message_count: int


@dataclass
class BagMetadata:
    version: int
    storage_identifier: str
    duration_ns: int
    starting_time_ns: int
    message_count: int
    topics: list[tuple[TopicMetadata, int]]
    relative_file_paths: list[str]
    compression_format: str = ""
    compression_mode: str = ""
    files: list[FileInformation] = field(default_factory=list)
    custom_data: dict[str, str] = field(default_factory=dict)
    ros_distro: str = ""


def decode_bag_metadata(node: Node) -> BagMetadata:
    """``convert<BagMetadata>::decode`` (yaml.hpp)."""
    version = node["version"].as_int()
    meta = BagMetadata(
        version,
        node["storage_identifier"].as_str(),
        node["duration"]["nanoseconds"].as_int(64, True),
        node["starting_time"]["nanoseconds_since_epoch"].as_int(64, True),
        node["message_count"].as_int(64, True),
        [],
        [],
    )
    topics = node["topics_with_message_count"]
    if not topics.defined:
        raise topics.fail("std::vector<TopicInformation> (undefined)")
    for t in topics.items():
        topic = decode_topic_metadata(t["topic_metadata"], version)
        meta.topics.append((topic, t["message_count"].as_int(64, True)))
    meta.relative_file_paths = node["relative_file_paths"].as_str_list()
    if version >= 3:
        meta.compression_format = node["compression_format"].as_str()
        meta.compression_mode = node["compression_mode"].as_str()
    if version >= 5:
        for f in node["files"].items():
            meta.files.append(
                FileInformation(
                    f["path"].as_str(),
                    f["starting_time"]["nanoseconds_since_epoch"].as_int(64, True),
                    f["duration"]["nanoseconds"].as_int(64, True),
                    f["message_count"].as_int(64, True),
                )
            )
    if version >= 6:
        meta.custom_data = node["custom_data"].as_str_map()
    if version >= 8:
        meta.ros_distro = node["ros_distro"].as_str()
    return meta


def read_metadata_yaml(text: str | bytes) -> BagMetadata:
    """``MetadataIo::read_metadata`` (metadata_io.cpp)."""
    return decode_bag_metadata(load(text)["rosbag2_bagfile_information"])


def read_mcap_metadata(path) -> tuple[BagMetadata | None, list[tuple[TopicMetadata, int]]]:
    """``MCAPStorage::read_metadata`` (mcap_storage.cpp) on one ``.mcap`` file: the
    ``rosbag2`` record decoded as BagMetadata, and per channel the topic metadata it
    builds (schema required; ``offered_qos_profiles`` through
    ``to_rclcpp_qos_vector``; ``topic_type_hash``) with its message count."""
    from mcap.reader import make_reader

    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        if summary is None or summary.statistics is None:
            raise BadConversion(f"{path}: no summary/statistics (ros2 bag cannot open it)")
        meta = None
        for record in reader.iter_metadata():
            if record.name == "rosbag2":
                if set(record.metadata) != {"serialized_metadata"}:
                    raise BadConversion(f"rosbag2 record keys {sorted(record.metadata)}")
                meta = decode_bag_metadata(load(record.metadata["serialized_metadata"]))
        topics = []
        for cid, ch in summary.channels.items():
            schema = summary.schemas.get(ch.schema_id)
            if schema is None:
                raise BadConversion(f"Could not find schema for topic {ch.topic}")
            qos = to_rclcpp_qos_vector(ch.metadata["offered_qos_profiles"]) if (
                "offered_qos_profiles" in ch.metadata) else []  # fmt: skip
            topics.append(
                (
                    TopicMetadata(ch.topic, schema.name, ch.message_encoding, qos,
                                  ch.metadata.get("topic_type_hash", "")),  # fmt: skip
                    summary.statistics.channel_message_counts.get(cid, 0),
                )
            )
    return meta, topics
