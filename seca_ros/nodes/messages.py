"""Message builders and readers of the contract's messages (INTERFACES.md).

Builders of rclpy messages for the nodes that publish message objects (plant_sim,
can_bridge), and serialized (CDR) ones from :mod:`seca_ros.io.cdr` for the nodes that
publish bytes (observer: no rclpy serialization per sample). Frames and the joint
name are the contract's (:mod:`seca_ros.nodes.qos`).
"""

from __future__ import annotations

from builtin_interfaces.msg import Time
from geometry_msgs.msg import WrenchStamped
from sensor_msgs.msg import JointState

from seca_ros.io import cdr
from seca_ros.nodes.qos import FRAME_CLUTCH, FRAME_MOTOR, JOINT_NAME

NS_PER_S = 1_000_000_000


def stamp_to_ns(stamp: Time) -> int:
    """``builtin_interfaces/Time`` -> integer nanoseconds (exact)."""
    return stamp.sec * NS_PER_S + stamp.nanosec


def ns_to_stamp(ns: int) -> Time:
    """Integer nanoseconds -> ``builtin_interfaces/Time`` (exact)."""
    sec, nanosec = divmod(int(ns), NS_PER_S)
    return Time(sec=sec, nanosec=nanosec)


def joint_state(stamp: Time, theta_m: float, omega_m: float, u_volts: float) -> JointState:
    """``/motor/state``: θm [rad], ωm [rad/s], effort u [V] of the contract."""
    msg = JointState()
    msg.header.stamp = stamp
    msg.header.frame_id = FRAME_MOTOR
    msg.name = [JOINT_NAME]
    msg.position = [float(theta_m)]
    msg.velocity = [float(omega_m)]
    msg.effort = [float(u_volts)]
    return msg


def wrench(stamp: Time, frame_id: str, torque_z: float, force_z: float = 0.0) -> WrenchStamped:
    """Truth/estimate message: ``torque.z`` [N·m], ``force.z`` normal force [N]."""
    msg = WrenchStamped()
    msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    msg.wrench.torque.z = float(torque_z)
    msg.wrench.force.z = float(force_z)
    return msg


def point_raw(stamp_ns: int, x: float) -> bytes:
    """Serialized kiss-point ``PointStamped``: ``point.x`` [m of plate travel]."""
    return cdr.encode_point_stamped(stamp_ns, FRAME_CLUTCH, (float(x), 0.0, 0.0))


def wrench_raw(stamp_ns: int, frame_id: str, torque_z: float, force_z: float = 0.0) -> bytes:
    """Serialized truth/estimate ``WrenchStamped`` (publish the bytes: no rclpy serialization)."""
    return cdr.encode_wrench_stamped(stamp_ns, frame_id, (0.0, 0.0, force_z),
                                     (0.0, 0.0, torque_z))


_ONE_JOINT = (JOINT_NAME,)


def read_joint_state_raw(data: bytes) -> tuple[int, float, float, float] | str:
    """``(stamp_ns, θm, ωm, u)`` of joint ``seca_motor`` in a serialized motor-state
    message, or the reason to reject it. The joint is picked by name, as the bag
    reader picks it offline, so a message with more joints is used live too.
    Non-finite values pass: the estimator bank rejects and counts them, exactly as
    offline. Why raw: the CDR decoder is several times cheaper than rclpy's
    deserialization (PLATFORM_NOTES.md: raw 36-48k vs 20-24k msgs/s)."""
    try:
        js = cdr.decode_joint_state(data)
    except cdr.CdrError:
        return "undecodable"
    names = js.names
    if names == _ONE_JOINT:  # the common case first: one joint, ours
        i = 0
    elif JOINT_NAME in names:
        i = names.index(JOINT_NAME)
    else:
        return "wrong_joint_name"
    if i >= len(js.position) or i >= len(js.velocity) or i >= len(js.effort):
        return "bad_array_length"
    return js.stamp_ns, js.position[i], js.velocity[i], js.effort[i]
