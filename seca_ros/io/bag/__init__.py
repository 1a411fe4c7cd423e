"""rosbag2 bags (a directory with ``metadata.yaml`` and ``<name>_<i>.mcap`` files), no rclpy.

:class:`BagWriter` and :class:`BagReader` are symmetric: what one writes the
other reads back byte for byte, and ``rosbags``, ``mcap-ros2-support``,
Foxglove and ``ros2 bag`` (Jazzy) read it too. One module per job:

- :mod:`~seca_ros.io.bag.metadata`: ``metadata.yaml``, the MCAP ``rosbag2``
  record and QoS profiles, as rosbag2 Jazzy writes and reads them;
- :mod:`~seca_ros.io.bag.writer`: :class:`BagWriter` over ``mcap``'s public
  ``Writer``;
- :mod:`~seca_ros.io.bag.layout`: what is one bag (:func:`find_bags`) and
  which files make it up;
- :mod:`~seca_ros.io.bag.scan`: the record-level MCAP scan that recovers every
  readable message and says what it skipped;
- :mod:`~seca_ros.io.bag.reader`: :class:`BagReader`;
  :mod:`~seca_ros.io.bag.columns`: JointState columns with numpy;
- :mod:`~seca_ros.io.bag.repair`: :func:`reindex`.
"""

import importlib

# Each name is imported from its module on first use (PEP 562): finding a bag
# (``layout``) must not load the MCAP writer, the repair code and the reader.
_WHERE = {
    "BagError": "errors", "BagWriteError": "errors", "DiskFullError": "errors",
    "BagFiles": "layout", "bag_files": "layout", "find_bags": "layout", "is_bag_dir": "layout",
    "DEFAULT_QOS": "metadata", "METADATA_VERSION": "metadata", "TopicInfo": "metadata",
    "parse_qos": "metadata", "qos_list_yaml": "metadata", "qos_profile": "metadata",
    "qos_profile_yaml": "metadata", "ros_distro": "metadata",
    "BagMessage": "reader", "BagReader": "reader",
    "ReindexResult": "repair", "reindex": "repair",
    "MCAP_MAGIC": "scan",
    "LIBRARY": "writer", "PROFILE": "writer", "BagWriter": "writer",
}


def __getattr__(name: str):
    where = _WHERE.get(name)
    if where is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{where}"), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_WHERE))


__all__ = [
    "DEFAULT_QOS",
    "LIBRARY",
    "MCAP_MAGIC",
    "METADATA_VERSION",
    "PROFILE",
    "BagError",
    "BagFiles",
    "BagMessage",
    "BagReader",
    "BagWriteError",
    "BagWriter",
    "DiskFullError",
    "ReindexResult",
    "TopicInfo",
    "bag_files",
    "find_bags",
    "is_bag_dir",
    "parse_qos",
    "qos_list_yaml",
    "qos_profile",
    "qos_profile_yaml",
    "reindex",
    "ros_distro",
]
