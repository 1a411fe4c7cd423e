"""Hand-written CDR codecs for the few message types seca_ros exchanges.

Encoding is XCDR1 little-endian ("CDR_LE"), the format rmw_fastrtps puts on the
wire and rosbag2 stores in MCAP: the 4-byte encapsulation header ``00 01 00 00``,
then the fields in declaration order, each primitive aligned to its own size
(max 8) counted from the end of the header. Strings are a uint32 length that
includes the terminating NUL, the UTF-8 bytes and the NUL; sequences are a
uint32 element count then the elements.

One module per job, one layout description (:mod:`.layout`) for all of them:
:mod:`.encode` (one compiled ``struct`` a message shape), :mod:`.decode` (one
bounds-checked reader), :mod:`.batch` (many payloads as numpy columns, at the
offsets the same reader finds).

Why not ``rclpy.serialization``: it needs rclpy (the core and offline analysis
must not), costs ~9 µs a message to serialize and ~17 µs to deserialize, and
the batch decoder turns a million JointState payloads into numpy arrays in well
under a second.

Padding bytes: XCDR1 leaves their value unspecified and rmw_fastrtps leaves them
uninitialised (and its ``serialize_message`` may return a few slack bytes past
the end, from its size estimate). These encoders write zeros; every byte the
format defines is identical to ``rclpy.serialization.serialize_message``
(pinned in ``test/io/test_cdr.py``), and each decoder reads rclpy's output.

Times are integer nanoseconds (``stamp_ns``) on the wire as ``builtin_interfaces/Time``
(int32 sec, uint32 nanosec); forces in N, torques in N·m, as the caller gives them.
"""

from seca_ros.io.cdr.batch import (
    JointStateBatch,
    decode_joint_states_batch,
    decode_matrix_into,
    decode_stamped_columns,
)
from seca_ros.io.cdr.decode import (
    JointStateData,
    PointStampedData,
    WrenchStampedData,
    decode_clock,
    decode_float64,
    decode_joint_state,
    decode_point_stamped,
    decode_stamped_doubles,
    decode_wrench_stamped,
    header_stamp_ns,
)
from seca_ros.io.cdr.encode import (
    DiagnosticStatusLike,
    encode_clock,
    encode_diagnostic_array,
    encode_float64,
    encode_joint_state,
    encode_point_stamped,
    encode_wrench_stamped,
)
from seca_ros.io.cdr.layout import ENCAPSULATION, STAMPED_DOUBLES, CdrError

__all__ = [
    "ENCAPSULATION",
    "STAMPED_DOUBLES",
    "CdrError",
    "DiagnosticStatusLike",
    "JointStateBatch",
    "JointStateData",
    "PointStampedData",
    "WrenchStampedData",
    "decode_clock",
    "decode_float64",
    "decode_joint_state",
    "decode_joint_states_batch",
    "decode_matrix_into",
    "decode_point_stamped",
    "decode_stamped_columns",
    "decode_stamped_doubles",
    "decode_wrench_stamped",
    "encode_clock",
    "encode_diagnostic_array",
    "encode_float64",
    "encode_joint_state",
    "encode_point_stamped",
    "encode_wrench_stamped",
    "header_stamp_ns",
]
