"""``can_bridge``: the rig's motor controller on CAN -> ``/seca/motor/state``.

A thin shell around :class:`~seca_ros.io.can_source.BusReader` (receive thread,
reconnection with backoff) and :class:`~seca_ros.io.can_codec.MotorFrameDecoder`
(pairing, unwrapping, stamps): each decoded sample is published as a
``sensor_msgs/JointState`` (INTERFACES.md) from the receive thread, with no queue in
between; ``/diagnostics`` carries the decoder's counts about once a second and at
once on every bus connect/disconnect.

Listen-only by default: the node never transmits, and ``listen_only: true`` makes
the interface passive where python-can can (see ``seca_ros/io/can_source.py``).

Parameters (``/**/can_bridge:`` section of a params file, e.g.
``config/can_bridge.yaml``): ``interface`` (socketcan), ``channel`` (can0),
``bitrate`` [bit/s] (1000000), ``listen_only`` (true), ``dbc_file`` ('' = shipped
``seca_motor.dbc``), ``sensor.encoder_counts`` and ``sensor.sample_period`` [s]
(shared with ``seca_params.yaml``), ``reanchor_threshold`` [s], ``reanchor_frames``,
``pair_window`` [samples], ``qos_depth``, ``diagnostics_period`` [s],
``stale_timeout`` [s], ``reconnect_min``/``reconnect_max`` [s].
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from dataclasses import dataclass

import can
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.exceptions import ParameterException
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState

from seca_ros import topics as T
from seca_ros.io import can_diag
from seca_ros.io.can_codec import MotorCodec, MotorFrameDecoder, MotorSample
from seca_ros.io.can_source import BusReader, BusStatus, listen_only_supported, open_bus

DEFAULT_NAMESPACE = "/seca"
# relative: /seca/motor/state in the default namespace, moved by __ns
MOTOR_STATE_TOPIC = T.MOTOR_STATE.removeprefix(DEFAULT_NAMESPACE + "/")
DIAGNOSTICS_TOPIC = T.DIAGNOSTICS
MOTOR_JOINT = T.MOTOR_JOINT
MOTOR_FRAME = T.MOTOR_FRAME


@dataclass(frozen=True)
class BridgeConfig:
    """The node's parameters, validated once (a bad value names its key)."""

    interface: str = "socketcan"
    channel: str = "can0"
    bitrate: int = 1_000_000
    listen_only: bool = True
    dbc_file: str = ""
    encoder_counts: int = 4096
    sample_period: float = 1e-3
    reanchor_threshold: float = 5e-3
    reanchor_frames: int = 50
    pair_window: int = 2
    qos_depth: int = 1000
    diagnostics_period: float = 1.0
    stale_timeout: float = 0.5
    reconnect_min: float = 0.1
    reconnect_max: float = 2.0

    def __post_init__(self) -> None:
        positive = ("bitrate", "encoder_counts", "sample_period", "reanchor_threshold",
                    "reanchor_frames", "pair_window", "qos_depth", "diagnostics_period",
                    "stale_timeout", "reconnect_min", "reconnect_max")
        for key in positive:
            if not getattr(self, key) > 0:
                raise ValueError(f"parameter {_ros_name(key)}: must be positive, "
                                 f"got {getattr(self, key)!r}")
        if not self.interface:
            raise ValueError("parameter interface: must not be empty")
        if self.interface not in can.VALID_INTERFACES:
            raise ValueError(f"parameter interface: unknown python-can interface "
                             f"{self.interface!r}")
        if self.reconnect_max < self.reconnect_min:
            raise ValueError(f"parameter reconnect_max: {self.reconnect_max!r} is below "
                             f"reconnect_min {self.reconnect_min!r}")


def _ros_name(key: str) -> str:
    return {"encoder_counts": "sensor.encoder_counts",
            "sample_period": "sensor.sample_period"}.get(key, key)


