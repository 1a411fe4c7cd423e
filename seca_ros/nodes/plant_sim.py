"""``plant_sim``: the simulated SECA rig (core :class:`SimulatedRig`) as a ROS node.

Publishes one ``motor/state`` per sample (θm, ωm, measured u) and the truth
topics ``truth/load_torque`` and ``truth/clutch``; sample k is stamped exactly
t0 + k·Ts, t0 being the start on the clock in use, so the observers integrate the
same intervals live as offline whatever the pacing jitter.

Pacing (``time_mode``):

- ``wall`` (default): a 1 ms steady-clock timer publishes every sample whose
  time t0 + k·Ts has come. A late tick (the platform stalls up to ~120 ms)
  publishes the backlog in one burst; the 1000-deep reliable queues hold 1 s.
- ``sim``: the plant owns the clock. It publishes ``/clock`` = the stamp of each
  sample before the sample, t0 = ``sim_start_s``, at ``speed`` × real time
  (0: as fast as flow control allows). Flow control, closed on the consumer:
  the plant subscribes to the observer's output ``flow_topic``
  (``rise/load_torque``) and never publishes sample k before the estimate of
  sample k − ``flow_window`` (500) has come back. So no subscriber queue (1000
  deep; the recorder's 10,000) can overflow, whatever the speed and however
  long the observer process stalls: the plant simply waits. Why not DDS acks
  (``Publisher.wait_for_all_acked``): Fast DDS acknowledges only on its
  heartbeat, every 3 s (measured: each wait took 2-3 s), and an ack says the
  sample reached the reader's history, not that the application took it. With
  no publisher on ``flow_topic`` (no observer running) the plant falls back to
  pure rate pacing, with a WARN; then only the queue depth protects.

Control (``control``): ``internal`` (the rig's own position controller) or
``external``: ``motor/voltage_cmd`` (std_msgs/Float64 [V]) applied with
zero-order hold; a command older than ``cmd_timeout_s`` (50 ms; plant time)
or none at all gives 0 V and an ERROR on ``/diagnostics``.

Before the scenario starts the node waits, up to ``wait_timeout_s``, until
``motor/state`` has ``min_subscribers`` matched subscriptions and the truth
topics ``min_truth_subscribers`` (then starts anyway with a WARN). At the end it
``hold``\\ s (stays up, publishing diagnostics) or ``exit``\\ s after the last
samples are acknowledged. Optional CAN: with ``can_interface`` set, the two
motor-controller frames of every sample also go onto that python-can bus.
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass
from typing import Any

import can
from geometry_msgs.msg import PointStamped, WrenchStamped
from rclpy.duration import Duration
from rclpy.task import Future
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64

from seca_ros.errors import CanConfigError, one_line
from seca_ros.io import cdr
from seca_ros.io.can_emitter import CanEmitter
from seca_ros.nodes.base import SecaNode, steady_clock
from seca_ros.nodes.diagnostics import DIAG_TASKS, ERROR, OK, WARN, LoopMonitor, NodeDiagnostics
from seca_ros.nodes.messages import NS_PER_S, joint_state, ns_to_stamp, point_raw, wrench
from seca_ros.nodes.parameters import NodeSettings, diagnostics_period_field, hardware_id_field
from seca_ros.nodes.qos import (
    CLOCK_QOS,
    COMMAND_QOS,
    ESTIMATE_QOS,
    FRAME_CLUTCH,
    FRAME_MOTOR,
    LATCHED_QOS,
    MOTOR_STATE_QOS,
    STREAM_QOS,
    TOPIC_CLOCK,
    TOPIC_MOTOR_STATE,
    TOPIC_REFERENCE_CLUTCH,
    TOPIC_TRUTH_CLUTCH,
    TOPIC_TRUTH_KISS,
    TOPIC_TRUTH_LOAD,
    TOPIC_VOLTAGE_CMD,
)
from seca_ros.nodes.runtime import run_node
from seca_ros.params import CHOICE, FINITE, INTEGER, NONNEGATIVE, STRING, rule_field
from seca_ros.scenario.reference import ReferenceSensor
from seca_ros.scenario.rig import RigSample, SimulatedRig
from seca_ros.scenario.scenarios import SCENARIO_NAMES, get_scenario


@dataclass(frozen=True)
class PlantSimConfig:
    """plant_sim's own parameters; the core groups come from the params file."""

    scenario: str = rule_field(CHOICE, SCENARIO_NAMES, default="nominal",
                               doc="named scenario of seca_ros.scenario.scenarios")
    time_mode: str = rule_field(CHOICE, ("wall", "sim"), default="wall",
                                doc="wall: real time on the system clock; sim: publish /clock")
    speed: float = rule_field(NONNEGATIVE, unit="1", default=1.0,
                              doc="sim mode: multiple of real time; 0 = as fast as flow "
                                  "control allows")
    sim_start_s: float = rule_field(FINITE, unit="s", default=0.0,
                                    doc="sim mode: /clock and the stamp of sample 0")
    flow_topic: str = rule_field(STRING, default="rise/load_torque",
                                 doc="sim mode: estimates that close the flow control loop")
    flow_window: int = rule_field(INTEGER, unit="samples", lo=1, default=500,
                                  doc="sim mode: most samples published ahead of the last "
                                      "estimate")
    control: str = rule_field(CHOICE, ("internal", "external"), default="internal",
                              doc="internal: the rig's position controller; external: "
                                  "motor/voltage_cmd")
    cmd_timeout_s: float = rule_field(NONNEGATIVE, unit="s", default=0.05,
                                      doc="external mode: an older command gives 0 V and ERROR")
    min_subscribers: int = rule_field(INTEGER, unit="1", lo=0, default=1,
                                      doc="matched motor/state subscriptions to wait for")
    min_truth_subscribers: int = rule_field(INTEGER, unit="1", lo=0, default=0,
                                            doc="matched subscriptions of each truth topic "
                                                "to wait for")
    wait_timeout_s: float = rule_field(NONNEGATIVE, unit="s", default=10.0,
                                       doc="longest wait for subscribers; then start anyway "
                                           "with a WARN")
    start_delay_s: float = rule_field(NONNEGATIVE, unit="s", default=0.2,
                                      doc="settle time after matching, for the subscribers")
    at_end: str = rule_field(CHOICE, ("hold", "exit"), default="hold",
                             doc="hold: stay up after the last sample; exit: end the process")
    can_interface: str = rule_field(STRING, default="",
                                    doc="python-can interface for the CAN frames ('' = off), "
                                        "e.g. virtual")
    can_channel: str = rule_field(STRING, default="", doc="python-can channel, e.g. vcan0")
    diagnostics_period_s: float = diagnostics_period_field()
    hardware_id: str = hardware_id_field()


