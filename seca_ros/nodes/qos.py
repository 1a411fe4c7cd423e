"""Topic names (relative to the node's namespace) and the QoS profiles of every node.

Names come from the contract (shared/INTERFACES.md, :mod:`seca_ros.topics`), relative
to the default namespace ``/seca`` so that ``-r __ns:=/rig2`` moves a whole rig;
``/diagnostics`` and ``/clock`` stay absolute.

Motor state, truth and estimates are reliable, keep-last :data:`STREAM_DEPTH` (1000
samples = 1 s at 1 kHz): the platform stalls up to about 120 ms and a full garbage
collection takes about 20 ms (``shared/PLATFORM_NOTES.md``), so a keep-last-10 queue
loses samples across processes while 1000 leaves an order of magnitude of margin.
Volatile durability: a late joiner does not want a replay of old samples, and the
plant waits for its subscribers before it starts.
"""

from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from seca_ros import topics as T

DEFAULT_NAMESPACE = "/seca"
JOINT_NAME = T.MOTOR_JOINT
FRAME_MOTOR = T.MOTOR_FRAME
FRAME_CLUTCH = T.CLUTCH_FRAME


def relative(topic: str) -> str:
    """``/seca/motor/state`` -> ``motor/state``."""
    return topic.removeprefix(DEFAULT_NAMESPACE + "/")


TOPIC_MOTOR_STATE = relative(T.MOTOR_STATE)
TOPIC_VOLTAGE_CMD = relative(T.VOLTAGE_CMD)
TOPIC_TRUTH_LOAD = relative(T.TRUTH_LOAD)
TOPIC_TRUTH_CLUTCH = relative(T.TRUTH_CLUTCH)
TOPIC_RISE_LOAD = relative(T.RISE_LOAD)
TOPIC_PI_LOAD = relative(T.PI_LOAD)
TOPIC_RISE_CLUTCH = relative(T.RISE_CLUTCH)
TOPIC_PI_CLUTCH = relative(T.PI_CLUTCH)
TOPIC_FUSED_LOAD = relative(T.FUSED_LOAD)
TOPIC_FUSED_CLUTCH = relative(T.FUSED_CLUTCH)
TOPIC_FUSED_KISS = relative(T.FUSED_KISS)
TOPIC_FUSED_SIGMA = relative(T.FUSED_SIGMA)
TOPIC_REFERENCE_CLUTCH = relative(T.REFERENCE_CLUTCH)
TOPIC_TRUTH_KISS = relative(T.TRUTH_KISS)
TOPIC_DIAGNOSTICS = T.DIAGNOSTICS  # absolute: one aggregated topic for all rigs
TOPIC_CLOCK = T.CLOCK

STREAM_DEPTH = 1000


def stream_qos(depth: int = STREAM_DEPTH) -> QoSProfile:
    """A per-sample stream: reliable, volatile, keep-last ``depth``."""
    return QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST,
                      depth=depth, durability=DurabilityPolicy.VOLATILE)


STREAM_QOS = stream_qos()
"""Per-sample streams (motor state, truth, estimates): nothing lost at 1 kHz."""
MOTOR_STATE_QOS = STREAM_QOS
ESTIMATE_QOS = STREAM_QOS
LATCHED_QOS = QoSProfile(reliability=ReliabilityPolicy.RELIABLE,
                         history=HistoryPolicy.KEEP_LAST, depth=1,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
"""Kiss points: published at start and whenever they change; a late subscriber (a
dashboard, the recorder) gets the current value."""
COMMAND_QOS = QoSProfile(reliability=ReliabilityPolicy.RELIABLE,
                         history=HistoryPolicy.KEEP_LAST, depth=10)
"""Voltage command: only the latest value matters (zero-order hold)."""
DIAGNOSTICS_QOS = QoSProfile(reliability=ReliabilityPolicy.RELIABLE,
                             history=HistoryPolicy.KEEP_LAST, depth=10)
CLOCK_QOS = QoSProfile(reliability=ReliabilityPolicy.BEST_EFFORT,
                       history=HistoryPolicy.KEEP_LAST, depth=1)
"""``/clock``, published by plant_sim (sim time) and replay (``publish_clock``), as
rclpy's TimeSource subscribes it and rclcpp's ``ClockQoS`` offers it: best effort,
keep-last 1, only the newest time matters."""
