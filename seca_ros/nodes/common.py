"""Helpers shared by the thin nodes: executor, ``main()``, core parameters, QoS,
message building and ``/diagnostics``.

This is the only layer (with the node modules) that imports rclpy; the core
(physics, estimation, io) stays plain Python. A node is a small class whose
``__init__`` declares its parameters (:func:`declare_node_params`), loads the
core parameters (:func:`declare_core_params`) and creates its publishers,
subscriptions and timers; ``main()`` is ``return run_node(MyNode)``.

Core parameters in a node. ``--ros-args --params-file config/seca_params.yaml``
hands rclpy the ``/**`` section as dotted overrides (``plant.Rm``,
``observer.gamma0``, ...). Every node declares all of them (defaults: the
shipped file) with dynamic typing, reads them back into a nested mapping and
validates that once through :func:`seca_ros.params.params_from_dict`: the same
validation and the same one-line :class:`~seca_ros.params.ParamError` as the
offline core, and ``ros2 param get /seca/observer observer.gamma0`` shows the
value actually used. An override in a core group that is not a known key is an
error too (rclpy would otherwise ignore a misspelt key silently).

QoS. Motor state, truth and estimates are reliable, keep-last
:data:`STREAM_DEPTH` (1000 samples = 1 s at 1 kHz): the platform stalls up to
about 120 ms and a full garbage collection takes about 20 ms
(``shared/PLATFORM_NOTES.md``), so a keep-last-10 queue loses samples across
processes while 1000 leaves an order of magnitude of margin. Volatile
durability: a late joiner does not want a replay of old samples, and the plant
waits for its subscribers before it starts.
"""

from __future__ import annotations

import gc
import math
import signal
import sys
import time
from collections import Counter
from collections.abc import Callable, Iterable
from typing import Any

import rclpy
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import WrenchStamped
from rcl_interfaces.msg import ParameterDescriptor
from rclpy.clock import Clock, ClockType
from rclpy.exceptions import ParameterException
from rclpy.executors import Executor, ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState

from seca_ros import topics as T
from seca_ros.io import cdr
from seca_ros.params import GROUPS, ParamError, SecaParams, load_params, params_from_dict

# --- names of the contract (shared/INTERFACES.md, seca_ros/topics.py), relative to the
# node's namespace (default /seca) so that ``-r __ns:=/rig2`` moves a whole rig.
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
TOPIC_DIAGNOSTICS = T.DIAGNOSTICS  # absolute: one aggregated topic for all rigs
TOPIC_CLOCK = T.CLOCK

# --- QoS profiles
STREAM_DEPTH = 1000
STREAM_QOS = QoSProfile(
    reliability=ReliabilityPolicy.RELIABLE,
    history=HistoryPolicy.KEEP_LAST,
    depth=STREAM_DEPTH,
    durability=DurabilityPolicy.VOLATILE,
)
"""Per-sample streams (motor state, truth, estimates): nothing lost at 1 kHz."""
MOTOR_STATE_QOS = STREAM_QOS
ESTIMATE_QOS = STREAM_QOS
COMMAND_QOS = QoSProfile(reliability=ReliabilityPolicy.RELIABLE,
                         history=HistoryPolicy.KEEP_LAST, depth=10)
"""Voltage command: only the latest value matters (zero-order hold)."""
DIAGNOSTICS_QOS = QoSProfile(reliability=ReliabilityPolicy.RELIABLE,
                             history=HistoryPolicy.KEEP_LAST, depth=10)
CLOCK_QOS = QoSProfile(reliability=ReliabilityPolicy.BEST_EFFORT,
                       history=HistoryPolicy.KEEP_LAST, depth=1)
"""``/clock`` as rclpy's TimeSource subscribes it: only the newest time matters."""

NS_PER_S = 1_000_000_000
SPIN_SLICE_S = 0.1  # longest time a signal waits for the spin loop [s]


# --- executor and main ---------------------------------------------------------------