# name -> (message type, topic relative to the namespace, QoS): the per-sample streams
PUBLISHERS: dict[str, tuple[type, str, Any]] = {
    "state": (JointState, TOPIC_MOTOR_STATE, MOTOR_STATE_QOS),
    "truth_load": (WrenchStamped, TOPIC_TRUTH_LOAD, STREAM_QOS),
    "truth_clutch": (WrenchStamped, TOPIC_TRUTH_CLUTCH, STREAM_QOS),
}
# latched, not a stream: at start and whenever the plant's kiss point changes (wear)
KISS_PUBLISHER = (PointStamped, TOPIC_TRUTH_KISS, LATCHED_QOS)
TICK_S = 1e-3          # pacing timer period [s]
END_ACK_WAIT_S = 5.0   # longest wait for the last acks before exiting [s] (3 s heartbeat)


def open_can(interface: str, channel: str) -> can.BusABC | None:
    """The python-can bus of the CAN frames, None without ``can_interface``."""
    if not interface:
        return None
    try:
        return can.Bus(interface=interface, channel=channel or None)
    except (can.CanError, ValueError, OSError) as exc:  # python-can's open errors
        raise CanConfigError(f"can_interface: cannot open {interface!r} channel "
                             f"{channel!r}: {one_line(exc)}") from None