class CanBridge(Node):
    """Publishes the motor controller's samples from a CAN bus.

    ``bus_factory`` replaces :func:`open_bus` (it receives the config); the tests
    use it to make a bus unavailable for a while. Everything else is as in
    production.
    """

    def __init__(self, *, bus_factory: Callable[[BridgeConfig], can.BusABC] | None = None,
                 **node_kwargs) -> None:
        node_kwargs.setdefault("namespace", DEFAULT_NAMESPACE)
        super().__init__("can_bridge", **node_kwargs)
        self.config = cfg = self._read_config()
        codec = MotorCodec(cfg.dbc_file or None)
        self.decoder = MotorFrameDecoder(
            codec, counts_per_rev=cfg.encoder_counts, sample_period_s=cfg.sample_period,
            reanchor_threshold_s=cfg.reanchor_threshold, reanchor_frames=cfg.reanchor_frames,
            pair_window=cfg.pair_window)
        # reliable and deep: a 1 s backlog at 1 kHz survives a subscriber's GC pause
        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=cfg.qos_depth,
                         reliability=ReliabilityPolicy.RELIABLE)
        self.state_pub = self.create_publisher(JointState, MOTOR_STATE_TOPIC, qos)
        self.diag_pub = self.create_publisher(DiagnosticArray, DIAGNOSTICS_TOPIC, 10)
        self._hardware_id = f"{cfg.interface}:{cfg.channel}"
        self._diag_name = f"{self.get_fully_qualified_name()}: CAN motor frames"
        self._last_diag = (time.monotonic(), 0, 0)  # (time, samples, rejected)
        factory = bus_factory or (lambda c: open_bus(c.interface, c.channel, c.bitrate,
                                                     c.listen_only))
        self.reader = BusReader(lambda: factory(cfg), self.decoder, self._publish_samples,
                                on_status=self._on_bus_status,
                                backoff_min_s=cfg.reconnect_min, backoff_max_s=cfg.reconnect_max)
        self.create_timer(cfg.diagnostics_period, self._publish_diagnostics)
        if cfg.listen_only and not listen_only_supported(cfg.interface):
            self.get_logger().info(
                f"listen_only: {cfg.interface} has no python-can listen-only switch; the "
                f"node never transmits (socketcan: 'ip link set {cfg.channel} type can "
                f"listen-only on' makes the link passive)")
        self.reader.start()

    def _read_config(self) -> BridgeConfig:
        d = BridgeConfig()
        values = {}
        for key in BridgeConfig.__dataclass_fields__:
            name = _ros_name(key)
            try:
                values[key] = self.declare_parameter(name, getattr(d, key)).value
            except ParameterException as exc:  # wrong type in the params file
                raise ValueError(f"parameter {name}: {str(exc).splitlines()[0]}") from None
        return BridgeConfig(**values)

    # -- receive thread -------------------------------------------------------------
    def _publish_samples(self, samples: list[MotorSample]) -> None:
        for s in samples:
            msg = JointState()
            sec, nsec = divmod(s.stamp_ns, 1_000_000_000)
            msg.header.stamp.sec = sec
            msg.header.stamp.nanosec = nsec
            msg.header.frame_id = MOTOR_FRAME
            msg.name = [MOTOR_JOINT]
            msg.position = [s.position_rad]
            msg.velocity = [s.velocity_rad_s]
            msg.effort = [s.voltage_v]
            self.state_pub.publish(msg)

    def _on_bus_status(self, status: BusStatus) -> None:
        if status.connected:
            self.get_logger().info(f"bus {self._hardware_id} up ({status.state})")
        else:
            self.get_logger().error(f"bus {self._hardware_id} down: {status.last_error}")
        self._publish_diagnostics()

    # -- diagnostics ----------------------------------------------------------------
    def diagnostic_status(self) -> DiagnosticStatus:
        """Health and counts: ERROR when the bus is down, WARN when no frames arrive
        or frames were rejected since the last report, else OK."""
        with self.reader.lock:
            counts = dict(self.decoder.counts)
            last_rx = self.decoder.last_receive_time_s
        bus = self.reader.status()
        now = time.monotonic()
        t_prev, samples_prev, rejected_prev = self._last_diag
        rejected = can_diag.rejected_frames(counts)
        rate = (counts["samples"] - samples_prev) / max(now - t_prev, 1e-9)
        self._last_diag = (now, counts["samples"], rejected)
        # receive times are the bus's clock (wall time for most interfaces)
        age = max(0.0, time.time() - last_rx) if last_rx is not None else None
        if not bus.connected:
            down = now - bus.down_since_s if bus.down_since_s is not None else 0.0
            level, message = can_diag.ERROR, f"bus down for {down:.1f} s: {bus.last_error}"
        elif age is None or age > self.config.stale_timeout:
            level, message = can_diag.WARN, "no motor frames"
        elif rejected > rejected_prev:
            level, message = can_diag.WARN, f"{rejected - rejected_prev} frames rejected"
        else:
            level, message = can_diag.OK, "ok"
        values = [("input_rate_hz", f"{rate:.1f}"),
                  ("last_input_age_s", "inf" if age is None else f"{age:.3f}")]
        values += can_diag.decoder_values(counts)
        values += [("bus_state", bus.state), ("bus_errors", str(bus.bus_errors)),
                   ("bus_error_frames", str(bus.error_frames)),
                   ("bus_reconnects", str(bus.reconnects)), ("bus_last_error", bus.last_error),
                   ("listen_only", str(self.config.listen_only).lower())]
        st = DiagnosticStatus(level=bytes([level]), name=self._diag_name, message=message,
                              hardware_id=self._hardware_id)
        st.values = [KeyValue(key=k, value=v) for k, v in values]
        return st

    def _publish_diagnostics(self) -> None:
        arr = DiagnosticArray()
        arr.header.stamp = self.get_clock().now().to_msg()
        arr.status = [self.diagnostic_status()]
        self.diag_pub.publish(arr)

    def destroy_node(self) -> None:
        # rclpy 9 (Kilted) also destroys a node whose __init__ raised (a bad parameter)
        # at shutdown: there may be no reader yet
        reader = getattr(self, "reader", None)
        if reader is not None:
            reader.stop()
        super().destroy_node()


def make_executor(context=None):
    """The EventsExecutor where this rclpy has it (far less CPU per callback),
    else the SingleThreadedExecutor."""
    try:
        from rclpy.experimental import EventsExecutor

        return EventsExecutor(context=context)
    except (ImportError, AttributeError):
        return SingleThreadedExecutor(context=context)


def main(args: list[str] | None = None) -> int:
    rclpy.init(args=args)
    try:
        node = CanBridge()
    except ValueError as exc:
        print(f"can_bridge: error: {exc}", file=sys.stderr)
        rclpy.try_shutdown()
        return 2
    executor = make_executor()
    executor.add_node(node)
    try:
        spin(executor)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
    return 0


def spin(executor, context=None) -> None:
    """Spin until the context shuts down (SIGINT does that).

    ``spin_once`` in a loop rather than ``spin()``: the EventsExecutor of the Jazzy
    rclpy wheels (7.1.x) never fires timers from ``spin()``, only from ``spin_once``.
    """
    context = context or rclpy.get_default_context()
    while context.ok():
        executor.spin_once(timeout_sec=0.1)


if __name__ == "__main__":
    sys.exit(main())
