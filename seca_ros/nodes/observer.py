"""``observer``: the live RISE and PI disturbance observers and the fused clutch-torque
estimator (SECA_MODEL.md §7) on ``motor/state``.

Wiring only: the subscription checks the message shape and queues
``(stamp_ns, θm, ωm, u)``; a fixed-rate timer (``process_rate_hz``, wall clock)
drains the whole queue through :meth:`EstimatorBank.update`, the very call the
offline analyzer's batch path ends in, and publishes the four estimates stamped
with their sample's stamp. Why a queue and a timer rather than estimating in the
callback: the executor may deliver several samples per wake-up after a stall
(PLATFORM_NOTES.md: single late ticks of 3-85 ms); the timer drains every
backlog in one go, sorted by stamp, each sample exactly once.

The bank rejects non-finite values and stamps not after the previous one
(duplicates, out of order), counted by reason; a stamp gap longer than
``observer.gap_reset`` restarts both observers (WARN). No input for longer than
``input_timeout_s`` is an ERROR on ``/diagnostics``. The gains
``observer.{gamma0,rise_ks,rise_alpha,rise_k1,gap_reset}`` may be set at run
time (``ros2 param set``; an integer is stored as a double); a bad value, or one
beyond the Euler stability limit ``gain × Ts < 2``, is refused with the reason
and the estimators go on with the old gains. The joint ``seca_motor`` is picked by
name, so a JointState with more joints is used, as offline.

The fused estimator publishes ``fused/load_torque`` and ``fused/clutch`` per sample and
the learned kiss point on ``fused/kiss_point`` (transient-local) at start and whenever
it changes. With ``fusion.state_file`` set, the node starts from the kiss point stored
there (a path that is not a regular file, or a file that cannot be read, is a one-line
error at start) and writes it atomically whenever it learns a new one; a write that
fails is a WARN, never a stop. Two observers on one state file: the second finds its
lock held (:class:`~seca_ros.estimation.kiss_state.KissStateFile`), warns once and runs
without persistence.

Publishers come from :data:`PUBLISHERS` (name -> message type, topic, QoS) and the
observer's own diagnostics values from :meth:`ObserverNode.diagnostics_values` (a
mapping): a new estimator adds a row and a few keys.
"""

from __future__ import annotations

import math
import sys
import time
from collections import deque
from dataclasses import dataclass
from typing import Any

from geometry_msgs.msg import PointStamped, WrenchStamped
from sensor_msgs.msg import JointState

from seca_ros.errors import ParamError, SecaError, one_line
from seca_ros.estimation.bank import GAIN_NAMES, EstimatorBank
from seca_ros.estimation.kiss_state import KissStateFile
from seca_ros.nodes.base import SecaNode, steady_clock
from seca_ros.nodes.diagnostics import DIAG_TASKS, ERROR, OK, WARN, LoopMonitor, NodeDiagnostics
from seca_ros.nodes.messages import point_raw, read_joint_state_raw, wrench_raw
from seca_ros.nodes.parameters import NodeSettings, diagnostics_period_field, hardware_id_field
from seca_ros.nodes.qos import (
    ESTIMATE_QOS,
    FRAME_CLUTCH,
    FRAME_MOTOR,
    LATCHED_QOS,
    MOTOR_STATE_QOS,
    TOPIC_FUSED_CLUTCH,
    TOPIC_FUSED_KISS,
    TOPIC_FUSED_LOAD,
    TOPIC_FUSED_SIGMA,
    TOPIC_MOTOR_STATE,
    TOPIC_PI_CLUTCH,
    TOPIC_PI_LOAD,
    TOPIC_RISE_CLUTCH,
    TOPIC_RISE_LOAD,
)
from seca_ros.nodes.runtime import run_node
from seca_ros.params import rule_field