class PlantSimNode(SecaNode):
    """The simulated rig: samples out, optional voltage command in."""

    NAME = "plant_sim"
    Config = PlantSimConfig
    CORE = True

    def __init__(self, settings: NodeSettings, **node_kwargs: Any) -> None:
        cfg = settings.config
        # a scenario the core groups refuse, a CAN bus that does not open: one line,
        # exit 2, before the node exists
        scenario = get_scenario(cfg.scenario, settings.params)
        can_bus = open_can(cfg.can_interface, cfg.can_channel)
        super().__init__(settings, **node_kwargs)
        self.scenario = scenario
        self.rig = SimulatedRig(self.scenario)
        self.ts_ns = int(round(self.scenario.sample_period * NS_PER_S))
        self.sim = cfg.time_mode == "sim"
        self.external = cfg.control == "external"
        self._can_bus = can_bus
        self.can = (CanEmitter(can_bus, counts_per_rev=self.params.sensor.encoder_counts)
                    if can_bus is not None else None)

        self.pubs = {name: self.create_publisher(msg, topic, qos)
                     for name, (msg, topic, qos) in PUBLISHERS.items()}
        self.pub_state = self.pubs["state"]
        self.pub_truth_load = self.pubs["truth_load"]
        self.pub_truth_clutch = self.pubs["truth_clutch"]
        self.streams = tuple(self.pubs.values())
        self.pub_truth_kiss = self.create_publisher(*KISS_PUBLISHER)
        # a torque sensor (SECA_MODEL.md §9), with sensor.reference_clutch
        self.reference = (ReferenceSensor(self.scenario.true_params.sensor)
                          if self.scenario.true_params.sensor.reference_clutch else None)
        self.pub_reference = (self.create_publisher(WrenchStamped,
                                                    TOPIC_REFERENCE_CLUTCH,
                                                    STREAM_QOS)
                              if self.reference is not None else None)
        self._kiss: float | None = None
        self.pub_clock = (self.create_publisher(Clock, TOPIC_CLOCK, CLOCK_QOS)
                          if self.sim else None)
        self.cmd: tuple[float, float] | None = None  # (volts, plant time of receipt [s])
        if self.external:
            self.create_subscription(Float64, TOPIC_VOLTAGE_CMD, self.on_cmd,
                                     COMMAND_QOS)
        if self.sim and cfg.flow_topic:
            self.create_subscription(WrenchStamped, cfg.flow_topic, self.on_flow,
                                     ESTIMATE_QOS, raw=True)

        self.state = "waiting"        # -> running -> done
        self.done = Future()
        self.exit_code = 0
        self.cmd_timeouts = 0         # samples run at 0 V for want of a fresh command
        self.cmd_age_s = math.inf
        self.flow_waits = 0           # ticks held back by the flow control
        self.flow_k = -1              # newest sample whose estimate came back
        self.flow = False             # flow control active (sim mode, observer present)
        self.max_burst = 0            # most samples published in one tick
        self._t_wait = time.monotonic()
        self._matched_at: float | None = None
        self._t_start = 0.0
        self.t0_ns = 0

        self.loop = LoopMonitor(TICK_S)
        self.diag = NodeDiagnostics(
            self, DIAG_TASKS["plant_sim"], cfg.diagnostics_period_s, self.loop,
            values_hook=self._diag_values, level_hook=self._diag_level)
        self.timer = self.create_timer(TICK_S, self.tick, clock=steady_clock())

    # -- callbacks ------------------------------------------------------------------------
    def on_cmd(self, msg: Float64) -> None:
        self.diag.note_input()
        self.cmd = (float(msg.data), self._plant_time())

    def on_flow(self, data: bytes) -> None:
        """An estimate came back: its sample has been taken and processed downstream."""
        try:
            k = (cdr.header_stamp_ns(data) - self.t0_ns) // self.ts_ns
        except cdr.CdrError:
            return
        self.flow_k = max(self.flow_k, k)

    def tick(self) -> None:
        """One pacing step: wait for subscribers, or publish every sample now due."""
        self.loop.tick()
        if self.state == "waiting":
            self._wait_for_subscribers()
            return
        if self.state == "done":
            return
        if self.rig.done:
            self._finish()
            return
        k = self.rig.k
        if self.sim:
            due = self.rig.n_samples if self.cfg.speed == 0.0 else self._due()
            if self.flow:
                limit = self.flow_k + 1 + self.cfg.flow_window
                if due > limit:
                    self.flow_waits += 1
                    due = limit
        else:
            due = self._due()
        due = min(due, self.rig.n_samples)
        n = due - k
        for _ in range(n):
            self._publish_sample(self.rig.step(self._command()))
        self.max_burst = max(self.max_burst, n)
        self.diag.processed = self.rig.k

    # -- the work -------------------------------------------------------------------------
    def _due(self) -> int:
        """Samples whose time has come: floor(elapsed × speed / Ts) + 1."""
        speed = self.cfg.speed if self.sim else 1.0
        elapsed = (time.monotonic() - self._t_start) * speed
        return int(elapsed / self.scenario.sample_period) + 1

    def _plant_time(self) -> float:
        """Now on the plant's clock [s]: monotonic (wall mode) or the current sample time."""
        if self.sim:
            return self.rig.k * self.scenario.sample_period
        return time.monotonic()

    def _sample_time(self) -> float:
        """The scheduled time of the sample about to be taken, on the same clock [s].

        The command's age is judged at the sample's own time, not at the moment a
        late tick gets round to it, so catching up after a stall of this process
        does not by itself time out a command that was fresh at that sample.
        """
        t = self.rig.k * self.scenario.sample_period
        return t if self.sim else self._t_start + t

    def _command(self) -> float | None:
        """None: the internal controller; else the held external voltage [V] or 0 V."""
        if not self.external:
            return None
        if self.cmd is None:
            self.cmd_age_s = math.inf
        else:
            self.cmd_age_s = max(0.0, self._sample_time() - self.cmd[1])
        if self.cmd_age_s > self.cfg.cmd_timeout_s:
            self.cmd_timeouts += 1
            return 0.0
        return self.cmd[0]

    def _publish_sample(self, s: RigSample) -> None:
        stamp_ns = self.t0_ns + s.k * self.ts_ns
        stamp = ns_to_stamp(stamp_ns)
        if self.pub_clock is not None:
            self.pub_clock.publish(Clock(clock=stamp))
        self.pub_state.publish(joint_state(stamp, s.theta_m, s.omega_m, s.u_volts))
        self.pub_truth_load.publish(wrench(stamp, FRAME_MOTOR, s.tau_load))
        self.pub_truth_clutch.publish(wrench(stamp, FRAME_CLUTCH, s.clutch_torque,
                                               s.normal_force))
        if self.pub_reference is not None:
            self.pub_reference.publish(wrench(stamp, FRAME_CLUTCH,
                                                     self.reference.measure(s.clutch_torque)))
        if s.kiss_point != self._kiss:
            self._kiss = s.kiss_point
            self.pub_truth_kiss.publish(point_raw(stamp_ns, s.kiss_point))
        if self.can is not None:
            self.can.emit(s.k, stamp_ns * 1e-9, s.theta_m, s.u_volts, s.current)

    def _matched(self) -> tuple[int, int]:
        return (self.pub_state.get_subscription_count(),
                min(self.pub_truth_load.get_subscription_count(),
                    self.pub_truth_clutch.get_subscription_count()))

    def _wait_for_subscribers(self) -> None:
        now = time.monotonic()
        state, truth = self._matched()
        ok = state >= self.cfg.min_subscribers and truth >= self.cfg.min_truth_subscribers
        if ok and self._matched_at is None:
            self._matched_at = now
        timed_out = now - self._t_wait > self.cfg.wait_timeout_s
        if timed_out and not ok:
            self.get_logger().warn(
                f"starting without all subscribers after {self.cfg.wait_timeout_s} s: "
                f"motor/state {state}/{self.cfg.min_subscribers}, truth "
                f"{truth}/{self.cfg.min_truth_subscribers}")
        elif not ok or now - self._matched_at < self.cfg.start_delay_s:
            return
        self._start()

    def _start(self) -> None:
        self.state = "running"
        if self.sim and self.cfg.flow_topic:
            topic = self.resolve_topic_name(self.cfg.flow_topic)
            self.flow = self.count_publishers(topic) > 0
            if not self.flow:
                self.get_logger().warn(f"no publisher on {topic}: no flow control, rate pacing "
                                       f"only (x{self.cfg.speed:g})")
        self._t_start = time.monotonic()
        if self.sim:
            self.t0_ns = int(round(self.cfg.sim_start_s * NS_PER_S))
        else:
            self.t0_ns = self.get_clock().now().nanoseconds
        self.get_logger().info(
            f"scenario {self.scenario.name!r}: {self.rig.n_samples} samples at "
            f"{1.0 / self.scenario.sample_period:g} Hz, {self.cfg.time_mode} time"
            + (f" x{self.cfg.speed:g}" if self.sim else "")
            + f", {self.cfg.control} control, t0 = {self.t0_ns} ns")

    def _finish(self) -> None:
        self.state = "done"
        self.diag.processed = self.rig.k
        self.get_logger().info(f"scenario done: {self.rig.k} samples published")
        self.diag.publish()  # the final counts, now rather than at the next period
        if self.cfg.at_end == "exit":
            # the last samples must reach the subscribers before the writers go away
            for p in self.streams:
                p.wait_for_all_acked(Duration(seconds=END_ACK_WAIT_S))
            self.done.set_result(True)

    # -- diagnostics ----------------------------------------------------------------------
    def _diag_values(self):
        state, truth = self._matched()
        yield "state", self.state
        yield "scenario", self.scenario.name
        yield "samples_published", self.rig.k
        yield "n_samples", self.rig.n_samples
        yield "motor_state_subscribers", state
        yield "truth_subscribers", truth
        yield "max_burst", self.max_burst
        if self.sim:
            yield "flow_control", self.flow
            yield "flow_waits", self.flow_waits
        if self.external:
            yield "cmd_age_s", f"{self.cmd_age_s:.3f}"
            yield "cmd_timeouts", self.cmd_timeouts
        if self.can is not None:
            yield "can_frames_sent", self.can.frames_sent

    def _diag_level(self, diag: NodeDiagnostics) -> None:
        if self.external and self.state == "running" and (
                self.cmd_age_s > self.cfg.cmd_timeout_s):
            diag.set_level(ERROR, f"voltage_cmd stale ({self.cmd_age_s * 1e3:.0f} ms > "
                                    f"{self.cfg.cmd_timeout_s * 1e3:.0f} ms): applying 0 V")
        elif self.state == "waiting":
            diag.set_level(WARN, "waiting for subscribers")
        else:
            diag.set_level(OK, f"{self.state}: {self.rig.k}/{self.rig.n_samples} samples")

    def close(self) -> None:
        if self.can is not None:
            self.can.close()
            self._can_bus.shutdown()


def main(args: list[str] | None = None) -> int:
    return run_node(PlantSimNode, args, prog="plant_sim")


if __name__ == "__main__":
    sys.exit(main())
