"""``can_bridge``: the rig's motor controller on CAN -> ``/seca/motor/state``.

A thin shell around :class:`~seca_ros.io.can_bus.BusReader` (receive thread,
reconnection with backoff) and :class:`~seca_ros.io.can_decoder.MotorFrameDecoder`
(pairing, unwrapping, stamps): each decoded sample is published as a
``sensor_msgs/JointState`` (INTERFACES.md) from the receive thread, with no queue in
between; ``/diagnostics`` carries the decoder's counts about once a second and at
once on every bus connect/disconnect.

Listen-only by default: the node never transmits, and ``listen_only: true`` makes
the interface passive where python-can can (see ``seca_ros/io/can_bus.py``).

Parameters (``/**/can_bridge:`` section of a params file, e.g.
``config/can_bridge.yaml``): ``interface`` (socketcan), ``channel`` (can0),
``bitrate`` [bit/s] (1000000), ``listen_only`` (true), ``dbc_file`` ('' = shipped
``seca_motor.dbc``), ``sensor.encoder_counts`` and ``sensor.sample_period`` [s]
(shared with ``seca_params.yaml``), ``reanchor_threshold`` [s], ``reanchor_frames``,
``pair_window`` [samples], ``qos_depth``, ``diagnostics_period`` [s],
``stale_timeout`` [s], ``reconnect_min``/``reconnect_max`` [s];
``reference_message``/``reference_signal`` ('' = off): a torque sensor's signal in the
DBC, published as the measured clutch torque on ``reference/clutch`` (``torque.z``
[N·m]), stamped with the newest motor sample's stamp (the controller's clock), so that
``seca analyze`` and ``seca calibrate`` align it with that sample (a torque frame before
the first sample, or one that does not decode, is counted on ``/diagnostics``).
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import can
from geometry_msgs.msg import WrenchStamped
from sensor_msgs.msg import JointState

from seca_ros.errors import CanConfigError, ParamError
from seca_ros.io import can_diag
from seca_ros.io.can_bus import BusReader, BusStatus, listen_only_supported, open_bus
from seca_ros.io.can_codec import DbcSignal, MotorCodec
from seca_ros.io.can_decoder import CanSample, MotorFrameDecoder
from seca_ros.nodes.base import SecaNode
from seca_ros.nodes.diagnostics import DIAG_TASKS, ERROR, OK, WARN, NodeDiagnostics
from seca_ros.nodes.messages import joint_state, ns_to_stamp, wrench
from seca_ros.nodes.parameters import NodeSettings, diagnostics_period_field, hardware_id_field
from seca_ros.nodes.qos import (
    FRAME_CLUTCH,
    TOPIC_MOTOR_STATE,
    TOPIC_REFERENCE_CLUTCH,
    stream_qos,
)
from seca_ros.nodes.runtime import run_node
from seca_ros.params import BOOL, INTEGER, STRING, rule_field


def _ros(name: str, f: Any) -> Any:
    """``f`` declared under the parameter name ``name`` (shared with seca_params.yaml)."""
    f.metadata = {**f.metadata, "ros_name": name}
    return f


@dataclass(frozen=True)
class BridgeConfig:
    """can_bridge's parameters, validated once (a bad value names its key)."""

    interface: str = rule_field(STRING, default="socketcan",
                                doc="python-can interface, e.g. socketcan, virtual")
    channel: str = rule_field(STRING, default="can0", doc="python-can channel, e.g. can0")
    bitrate: int = rule_field(INTEGER, unit="bit/s", lo=1, hi=10_000_000, default=1_000_000,
                              doc="CAN bit rate")
    listen_only: bool = rule_field(BOOL, default=True,
                                   doc="never transmit; passive interface where python-can can")
    dbc_file: str = rule_field(STRING, default="",
                               doc="DBC of the motor frames; empty: the shipped seca_motor.dbc")
    encoder_counts: int = _ros("sensor.encoder_counts", rule_field(
        INTEGER, unit="1", lo=1, hi=2**31 - 1, default=4096,
        doc="encoder counts per motor revolution"))
    sample_period: float = _ros("sensor.sample_period", rule_field(
        unit="s", lo=1e-6, hi=1.0, default=1e-3, doc="the controller's sample period Ts"))
    reanchor_threshold: float = rule_field(unit="s", lo=1e-6, hi=10.0, default=5e-3,
                                           doc="stamp drift from the receive times that "
                                               "re-anchors the stamps")
    reanchor_frames: int = rule_field(INTEGER, unit="frames", lo=1, default=50,
                                      doc="encoder frames the drift must persist over")
    pair_window: int = rule_field(INTEGER, unit="samples", lo=1, hi=64, default=2,
                                  doc="samples a frame waits for its partner")
    qos_depth: int = rule_field(INTEGER, unit="messages", lo=1, hi=1_000_000, default=1000,
                                doc="keep-last depth of motor/state")
    diagnostics_period: float = diagnostics_period_field()
    stale_timeout: float = rule_field(unit="s", lo=0.001, hi=3600.0, default=0.5,
                                      doc="no frames for longer than this is a WARN")
    reconnect_min: float = rule_field(unit="s", lo=0.001, hi=3600.0, default=0.1,
                                      doc="first reconnection delay")
    reconnect_max: float = rule_field(unit="s", lo=0.001, hi=3600.0, default=2.0,
                                      doc="longest reconnection delay")
    reference_message: str = rule_field(STRING, default="",
                                        doc="DBC message of a torque sensor on the same bus; "
                                            "empty: none")
    reference_signal: str = rule_field(STRING, default="",
                                       doc="its signal carrying the clutch torque [N m]")
    hardware_id: str = hardware_id_field()

    def check(self) -> None:
        if bool(self.reference_message) != bool(self.reference_signal):
            raise ParamError("reference_message, reference_signal: give both (a torque "
                             "sensor's DBC message and its signal) or neither")
        if not self.interface:
            raise ParamError("interface: must name a python-can interface (e.g. socketcan, "
                             "virtual), got ''")
        if self.interface not in can.VALID_INTERFACES:
            raise ParamError(f"interface: unknown python-can interface {self.interface!r}")
        if self.reconnect_max < self.reconnect_min:
            raise ParamError(f"reconnect_max: {self.reconnect_max!r} is below "
                             f"reconnect_min {self.reconnect_min!r}")