@dataclass(frozen=True)
class ObserverConfig:
    """The observer's own parameters; the core groups come from the params file."""

    process_rate_hz: float = rule_field(doc="rate of the timer that drains the sample queue",
                                        unit="Hz", lo=1.0, hi=100_000.0, default=1000.0)
    input_timeout_s: float = rule_field(doc="no motor state for longer than this is an ERROR",
                                        unit="s", lo=0.001, hi=3600.0, default=0.5)
    diagnostics_period_s: float = diagnostics_period_field()
    hardware_id: str = hardware_id_field()
    # SECA_MODEL.md §9: an uncalibrated pack at the default tolerance sits just below 0.2
    sigma_warn_fraction: float = rule_field(
        doc="WARN on /diagnostics while engaged when 2 sigma(Tc-hat) exceeds this fraction "
            "of Tc-hat", unit="-", lo=0.0, hi=10.0, default=0.20)


RUNTIME_GAINS = {f"observer.{g}": g for g in GAIN_NAMES}

# name -> (message type, topic relative to the namespace, QoS); all raw-published
PUBLISHERS: dict[str, tuple[type, str, Any]] = {
    "rise_load": (WrenchStamped, TOPIC_RISE_LOAD, ESTIMATE_QOS),
    "pi_load": (WrenchStamped, TOPIC_PI_LOAD, ESTIMATE_QOS),
    "rise_clutch": (WrenchStamped, TOPIC_RISE_CLUTCH, ESTIMATE_QOS),
    "pi_clutch": (WrenchStamped, TOPIC_PI_CLUTCH, ESTIMATE_QOS),
    "fused_load": (WrenchStamped, TOPIC_FUSED_LOAD, ESTIMATE_QOS),
    "fused_clutch": (WrenchStamped, TOPIC_FUSED_CLUTCH, ESTIMATE_QOS),
    "fused_kiss": (PointStamped, TOPIC_FUSED_KISS, LATCHED_QOS),
    "fused_sigma": (WrenchStamped, TOPIC_FUSED_SIGMA, ESTIMATE_QOS),
}


def _stamp(sample: tuple[int, float, float, float]) -> int:
    return sample[0]