def make_executor() -> Executor:
    """``rclpy.experimental.EventsExecutor`` where it works, else SingleThreaded.

    Why: at 1 kHz the EventsExecutor costs 5-8 % CPU against 26-30 % and
    lost nothing across processes where the SingleThreadedExecutor lost 11-19
    samples in 20 s (PLATFORM_NOTES.md). Its ``spin_until_future_complete``
    without a timeout does not return on this build, so :func:`run_node` always
    spins with a timeout.
    """
    try:
        from rclpy.experimental import EventsExecutor

        return EventsExecutor()
    except Exception:  # noqa: BLE001 - missing or broken on this build: fall back
        return SingleThreadedExecutor()


def one_line(exc: BaseException) -> str:
    """First line of an exception's message, or its type name."""
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


def teardown(executor: Any, *nodes: Node | None) -> None:
    """Shut the executor down, destroy the nodes, shut rclpy down; each step tolerant
    of a context that is already gone."""
    if executor is not None:
        try:
            executor.shutdown()
        except Exception:  # noqa: BLE001 - context already gone
            pass
    for node in nodes:
        if node is not None:
            node.destroy_node()
    rclpy.try_shutdown()


def run_node(node_factory: Callable[[], Node], args: list[str] | None = None,
             prog: str | None = None) -> int:
    """``main()`` of every node: init, construct, spin, destroy, shutdown.

    A :class:`ParamError`/``ValueError``/rclpy parameter error while building
    the node (bad parameter file, bad value) is one line on stderr and exit
    status 2, never a traceback. SIGINT and SIGTERM only set a flag (Python
    handlers; rclpy's own would raise ``KeyboardInterrupt`` inside whatever
    callback runs at that moment); the spin loop sees it within
    :data:`SPIN_SLICE_S`, then the node is destroyed and rclpy shut down, exit
    status 0. A node that finishes on its own sets ``self.done`` (an
    ``rclpy.task.Future``) and may set ``self.exit_code``.
    """
    from rclpy.signals import SignalHandlerOptions
    from rclpy.task import Future

    prog = prog or (sys.argv[0].rsplit("/", 1)[-1] if sys.argv else "node")
    try:
        rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    except Exception as exc:  # noqa: BLE001 - e.g. an unparsable --params-file
        print(f"{prog}: error: {one_line(exc)}", file=sys.stderr)
        return 2
    stop = {"signal": None}

    def on_signal(signum: int, _frame: Any) -> None:
        stop["signal"] = signum

    previous = {sig: signal.signal(sig, on_signal) for sig in (signal.SIGINT, signal.SIGTERM)}
    node: Node | None = None
    executor: Executor | None = None
    code = 0
    try:
        try:
            node = node_factory()
        except (ParamError, ValueError, ParameterException) as exc:
            print(f"{prog}: error: {one_line(exc)}", file=sys.stderr)
            return 2
        executor = make_executor()
        executor.add_node(node)
        # Setup garbage is now permanent: no full collection of it at run time
        # (a 17-23 ms pause longer than a small queue lasts at 1 kHz).
        gc.freeze()
        done = getattr(node, "done", None) or Future()
        while stop["signal"] is None and rclpy.ok() and not done.done():
            executor.spin_until_future_complete(done, timeout_sec=SPIN_SLICE_S)
        code = int(getattr(node, "exit_code", 0) or 0)
    except ExternalShutdownException:
        code = 0
    finally:
        teardown(executor, node)
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    return code


# --- parameters ----------------------------------------------------------------------

_DYNAMIC = ParameterDescriptor(dynamic_typing=True)


