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

from seca_ros.io.bag.errors import BagError, BagWriteError, DiskFullError
from seca_ros.io.bag.layout import BagFiles, bag_files, find_bags, is_bag_dir
from seca_ros.io.bag.metadata import (
    DEFAULT_QOS,
    METADATA_VERSION,
    Connection,
    parse_qos,
    qos_list_yaml,
    qos_profile,
    qos_profile_yaml,
    ros_distro,
)
from seca_ros.io.bag.reader import BagMessage, BagReader
from seca_ros.io.bag.records import MCAP_MAGIC
from seca_ros.io.bag.repair import ReindexResult, reindex
from seca_ros.io.bag.writer import LIBRARY, PROFILE, BagWriter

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
    "Connection",
    "DiskFullError",
    "ReindexResult",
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