class ObserverNode(SecaNode):
    """Motor state in, RISE and PI load/clutch estimates out."""

    NAME = "observer"
    Config = ObserverConfig
    CORE = True
    RUNTIME = frozenset(RUNTIME_GAINS)

    def __init__(self, settings: NodeSettings, **node_kwargs: Any) -> None:
        state_file = settings.params.fusion.state_file
        # not a regular file (a FIFO), unreadable, no kiss point: one line, exit 2,
        # before the node exists
        state = KissStateFile(state_file) if state_file else None
        kiss = state.load() if state is not None else None
        super().__init__(settings, **node_kwargs)
        self.state_file = state_file
        self.state: KissStateFile | None = state
        if state is not None:
            if not self.state.persistent:
                self.get_logger().warn(f"fusion.state_file {self.state_file}: "
                                       f"{self.state.reason}; running without persistence")
        self.bank = EstimatorBank(self.params, kiss=kiss)
        self.mu_hat = math.nan          # the last defined μ̂
        self.state_errors = 0
        # Load (or compile) the numba kernel now, not on the first live sample.
        EstimatorBank(self.params).update(1, 0.0, 0.0, 0.0)
        self.queue: deque[tuple[int, float, float, float]] = deque()
        self.resets = 0

        self.pubs = {name: self.create_publisher(msg, topic, qos)
                     for name, (msg, topic, qos) in PUBLISHERS.items()}
        self.sub = self.create_subscription(JointState, TOPIC_MOTOR_STATE, self.on_state,
                                            MOTOR_STATE_QOS, raw=True)
        period = 1.0 / self.cfg.process_rate_hz
        self.loop = LoopMonitor(period)
        self.diag = NodeDiagnostics(
            self, DIAG_TASKS["observer"], self.cfg.diagnostics_period_s, self.loop,
            values_hook=self.diagnostics_values, level_hook=self._diag_level)
        self.timer = self.create_timer(period, self.process, clock=steady_clock())
        # the kiss point in force from the start (configured, or from the state file),
        # stamped 0: it was learned at no sample of this run and holds for all of them
        self.pubs["fused_kiss"].publish(point_raw(0, self.bank.kiss_point))
        if kiss is not None:
            self.get_logger().info(f"kiss point {kiss * 1e3:.4f} mm from {self.state_file}")
        self._started = time.monotonic()
        self._reset_pending = False
        # trust (§9): engaged as the estimator sees it: the gate open, the motor holding
        # (at most one encoder count a sample) and T̂c ≥ 90 % of the run's peak so far
        sensor = self.params.sensor
        self._count_speed = sensor.count_speed
        self._tc_peak = 0.0
        self._trust_ratio = 0.0      # largest 2σ/T̂c while engaged since the last report
        self._trust_last = math.nan  # 2σ/T̂c of the last engaged sample

    # -- callbacks: hand the data to the core -------------------------------------------
    def on_state(self, data: bytes) -> None:
        """Check the shape, queue the sample; estimation happens in :meth:`process`."""
        self.diag.note_input()
        sample = read_joint_state_raw(data)
        if isinstance(sample, str):
            self.diag.drop(sample)
            return
        self.queue.append(sample)

    def process(self) -> None:
        """Every queued sample through the bank, in stamp order, exactly once."""
        self.loop.tick()
        q, bank, wrench = self.queue, self.bank, wrench_raw
        rise_load, pi_load = self.pubs["rise_load"], self.pubs["pi_load"]
        rise_clutch, pi_clutch = self.pubs["rise_clutch"], self.pubs["pi_clutch"]
        fused_load, fused_clutch = self.pubs["fused_load"], self.pubs["fused_clutch"]
        fused_sigma = self.pubs["fused_sigma"]
        motor, clutch = FRAME_MOTOR, FRAME_CLUTCH
        if not q:
            self.diag.processed = bank.samples
            return
        # Stamp order within what has arrived since the last tick (a swapped pair is
        # estimated, not dropped); a stamp older than one already estimated is dropped.
        batch = sorted(q, key=_stamp) if len(q) > 1 else list(q)
        q.clear()
        for stamp_ns, theta, omega, u in batch:
            est = bank.update(stamp_ns, theta, omega, u)
            if est is None:
                continue  # non-finite or not after the previous stamp: counted by the bank
            if est.reset:
                self.resets += 1
                self._reset_pending = True
                self.get_logger().warn(
                    f"stamp gap > observer.gap_reset = {bank.gains.gap_reset} s: "
                    f"observers restarted at stamp {stamp_ns} ns")
            # pre-serialized: the same bytes rclpy would make, at a fraction of the cost
            rise_load.publish(wrench(stamp_ns, motor, est.rise_load))
            pi_load.publish(wrench(stamp_ns, motor, est.pi_load))
            rise_clutch.publish(wrench(stamp_ns, clutch, est.rise_clutch, est.rise_normal_force))
            pi_clutch.publish(wrench(stamp_ns, clutch, est.pi_clutch, est.pi_normal_force))
            fused_load.publish(wrench(stamp_ns, motor, est.fused_load))
            fused_clutch.publish(wrench(stamp_ns, clutch, est.fused_clutch,
                                        est.fused_normal_force))
            fused_sigma.publish(wrench(stamp_ns, clutch, est.fused_clutch_sigma,
                                       est.fused_normal_force_sigma))
            self._trust(est.gate_open, omega, est.fused_clutch, est.fused_clutch_sigma)
            if est.mu_hat == est.mu_hat:      # not NaN
                self.mu_hat = est.mu_hat
            if est.kiss_changed:
                self._kiss_learned(stamp_ns, est.kiss_point)
        self.diag.processed = bank.samples

    def _trust(self, gate_open: bool, omega: float, tc: float, sigma: float) -> None:
        """Keep 2σ/T̂c of the engaged samples for the diagnostics' WARN."""
        if not gate_open:
            self._tc_peak = 0.0
            return
        self._tc_peak = max(self._tc_peak, tc)
        holding = abs(omega) <= 1.5 * self._count_speed
        if holding and tc > 0.0 and tc >= 0.9 * self._tc_peak:
            ratio = 2.0 * sigma / tc
            self._trust_last = ratio
            self._trust_ratio = max(self._trust_ratio, ratio)

    def _kiss_learned(self, stamp_ns: int, kiss: float) -> None:
        """Publish (latched) and keep the new kiss point."""
        self.pubs["fused_kiss"].publish(point_raw(stamp_ns, kiss))
        self.get_logger().info(f"kiss point learned: {kiss * 1e3:.4f} mm "
                               f"(engagement {self.bank.engagements})")
        if self.state is None:
            return
        try:
            self.state.save(kiss, self.bank.engagements, stamp_ns)
        except (OSError, SecaError) as exc:   # a full disk, a link planted there since
            self.state_errors += 1
            why = exc.strerror if isinstance(exc, OSError) and exc.strerror else one_line(exc)
            self.get_logger().warn(f"fusion.state_file {self.state_file}: cannot write ({why})")

    def close(self) -> None:
        if self.state is not None:
            self.state.close()                    # releases the state file's lock

    def apply_runtime(self, changes: dict[str, Any]) -> str | None:
        """Run-time gains (already checked by their rule): the whole set validated again
        (stability limit at this sample period), then handed to the bank."""
        gains = {RUNTIME_GAINS[name]: value for name, value in changes.items()}
        try:
            params = self.params.with_group("observer", **gains)
            self.bank.set_gains(**gains)
        except ParamError as exc:
            return str(exc)
        self.params = params
        self.get_logger().info(f"gains changed: {gains}")
        return None

    # -- diagnostics ----------------------------------------------------------------------
    def diagnostics_values(self) -> dict[str, Any]:
        """The observer's own key/values on ``/diagnostics`` (after the standard ones)."""
        g = self.bank.gains
        values: dict[str, Any] = {"samples_rejected": sum(self.bank.rejected.values())}
        for reason, n in sorted(self.bank.rejected.items()):
            values[f"rejected.{reason}"] = n
        values["observer_resets"] = self.resets
        values["queue_length"] = len(self.queue)
        values["estimate_subscribers"] = min(p.get_subscription_count()
                                             for p in self.pubs.values())
        values["gains"] = (f"gamma0={g.gamma0} rise_ks={g.rise_ks} rise_alpha={g.rise_alpha} "
                           f"rise_k1={g.rise_k1} gap_reset={g.gap_reset}")
        accepted, rejected = self.bank.kiss_fits
        values["mu_hat"] = self.mu_hat
        values["kiss_point_m"] = self.bank.kiss_point
        values["engagements"] = self.bank.engagements
        values["kiss_fits_accepted"] = accepted
        values["kiss_fits_rejected"] = rejected
        values["state_file_errors"] = self.state_errors
        values["clutch_2sigma_fraction"] = self._trust_last
        values["kiss_point_sd_m"] = self.bank.kiss_spread
        return values

    def _diag_level(self, diag: NodeDiagnostics) -> None:
        age = diag.last_input_age_s()
        if math.isinf(age):
            age = time.monotonic() - self._started
        if age > self.cfg.input_timeout_s:
            what = "no motor state yet" if diag.samples_in == 0 else "no motor state"
            diag.set_level(ERROR, f"{what} for {age:.2f} s (timeout "
                                         f"{self.cfg.input_timeout_s} s): no estimates")
        elif self._reset_pending:
            self._reset_pending = False
            diag.set_level(WARN,
                           f"observers restarted after a stamp gap ({self.resets} so far)")
        elif self._trust_ratio > self.cfg.sigma_warn_fraction:
            diag.set_level(WARN, f"clutch torque uncertain: 2 sigma up to "
                                        f"{100 * self._trust_ratio:.0f} % of Tc-hat while "
                                        f"engaged (> {100 * self.cfg.sigma_warn_fraction:.0f} "
                                        f"%): calibrate the pack (seca calibrate)")
        elif self.state_errors:
            diag.set_level(WARN, f"estimating; fusion.state_file not writable "
                                        f"({self.state_errors} failed writes)")
        elif diag.dropped or any(self.bank.rejected.values()):
            diag.set_level(OK, "estimating; some samples rejected (see counts)")
        else:
            diag.set_level(OK, "estimating")
        self._trust_ratio = 0.0      # each report says what happened since the last one


def main(args: list[str] | None = None) -> int:
    return run_node(ObserverNode, args, prog="observer")


if __name__ == "__main__":
    sys.exit(main())