def declare_core_params(node: Node, defaults: SecaParams | None = None) -> SecaParams:
    """Declare every ``group.key`` core parameter and return them validated.

    Defaults are the shipped ``config/seca_params.yaml`` (or ``defaults``);
    values from ``--params-file`` override them. Dynamic typing, so ``Rm: 1``
    (an integer in YAML) is accepted like the offline loader accepts it, and
    the type and range checks are the core's. Raises :class:`ParamError`.
    """
    base = (defaults or load_params()).as_ros_parameters()
    for name, value in base.items():
        node.declare_parameter(name, value, _DYNAMIC)
    overrides = getattr(node, "_parameter_overrides", {}) or {}
    for name in overrides:
        group = name.split(".", 1)[0]
        if "." in name and group in GROUPS and name not in base:
            raise ParamError(f"{name}: unknown parameter (value {overrides[name].value!r})")
    nested: dict[str, dict[str, Any]] = {g: {} for g in GROUPS}
    for name in base:
        group, key = name.split(".", 1)
        nested[group][key] = node.get_parameter(name).value
    return params_from_dict(nested)


def declare_node_params(node: Node, spec: dict[str, tuple[Any, str]]) -> dict[str, Any]:
    """Declare a node's own parameters, ``name -> (default, description)``, in one place.

    Returns the values in effect. Types follow the defaults (rclpy rejects an
    override of another type with a one-line ParameterException).
    """
    values = {}
    for name, (default, description) in spec.items():
        node.declare_parameter(name, default, ParameterDescriptor(description=description))
        values[name] = node.get_parameter(name).value
    return values


def steady_clock() -> Clock:
    """Wall-clock pacing for timers that must not follow ``/clock`` (diagnostics, queues)."""
    return Clock(clock_type=ClockType.STEADY_TIME)


# --- messages ------------------------------------------------------------------------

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


def read_joint_state(msg: JointState) -> tuple[float, float, float] | str:
    """``(θm, ωm, u)`` of a motor-state message, or the reason to reject it."""
    if list(msg.name) != [JOINT_NAME]:
        return "wrong_joint_name"
    if len(msg.position) != 1 or len(msg.velocity) != 1 or len(msg.effort) != 1:
        return "bad_array_length"
    theta, omega, u = msg.position[0], msg.velocity[0], msg.effort[0]
    if not (math.isfinite(theta) and math.isfinite(omega) and math.isfinite(u)):
        return "non_finite"
    return theta, omega, u


def read_joint_state_raw(data: bytes) -> tuple[int, float, float, float] | str:
    """``(stamp_ns, θm, ωm, u)`` of a serialized motor-state message, or the reason to
    reject it. Non-finite values pass: the estimator bank rejects and counts them,
    exactly as offline. Why raw: the CDR decoder is several times cheaper than
    rclpy's deserialization (PLATFORM_NOTES.md: raw 36-48k vs 20-24k msgs/s)."""
    try:
        js = cdr.decode_joint_state(data)
    except cdr.CdrError:
        return "undecodable"
    if js.names != (JOINT_NAME,):
        return "wrong_joint_name"
    if len(js.position) != 1 or len(js.velocity) != 1 or len(js.effort) != 1:
        return "bad_array_length"
    return js.stamp_ns, js.position[0], js.velocity[0], js.effort[0]


def wrench_raw(stamp_ns: int, frame_id: str, torque_z: float, force_z: float = 0.0) -> bytes:
    """Serialized truth/estimate ``WrenchStamped`` (publish the bytes: no rclpy serialization)."""
    return cdr.encode_wrench_stamped(stamp_ns, frame_id, (0.0, 0.0, force_z),
                                     (0.0, 0.0, torque_z))


# --- diagnostics ---------------------------------------------------------------------

# Levels as ints (the message field is a ``byte``: bytes of length 1 in rclpy).
OK = DiagnosticStatus.OK[0]
WARN = DiagnosticStatus.WARN[0]
ERROR = DiagnosticStatus.ERROR[0]


class LoopMonitor:
    """Counts late ticks of a fixed-rate timer (an overrun: interval > 2 periods)."""

    def __init__(self, period_s: float) -> None:
        self.period_s = period_s
        self.overruns = 0
        self.max_interval_s = 0.0
        self._last: float | None = None

    def tick(self) -> None:
        now = time.monotonic()
        if self._last is not None:
            dt = now - self._last
            self.max_interval_s = max(self.max_interval_s, dt)
            if dt > 2.0 * self.period_s:
                self.overruns += 1
        self._last = now