class CanBridgeNode(SecaNode):
    """Publishes the motor controller's samples from a CAN bus.

    ``bus_factory`` replaces :func:`open_bus` (it receives the config); the tests
    use it to make a bus unavailable for a while. Everything else is as in
    production.
    """

    NAME = "can_bridge"
    Config = BridgeConfig

    def __init__(self, settings: NodeSettings, *,
                 bus_factory: Callable[[BridgeConfig], can.BusABC] | None = None,
                 **node_kwargs: Any) -> None:
        try:  # before the node exists: a bad DBC is one line, exit 2
            codec = MotorCodec(settings.config.dbc_file or None)
        except CanConfigError as exc:  # name the parameter
            raise ParamError(f"dbc_file: {exc}") from None
        given = settings.config
        try:
            reference = (DbcSignal(codec, given.reference_message, given.reference_signal)
                         if given.reference_message else None)
        except CanConfigError as exc:
            raise ParamError(f"reference_message: {exc}") from None
        super().__init__(settings, **node_kwargs)
        self.config = cfg = self.cfg
        self.reference = reference
        self.decoder = MotorFrameDecoder(
            codec, counts_per_rev=cfg.encoder_counts, sample_period_s=cfg.sample_period,
            reanchor_threshold_s=cfg.reanchor_threshold, reanchor_frames=cfg.reanchor_frames,
            pair_window=cfg.pair_window)
        # reliable and deep: a 1 s backlog at 1 kHz survives a subscriber's GC pause
        qos = stream_qos(cfg.qos_depth)
        self.state_pub = self.create_publisher(JointState, TOPIC_MOTOR_STATE, qos)
        self.reference_pub = (self.create_publisher(WrenchStamped, TOPIC_REFERENCE_CLUTCH, qos)
                              if self.reference is not None else None)
        self.reference_counts = {"published": 0, "rejected": 0, "before_motor": 0}
        self._last_stamp_ns: int | None = None    # newest published sample (receive thread)
        self._bus_name = f"{cfg.interface}:{cfg.channel}"
        self._last_diag = (time.monotonic(), 0)  # (time, rejected) at the last report
        self.diag = NodeDiagnostics(
            self, DIAG_TASKS["can_bridge"], cfg.diagnostics_period,
            values_hook=self._diag_values, level_hook=self._diag_level)
        factory = bus_factory or (lambda c: open_bus(c.interface, c.channel, c.bitrate,
                                                     c.listen_only))
        self.reader = BusReader(lambda: factory(cfg), self.decoder, self._publish_samples,
                                on_status=self._on_bus_status,
                                handlers=self._frame_handlers(),
                                backoff_min_s=cfg.reconnect_min, backoff_max_s=cfg.reconnect_max)
        if cfg.listen_only and not listen_only_supported(cfg.interface):
            self.get_logger().info(
                f"listen_only: {cfg.interface} has no python-can listen-only switch; the "
                f"node never transmits (socketcan: 'ip link set {cfg.channel} type can "
                f"listen-only on' makes the link passive)")
        self.reader.start()

    def _frame_handlers(self) -> dict[tuple[int, bool], Callable[[can.Message], None]]:
        ref = self.reference
        return {} if ref is None else {(ref.frame_id, ref.is_extended): self._on_reference}

    # -- receive thread -------------------------------------------------------------
    def _on_reference(self, msg: can.Message) -> None:
        ref, pub = self.reference, self.reference_pub
        if ref is None or pub is None:
            return
        value = ref.decode(msg.data)
        if value is None:
            self.reference_counts["rejected"] += 1
            return
        stamp_ns = self._last_stamp_ns
        if stamp_ns is None:
            # no motor sample yet whose stamp (the controller's clock) it could carry
            self.reference_counts["before_motor"] += 1
            return
        pub.publish(wrench(ns_to_stamp(stamp_ns), FRAME_CLUTCH, value))
        self.reference_counts["published"] += 1

    def _publish_samples(self, samples: list[CanSample]) -> None:
        for s in samples:
            self.state_pub.publish(joint_state(ns_to_stamp(s.stamp_ns), s.position_rad,
                                               s.velocity_rad_s, s.voltage_v))
        if samples:
            self._last_stamp_ns = samples[-1].stamp_ns
        self.diag.note_input(len(samples))
        self.diag.processed += len(samples)

    def _on_bus_status(self, status: BusStatus) -> None:
        if status.connected:
            self.get_logger().info(f"bus {self._bus_name} up ({status.state})")
        else:
            self.get_logger().error(f"bus {self._bus_name} down: {status.last_error}")
        self.diag.publish()

    # -- diagnostics ----------------------------------------------------------------
    def _snapshot(self) -> tuple[dict[str, int], float | None, Any]:
        with self.reader.lock:
            counts = dict(self.decoder.counts)
            last_rx = self.decoder.last_receive_time_s
        return counts, last_rx, self.reader.status()

    def _diag_level(self, diag: NodeDiagnostics) -> None:
        """ERROR when the bus is down, WARN when no frames arrive or frames were
        rejected since the last report, else OK."""
        counts, last_rx, bus = self._snapshot()
        now = time.monotonic()
        _t_prev, rejected_prev = self._last_diag
        rejected = can_diag.rejected_frames(counts)
        self._last_diag = (now, rejected)
        # receive times are the bus's clock (wall time for most interfaces)
        age = max(0.0, time.time() - last_rx) if last_rx is not None else None
        if not bus.connected:
            down = now - bus.down_since_s if bus.down_since_s is not None else 0.0
            diag.set_level(ERROR, f"bus down for {down:.1f} s: {bus.last_error}")
        elif age is None or age > self.config.stale_timeout:
            diag.set_level(WARN, "no motor frames")
        elif rejected > rejected_prev:
            diag.set_level(WARN, f"{rejected - rejected_prev} frames rejected")
        else:
            diag.set_level(OK, "ok")

    def _diag_values(self) -> list[tuple[str, str]]:
        counts, _last_rx, bus = self._snapshot()
        values = can_diag.decoder_values(counts)
        values += [("bus", self._bus_name), ("bus_state", bus.state),
                   ("bus_errors", str(bus.bus_errors)),
                   ("bus_error_frames", str(bus.error_frames)),
                   ("bus_reconnects", str(bus.reconnects)), ("bus_last_error", bus.last_error),
                   ("listen_only", str(self.config.listen_only).lower())]
        if self.reference is not None:
            values += [(f"reference_{key}", str(n)) for key, n in self.reference_counts.items()]
        return values

    def diagnostic_status(self) -> Any:
        """The ``DiagnosticStatus`` as the next ``/diagnostics`` would carry it."""
        return self.diag.status()

    def close(self) -> None:
        self.reader.stop()


def main(args: list[str] | None = None) -> int:
    return run_node(CanBridgeNode, args, prog="can_bridge")


if __name__ == "__main__":
    sys.exit(main())
