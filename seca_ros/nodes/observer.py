"""``observer``: the live RISE and PI disturbance observers on ``motor/state``.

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
time (``ros2 param set``); a bad value is refused with the reason and the
estimators go on with the old gains.
"""

from __future__ import annotations

import math
import sys
import time
from collections import deque

from geometry_msgs.msg import WrenchStamped
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState

from seca_ros.estimation.bank import GAIN_NAMES, EstimatorBank
from seca_ros.nodes import common as c
from seca_ros.params import ParamError

# The node's own parameters, (default, description); core groups come from the params file.
PARAMS = {
    "process_rate_hz": (1000.0, "rate of the timer that drains the sample queue [Hz]"),
    "input_timeout_s": (0.5, "no motor state for longer than this is an ERROR [s]"),
    "diagnostics_period_s": (1.0, "period of /diagnostics [s]"),
}
RUNTIME_GAINS = {f"observer.{g}": g for g in GAIN_NAMES}


def _stamp(sample: tuple[int, float, float, float]) -> int:
    return sample[0]


class ObserverNode(Node):
    """Motor state in, RISE and PI load/clutch estimates out."""

    def __init__(self) -> None:
        super().__init__("observer", namespace=c.DEFAULT_NAMESPACE)
        self.cfg = c.declare_node_params(self, PARAMS)
        rate = self.cfg["process_rate_hz"]
        if rate <= 0.0:
            raise ParamError(f"process_rate_hz: must be positive, got {rate!r}")
        self.params = c.declare_core_params(self)
        self.bank = EstimatorBank(self.params)
        # Load (or compile) the numba kernel now, not on the first live sample.
        EstimatorBank(self.params).update(1, 0.0, 0.0, 0.0)
        self.queue: deque[tuple[int, float, float, float]] = deque()
        self.resets = 0

        self.pubs = {name: self.create_publisher(WrenchStamped, topic, c.ESTIMATE_QOS)
                     for name, topic in (("rise_load", c.TOPIC_RISE_LOAD),
                                         ("pi_load", c.TOPIC_PI_LOAD),
                                         ("rise_clutch", c.TOPIC_RISE_CLUTCH),
                                         ("pi_clutch", c.TOPIC_PI_CLUTCH))}
        self.sub = self.create_subscription(JointState, c.TOPIC_MOTOR_STATE, self.on_state,
                                            c.MOTOR_STATE_QOS, raw=True)
        period = 1.0 / rate
        self.loop = c.LoopMonitor(period)
        self.diag = c.NodeDiagnostics(self, self.cfg["diagnostics_period_s"], self.loop,
                                      values_hook=self._diag_values, level_hook=self._diag_level)
        self.timer = self.create_timer(period, self.process, clock=c.steady_clock())
        self.add_on_set_parameters_callback(self.on_set_parameters)
        self._started = time.monotonic()
        self._reset_pending = False

    # -- callbacks: hand the data to the core -------------------------------------------
    def on_state(self, data: bytes) -> None:
        """Check the shape, queue the sample; estimation happens in :meth:`process`."""
        self.diag.note_input()
        sample = c.read_joint_state_raw(data)
        if isinstance(sample, str):
            self.diag.drop(sample)
            return
        self.queue.append(sample)

    def process(self) -> None:
        """Every queued sample through the bank, in stamp order, exactly once."""
        self.loop.tick()
        q, bank, wrench = self.queue, self.bank, c.wrench_raw
        rise_load, pi_load = self.pubs["rise_load"], self.pubs["pi_load"]
        rise_clutch, pi_clutch = self.pubs["rise_clutch"], self.pubs["pi_clutch"]
        motor, clutch = c.FRAME_MOTOR, c.FRAME_CLUTCH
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
        self.diag.processed = bank.samples

    def on_set_parameters(self, params: list[Parameter]):
        """Run-time gains go to the bank (validated there); anything else is refused."""
        gains = {}
        for p in params:
            if p.name in RUNTIME_GAINS:
                gains[RUNTIME_GAINS[p.name]] = p.value
            else:
                return c.set_parameters_result(
                    False, f"{p.name}: not changeable at run time (only "
                           f"{', '.join(sorted(RUNTIME_GAINS))}); restart the node")
        try:
            self.bank.set_gains(**gains)
        except ParamError as exc:
            self.get_logger().warn(f"gain change refused: {exc}")
            return c.set_parameters_result(False, str(exc))
        self.get_logger().info(f"gains changed: {gains}")
        return c.set_parameters_result(True)

    # -- diagnostics ----------------------------------------------------------------------
    def _diag_values(self):
        g = self.bank.gains
        yield "samples_rejected", sum(self.bank.rejected.values())
        for reason, n in sorted(self.bank.rejected.items()):
            yield f"rejected.{reason}", n
        yield "observer_resets", self.resets
        yield "queue_length", len(self.queue)
        yield "estimate_subscribers", min(p.get_subscription_count() for p in self.pubs.values())
        yield "gains", (f"gamma0={g.gamma0} rise_ks={g.rise_ks} rise_alpha={g.rise_alpha} "
                        f"rise_k1={g.rise_k1} gap_reset={g.gap_reset}")

    def _diag_level(self, diag: c.NodeDiagnostics) -> None:
        age = diag.last_input_age_s()
        if math.isinf(age):
            age = time.monotonic() - self._started
        if age > self.cfg["input_timeout_s"]:
            what = "no motor state yet" if diag.samples_in == 0 else "no motor state"
            diag.set_level(c.ERROR, f"{what} for {age:.2f} s (timeout "
                                    f"{self.cfg['input_timeout_s']} s): no estimates")
        elif self._reset_pending:
            self._reset_pending = False
            diag.set_level(c.WARN, f"observers restarted after a stamp gap ({self.resets} so far)")
        elif diag.dropped or any(self.bank.rejected.values()):
            diag.set_level(c.OK, "estimating; some samples rejected (see counts)")
        else:
            diag.set_level(c.OK, "estimating")


def main(args: list[str] | None = None) -> int:
    return c.run_node(ObserverNode, args, prog="observer")


if __name__ == "__main__":
    sys.exit(main())