class NodeDiagnostics:
    """One ``DiagnosticStatus`` per node on ``/diagnostics`` at ``period_s`` (wall clock).

    The node updates the counters from its callbacks (``note_input``,
    ``processed``, ``drop``, ``set_level``); ``values_hook`` adds node-specific
    key/values, ``level_hook`` may set the level just before publishing.
    Standard keys: ``input_rate_hz``, ``last_input_age_s``, ``samples_in``,
    ``samples_processed``, ``dropped.<reason>``, ``timer_overruns``.
    """

    def __init__(self, node: Node, period_s: float = 1.0,
                 loop: LoopMonitor | None = None,
                 values_hook: Callable[[], Iterable[tuple[str, Any]]] | None = None,
                 level_hook: Callable[[NodeDiagnostics], None] | None = None) -> None:
        self._node = node
        self.name = node.get_fully_qualified_name()
        self.loop = loop
        self.values_hook = values_hook
        self.level_hook = level_hook
        self.samples_in = 0
        self.processed = 0
        self.dropped: Counter[str] = Counter()
        self.level = OK
        self.message = "ok"
        self._last_input: float | None = None
        self._rate_mark = (time.monotonic(), 0)
        self.input_rate_hz = 0.0
        self._pub = node.create_publisher(DiagnosticArray, TOPIC_DIAGNOSTICS, DIAGNOSTICS_QOS)
        self._timer = node.create_timer(period_s, self.publish, clock=steady_clock())

    def note_input(self, n: int = 1) -> None:
        self.samples_in += n
        self._last_input = time.monotonic()

    def drop(self, reason: str, n: int = 1) -> None:
        self.dropped[reason] += n

    def set_level(self, level: int, message: str) -> None:
        self.level, self.message = level, message

    def last_input_age_s(self) -> float:
        """Seconds since the last input (wall clock); inf before the first."""
        return math.inf if self._last_input is None else time.monotonic() - self._last_input

    def build(self) -> DiagnosticArray:
        now = time.monotonic()
        t0, n0 = self._rate_mark
        if now > t0:
            self.input_rate_hz = (self.samples_in - n0) / (now - t0)
        self._rate_mark = (now, self.samples_in)
        if self.level_hook is not None:
            self.level_hook(self)
        values: list[tuple[str, Any]] = [
            ("input_rate_hz", f"{self.input_rate_hz:.1f}"),
            ("last_input_age_s", f"{self.last_input_age_s():.3f}"),
            ("samples_in", self.samples_in),
            ("samples_processed", self.processed),
            ("dropped", sum(self.dropped.values())),
        ]
        values += [(f"dropped.{k}", v) for k, v in sorted(self.dropped.items())]
        if self.loop is not None:
            values += [("timer_overruns", self.loop.overruns),
                       ("timer_max_interval_s", f"{self.loop.max_interval_s:.4f}")]
        if self.values_hook is not None:
            values += list(self.values_hook())
        status = DiagnosticStatus(level=bytes([self.level]), name=self.name,
                                  message=self.message, hardware_id="seca")
        status.values = [KeyValue(key=k, value=str(v)) for k, v in values]
        arr = DiagnosticArray()
        arr.header.stamp = self._node.get_clock().now().to_msg()
        arr.status = [status]
        return arr

    def publish(self) -> None:
        self._pub.publish(self.build())


def level_of(status: DiagnosticStatus) -> int:
    """The level of a status as an int (OK, WARN, ERROR)."""
    lv = status.level
    return lv[0] if isinstance(lv, (bytes, bytearray)) else int(lv)


def diagnostic_values(status: DiagnosticStatus) -> dict[str, str]:
    """``key -> value`` of a status, for tests and the demo's progress bar."""
    return {kv.key: kv.value for kv in status.values}


def set_parameters_result(successful: bool, reason: str = "") -> Any:
    """``SetParametersResult`` for an ``add_on_set_parameters_callback``."""
    from rcl_interfaces.msg import SetParametersResult

    return SetParametersResult(successful=successful, reason=reason)

