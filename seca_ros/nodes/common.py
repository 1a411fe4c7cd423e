"""The one runtime of the five nodes: ``main()``, executor, signals, parameters,
QoS, message building and ``/diagnostics``.

This is the only layer (with the node modules) that imports rclpy; the core
(physics, estimation, io) stays plain Python. A node is a small class derived
from :class:`SecaNode`; its ``__init__`` declares its own configuration (a frozen
dataclass whose fields carry the rule, as in :mod:`seca_ros.params`) and, if it
needs them, the core parameters, then creates its publishers, subscriptions and
timers; ``main()`` is ``return run_node(MyNode, args, prog="name")``.

Runtime (:func:`run_node`, the shape of ros2/demos' ``listener_serialized.py``):
init, construct, spin in :data:`SPIN_SLICE_S` slices, then ``destroy_node`` and
``try_shutdown`` in ``finally``, :func:`bounded` against a Fast DDS hang. One
executor choice (:func:`make_executor`), one signal path (SIGINT/SIGTERM, handled
from the first line of :func:`run_node`: during start they abandon it, then they set a
flag that the loop sees within a slice). Bad input (a
:class:`~seca_ros.errors.SecaError`: a parameter, a file, a bag) is one line
``<prog>: error: ...`` and exit status 2, at start or while running; any other
exception is a bug: its traceback, exit status 1.

Parameters. Every declared parameter has its own ``ParameterDescriptor``: type,
description with unit, ranges from the field's limits, ``read_only`` unless the
node changes it at run time. Values are checked by the field's rule before they
are declared (one message ``key: reason, got value``); integers given for a
floating-point parameter are stored as doubles (params file, ``-p``, and ``ros2
param set`` through a pre-set callback). A key the node does not know is refused,
except the core groups' keys of the shared ``/**`` section. The ``-p`` overrides
of the command line are handed to the node once more as its own arguments
(:func:`param_cli_args`): rcl merges a ``-p`` into a params-file value of another
type by setting a second field of the same variant, and rclpy then reads the
first one set (bool, integer, double, string ...), so ``-p observer.gamma0:=abc``
over a file's ``100.0`` came out as 100.0; parsed alone, the node's own
arguments replace the merged value and the rule refuses ``'abc'``.

QoS. Motor state, truth and estimates are reliable, keep-last
:data:`STREAM_DEPTH` (1000 samples = 1 s at 1 kHz): the platform stalls up to
about 120 ms and a full garbage collection takes about 20 ms
(``shared/PLATFORM_NOTES.md``), so a keep-last-10 queue loses samples across
processes while 1000 leaves an order of magnitude of margin. Volatile
durability: a late joiner does not want a replay of old samples, and the plant
waits for its subscribers before it starts.
"""

from __future__ import annotations

import array
import contextlib
import faulthandler
import functools
import gc
import math
import signal
import sys
import time
from collections import Counter
from collections.abc import Callable, Iterable, Iterator, Mapping
from dataclasses import MISSING, fields
from typing import Any

import rclpy
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import WrenchStamped
from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    SetParametersResult,
)
from rclpy.clock import Clock, ClockType
from rclpy.exceptions import ParameterException
from rclpy.executors import Executor, ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions
from rclpy.task import Future
from sensor_msgs.msg import JointState

try:
    from rclpy.experimental import EventsExecutor
except ImportError:         # an rclpy without it: the SingleThreadedExecutor
    EventsExecutor = None

from seca_ros import params as params_mod
from seca_ros import topics as T
from seca_ros.errors import ParamError, SecaError, one_line
from seca_ros.io import cdr
from seca_ros.params import (
    GROUPS,
    SecaParams,
    limits,
    load_params,
    params_from_dict,
    rule_field,
)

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
TOPIC_FUSED_LOAD = relative(T.FUSED_LOAD)
TOPIC_FUSED_CLUTCH = relative(T.FUSED_CLUTCH)
TOPIC_FUSED_KISS = relative(T.FUSED_KISS)
TOPIC_FUSED_SIGMA = relative(T.FUSED_SIGMA)
TOPIC_REFERENCE_CLUTCH = relative(T.REFERENCE_CLUTCH)
TOPIC_TRUTH_KISS = relative(T.TRUTH_KISS)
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
"""``/clock`` as rclpy's TimeSource subscribes it: only the newest time matters."""

NS_PER_S = 1_000_000_000
SPIN_SLICE_S = 0.1  # longest time a signal waits for the spin loop [s]
STEP_MARGIN_S = 0.002  # a stepping node gets the CPU back this long before it asked [s]


# --- executor and main ---------------------------------------------------------------

def make_executor(context: Any = None) -> Executor:
    """``rclpy.experimental.EventsExecutor`` where it works, else SingleThreaded.

    Why: at 1 kHz the EventsExecutor costs 5-8 % CPU against 26-30 % and
    lost nothing across processes where the SingleThreadedExecutor lost 11-19
    samples in 20 s (PLATFORM_NOTES.md). Its ``spin()`` never fires timers on
    the Jazzy wheels and ``spin_until_future_complete`` without a timeout does
    not return, so :func:`run_node` always spins in slices with a timeout.
    """
    if EventsExecutor is None:
        return SingleThreadedExecutor(context=context)
    return EventsExecutor(context=context)


# The DDS part of a teardown (executor, endpoints, participant) takes 7-11 ms here (an
# observer, the machine loaded); one that has not finished after 500 times that is
# stuck in Fast DDS: a deadlock of its event thread against a discovery thread while
# other participants remove their endpoints (eProsima/Fast-DDS#6502, #6193; gdb saw it
# with 16 nodes failing at once in one domain). 5 s is as long as ros2 launch waits after
# its SIGINT before it sends SIGTERM, which a stuck process could not honour anyway.
TEARDOWN_TIMEOUT_S = 5.0


@contextlib.contextmanager
def bounded(timeout_s: float = TEARDOWN_TIMEOUT_S) -> Iterator[None]:
    """Bound a step of the DDS teardown: if it has not returned within ``timeout_s``,
    the tracebacks of every thread go to stderr (where it hung, after the line
    ``Timeout (0:00:05)!``) and the process ends with status 1. faulthandler's
    watchdog is a C thread, so it fires while the stuck call holds the GIL, as
    rclpy's destroy calls do: a Python timer thread would wait for the GIL for ever,
    and so would this process's signal handlers."""
    stderr = sys.__stderr__
    armed = False
    if stderr is not None:
        with contextlib.suppress(AttributeError, ValueError, OSError):
            faulthandler.dump_traceback_later(timeout_s, exit=True, file=stderr)
            armed = True
    try:
        yield
    finally:
        if armed:
            faulthandler.cancel_dump_traceback_later()


def teardown(executor: Any, *nodes: Node | None) -> None:
    """Shut the executor down, release the nodes' own resources (a bag, a bus), destroy
    the nodes, shut rclpy down; each step tolerant of a context that is already gone.
    The DDS steps are :func:`bounded`; releasing is not (a bag's summary must be
    written, however long it takes)."""
    if executor is not None:
        with bounded():
            try:
                executor.shutdown()
            except RuntimeError:  # context already gone
                pass
    live = [node for node in nodes if node is not None]
    try:
        for node in live:
            release = getattr(node, "release", None)
            if release is not None:
                release()
    finally:  # a release that raised (a bug) still leaves the graph while rclpy runs
        with bounded():
            for node in live:
                node.destroy_node()
            rclpy.try_shutdown()


# The command line given to rclpy.init by run_node; its -p overrides are handed to
# the node again (param_cli_args). None outside run_node (a node built in a test).
_CLI_ARGS: list[str] | None = None
# True while run_node builds its node: a SecaNode whose __init__ raises then travels on
# the exception (half_built_node) to run_node's teardown instead of being destroyed at once.
_BUILDING = False
# flags of --ros-args that take one argument (rcl's arguments.c)
_ROS_FLAGS_WITH_ARG = {"-r", "--remap", "-p", "--param", "--params-file", "-e", "--enclave",
                       "--log-level", "--log-config-file", "--log-file-name"}


def _ros_flags(argv: list[str]) -> Iterator[tuple[str, str | None]]:
    """``(flag, argument)`` of every flag with an argument inside ``--ros-args`` ...
    ``--`` sections of ``argv`` (argument None where the command line ends first)."""
    in_ros, k = False, 0
    while k < len(argv):
        tok = argv[k]
        if tok == "--ros-args":
            in_ros = True
        elif tok == "--" and in_ros:
            in_ros = False
        elif in_ros and tok in _ROS_FLAGS_WITH_ARG:
            yield tok, argv[k + 1] if k + 1 < len(argv) else None
            k += 1
        k += 1


def param_cli_args(argv: list[str] | None = None) -> list[str] | None:
    """``["--ros-args", "-p", "k:=v", ...]``: the ``-p`` overrides of ``argv`` (default:
    the command line of :func:`run_node`), in order; None if there are none."""
    argv = _CLI_ARGS if argv is None else argv
    out: list[str] = []
    for flag, arg in _ros_flags(argv or []):
        if flag in ("-p", "--param") and arg is not None:
            out += ["-p", arg]
    return ["--ros-args", *out] if out else None


def check_ros_args(argv: list[str]) -> None:
    """The ``-p`` rules and ``--params-file`` files of ``argv`` checked before rcl sees
    them: rcl refuses them with a log line of its own and a message without the key
    (``-p interface:=`` is "Couldn't parse parameter override rule"); here each is a
    :class:`ParamError` naming the key or the file."""
    for flag, arg in _ros_flags(argv):
        if arg is None:
            continue
        if flag in ("-p", "--param"):
            name, sep, value = arg.partition(":=")
            if not sep or not name:
                raise ParamError(f"-p {arg}: expected name:=value")
            if not value.strip():
                raise ParamError(f"{name.rsplit(':', 1)[-1]}: empty value in -p {arg} "
                                 f"(an empty text is -p \"{name}:=''\")")
        elif flag in ("-r", "--remap"):
            lhs, sep, rhs = arg.partition(":=")
            if not sep or not lhs or not rhs:
                raise ParamError(f"-r {arg}: expected from:=to")
        elif flag == "--params-file":
            check_params_file(arg)


def check_params_file(path: str) -> None:
    """A ``--params-file`` in the shape rcl's parser accepts (node name -> mapping with
    ``ros__parameters``), else a :class:`ParamError` naming the file: checked before
    rcl parses it, whose refusal has neither the file's name nor a public exception
    type."""
    doc = params_mod.read_yaml_file(path)
    if not isinstance(doc, dict) or not doc:
        raise ParamError(f"{path}: expected a ROS 2 parameter file (node name: "
                         f"ros__parameters: ...)")
    _check_params_section(path, doc, "")


def _check_params_section(path: str, doc: dict, above: str) -> None:
    """Each key is a node name with ``ros__parameters``, or a namespace holding more
    (``seca: observer: ros__parameters:``, as rcl reads nested namespaces)."""
    for name, section in doc.items():
        where = f"{above}/{name}" if above else str(name)
        if not isinstance(section, dict) or not section:
            raise ParamError(f"{path}: section {where!r} has no ros__parameters mapping")
        if "ros__parameters" in section:
            if not isinstance(section["ros__parameters"], dict):
                raise ParamError(f"{path}: section {where!r} has no ros__parameters mapping")
        else:
            _check_params_section(path, section, where)


def run_node(node_factory: Callable[[], Node], args: list[str] | None = None,
             prog: str | None = None) -> int:
    """``main()`` of every node: init, construct, spin, destroy, shutdown.

    Bad input (:class:`SecaError`, or rclpy refusing a parameter value) while
    building the node or while it runs is one line on stderr and exit status 2,
    never a traceback; any other exception is a bug and propagates (traceback,
    exit status 1). The handlers of SIGINT and SIGTERM are installed first, before
    any file is checked or DDS touched. While the node starts, a signal raises
    :class:`StartInterrupted` there, so a start that waits ends at once; once it
    runs, a signal only sets a flag (rclpy's own handler would raise
    ``KeyboardInterrupt`` inside whatever callback runs at that moment) that the
    loop sees within :data:`SPIN_SLICE_S`; then the node is destroyed and rclpy
    shut down, exit status 0 either way. Input files (``--params-file``, a state
    file) are checked with ``stat`` before they are opened (:mod:`seca_ros.inputs`),
    so a FIFO is one line, exit status 2, never a wait. A node that finishes on its
    own sets ``self.done`` (an ``rclpy.task.Future``) and may set
    ``self.exit_code``; a node that drives its own work (``replay``) has a
    ``step()`` method, called between executor slices: it returns the seconds
    until it needs the CPU again, or None when it has finished.
    """
    prog = prog or (sys.argv[0].rsplit("/", 1)[-1] if sys.argv else "node")
    cli_args = list(sys.argv if args is None else args)
    stop: dict[str, Any] = {"signal": None, "starting": True}

    def on_signal(signum: int, _frame: Any) -> None:
        stop["signal"] = signum
        if stop["starting"]:      # nothing to finish yet: abandon whatever start is doing
            raise StartInterrupted(signum)

    # First of all, before any file is opened or DDS is touched: from here on SIGINT and
    # SIGTERM end the node whatever it is doing (the files are checked unopened too).
    previous = {sig: signal.signal(sig, on_signal) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        try:
            check_ros_args(cli_args)
        except ParamError as exc:
            print(f"{prog}: error: {one_line(exc)}", file=sys.stderr)
            return 2
        try:
            rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
        except RuntimeError as exc:
            # What check_ros_args does not know (a log level, an enclave, a remap rule's
            # syntax) rcl refuses here; rclpy raises it as a RuntimeError (its RCLError has
            # no public name), naming the argument: bad input, one line.
            print(f"{prog}: error: {one_line(exc)}", file=sys.stderr)
            return 2
        return _run_started(node_factory, prog, cli_args, stop)
    except StartInterrupted:
        return 0                  # stopped before it ran: nothing half-done to report
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


class StartInterrupted(BaseException):
    """SIGINT or SIGTERM while a node starts: raised by the signal handler so that a
    start that waits (on DDS, on a slow file system) ends at once. A BaseException,
    like KeyboardInterrupt, so no ``except Exception`` on the way swallows it."""


def _run_started(node_factory: Callable[[], Node], prog: str, cli_args: list[str],
                 stop: dict[str, Any]) -> int:
    """The part of :func:`run_node` after ``rclpy.init``: construct, spin, tear down."""
    global _CLI_ARGS, _BUILDING

    _CLI_ARGS = cli_args
    node: Node | None = None
    executor: Executor | None = None
    code = 0
    try:
        _BUILDING = True
        try:
            node = node_factory()
        except BaseException as exc:  # destroyed in teardown, after the error is told
            node = getattr(exc, "half_built_node", None)
            raise
        finally:
            _BUILDING = False
        executor = make_executor()
        executor.add_node(node)
        stop["starting"] = False  # running: a signal only sets the flag the loop sees
        # Setup garbage is now permanent: no full collection of it at run time
        # (a 17-23 ms pause longer than a small queue lasts at 1 kHz).
        gc.freeze()
        done = getattr(node, "done", None) or Future()
        step = getattr(node, "step", None)
        while stop["signal"] is None and rclpy.ok() and not done.done():
            if step is None:
                executor.spin_until_future_complete(done, timeout_sec=SPIN_SLICE_S)
                continue
            wait = step()
            if wait is None:
                break
            if wait > STEP_MARGIN_S:  # serve callbacks (services, timers) in the gap
                executor.spin_once(timeout_sec=min(wait - STEP_MARGIN_S, SPIN_SLICE_S))
        code = int(getattr(node, "exit_code", 0) or 0)
    except (SecaError, ParameterException) as exc:
        print(f"{prog}: error: {one_line(exc)}", file=sys.stderr)
        code = 2
    except ExternalShutdownException:
        code = 0
    except StartInterrupted:
        code = 0                  # a signal while the node was being built
    finally:
        stop["starting"] = False  # a second signal during teardown only sets the flag
        teardown(executor, node)
        _CLI_ARGS = None
    # destroy_node may fail too (a recorder that cannot close its bag)
    return code or int(getattr(node, "exit_code", 0) or 0)


# --- parameters ----------------------------------------------------------------------

_TYPE_OF_RULE = {
    params_mod.POSITIVE: Parameter.Type.DOUBLE,
    params_mod.NONNEGATIVE: Parameter.Type.DOUBLE,
    params_mod.FINITE: Parameter.Type.DOUBLE,
    params_mod.INTEGER: Parameter.Type.INTEGER,
    params_mod.CHOICE: Parameter.Type.STRING,
    params_mod.STRING: Parameter.Type.STRING,
    params_mod.BOOL: Parameter.Type.BOOL,
    params_mod.STRINGS: Parameter.Type.STRING_ARRAY,
    params_mod.FLOATS: Parameter.Type.DOUBLE_ARRAY,
}
INT64_MIN, INT64_MAX = -(2**63), 2**63 - 1


def descriptor(name: str, meta: Any, read_only: bool, core: bool = False) -> ParameterDescriptor:
    """The ``ParameterDescriptor`` of one field: type, description with unit, range
    from its limits (for the rule's own bound, e.g. >= 0), read-only flag."""
    rule = meta["rule"]
    ptype = _TYPE_OF_RULE[rule]
    text = params_mod.describe(meta)
    if rule == params_mod.CHOICE:
        text += f" (one of: {', '.join(meta['choices'])})"
    elif rule == params_mod.POSITIVE and limits(meta, core)[0] is None:
        text += " (> 0)"
    d = ParameterDescriptor(name=name, type=ptype.value, description=text, read_only=read_only,
                            additional_constraints=meta.get("constraint", ""))
    lo, hi = limits(meta, core)
    if rule == params_mod.NONNEGATIVE and lo is None:
        lo = 0.0
    if ptype == Parameter.Type.DOUBLE and (lo is not None or hi is not None):
        d.floating_point_range = [FloatingPointRange(
            from_value=-math.inf if lo is None else float(lo),
            to_value=math.inf if hi is None else float(hi), step=0.0)]
    elif ptype == Parameter.Type.INTEGER and (lo is not None or hi is not None):
        d.integer_range = [IntegerRange(from_value=INT64_MIN if lo is None else int(lo),
                                        to_value=INT64_MAX if hi is None else int(hi), step=1)]
    return d


# rclpy's own parameters, declared by every Node (TimeSource, TypeDescriptionService)
RCLPY_PARAMETERS = frozenset({"use_sim_time", "start_type_description_service"})


def take_overrides(node: Node) -> dict[str, Parameter]:
    """The parameter overrides (params file, ``-p``, constructor) of a node built with
    ``automatically_declare_parameters_from_overrides=True``, undeclared again so that
    each can be checked and declared with its own descriptor (:func:`declare_field`);
    rclpy's own parameters stay as rclpy declared them."""
    names = [n for n in node.list_parameters([], 0).names if n not in RCLPY_PARAMETERS]
    overrides = dict(zip(names, node.get_parameters(names), strict=True))
    for name in names:
        node.undeclare_parameter(name)
    return overrides


def _override(node: Node, name: str) -> tuple[bool, Any]:
    """``(present, value)`` of a parameter override (params file, -p, constructor)."""
    overrides = getattr(node, "overrides", {})
    if name not in overrides:
        return False, None
    p = overrides[name]
    if p.type_ == Parameter.Type.NOT_SET:
        return True, None
    value = p.value
    if isinstance(value, array.array):
        value = value.tolist()
    return True, value


def declare_field(node: Node, name: str, meta: Any, default: Any, read_only: bool,
                  core: bool = False) -> Any:
    """Declare one parameter with its own descriptor; the value (override or default)
    is checked by the field's rule first (:class:`ParamError` naming ``name``)."""
    present, raw = _override(node, name)
    if present and raw is None and meta["rule"] == params_mod.STRING:
        raw = ""  # `-p output:=` : an empty text
    value = params_mod.coerce(name, meta, raw if present else default, core)
    desc = descriptor(name, meta, read_only, core)
    if meta["rule"] == params_mod.STRINGS and not value:
        # rclpy infers a byte array from [], and a parameter declared by type alone stays
        # "not set": declare the type, set [] while writable, then the real descriptor
        writable = ParameterDescriptor(name=name, type=desc.type, description=desc.description)
        node.declare_parameter(name, Parameter.Type.STRING_ARRAY, writable,
                               ignore_override=True)
        node.set_parameters([Parameter(name, Parameter.Type.STRING_ARRAY, [])])
        node.set_descriptor(name, desc)
    else:
        node.declare_parameter(name, value, desc, ignore_override=True)
    return value


def declare_config(node: Node, cls: type, runtime: Iterable[str] = ()) -> Any:
    """Declare a node's own configuration, a frozen dataclass of :func:`rule_field`
    fields (a field's ``ros_name`` metadata renames its parameter), and return it
    checked; ``cls.check(cfg)`` (if defined) adds the cross-field checks."""
    values = {}
    runtime = set(runtime)
    for f in fields(cls):
        name = f.metadata.get("ros_name", f.name)
        default = f.default if f.default is not MISSING else f.default_factory()
        values[f.name] = declare_field(node, name, f.metadata, default, name not in runtime)
    cfg = cls(**values)
    check = getattr(cfg, "check", None)
    if check is not None:
        check()
    return cfg


def declare_core_params(node: Node, defaults: SecaParams | None = None,
                        runtime: Iterable[str] = ()) -> SecaParams:
    """Declare every ``group.key`` core parameter and return them validated.

    Defaults are the shipped ``config/seca_params.yaml`` (or ``defaults``);
    values from ``--params-file`` and ``-p`` override them, each checked by its
    field's rule, then the whole set by :func:`seca_ros.params.params_from_dict`
    (the cross-field checks): the same validation and the same one-line
    :class:`~seca_ros.params.ParamError` as the offline core. ``runtime``: the
    keys the node may change while it runs (not read-only).
    """
    base = defaults or load_params()
    runtime = set(runtime)
    nested: dict[str, dict[str, Any]] = {}
    for group, cls in GROUPS.items():
        obj = getattr(base, group)
        nested[group] = {}
        for f in fields(cls):
            name = f"{group}.{f.name}"
            nested[group][f.name] = declare_field(node, name, f.metadata, getattr(obj, f.name),
                                                  name not in runtime, core=True)
    return params_from_dict(nested)


def check_unknown_overrides(node: Node) -> None:
    """A parameter override the node did not declare is an error (a misspelt
    ``-p scenarioo:=mu_high`` must not run the nominal scenario), except the keys of
    the core groups in the shared ``/**`` section, which every node is handed."""
    for name, param in getattr(node, "overrides", {}).items():
        if node.has_parameter(name):
            continue
        group, _, key = name.partition(".")
        if group in GROUPS and key in {f.name for f in fields(GROUPS[group])}:
            continue
        raise ParamError(f"{name}: unknown parameter (value {param.value!r})")


def ints_as_doubles(node: Node, params: list[Parameter]) -> list[Parameter]:
    """Pre-set callback: an integer for a floating-point parameter becomes a double
    (``ros2 param set ... observer.gamma0 30000`` stores 30000.0)."""
    out = []
    for p in params:
        if p.type_ == Parameter.Type.INTEGER and node.has_parameter(p.name) and (
                node.describe_parameter(p.name).type == Parameter.Type.DOUBLE.value):
            p = Parameter(p.name, Parameter.Type.DOUBLE, float(p.value))
        out.append(p)
    return out


class SecaNode(Node):
    """Base of the five nodes: namespace ``/seca``, the ``-p`` overrides parsed alone
    (see the module docstring), the node's own configuration ``Config`` declared
    once, an unknown key refused, run-time changes checked by the same rules.

    ``RUNTIME``: parameter names the node accepts while it runs; it applies them
    in :meth:`apply_runtime` (returning a reason refuses them). ``use_sim_time``
    is always settable, as rclpy's TimeSource handles it.
    """

    Config: type
    RUNTIME: frozenset[str] = frozenset()

    def __init_subclass__(cls, **kwargs: Any) -> None:
        """Mark an instance fully constructed once the subclass's ``__init__`` returned:
        rclpy 9 (Kilted) destroys at shutdown also a node whose ``__init__`` raised (a
        bad parameter), and :meth:`close` must not meet a half-built node. A node whose
        ``__init__`` raised must be destroyed while rclpy runs: left to the garbage
        collector, its publishers and services would go after rclpy's shutdown, during
        the interpreter's exit (the order rclpy's own ``destroy_node`` avoids, because it
        can hang). Under :func:`run_node` it travels on the exception
        (``half_built_node``): run_node tells the error first, then destroys it in its
        bounded teardown, so the one line is out even if Fast DDS hangs or crashes
        there. Built elsewhere (a test), it is destroyed at once."""
        super().__init_subclass__(**kwargs)
        init = cls.__dict__.get("__init__")
        if init is None:
            return

        @functools.wraps(init)
        def constructed_init(self: SecaNode, *args: Any, **kw: Any) -> None:
            outermost = type(self).__init__ is constructed_init
            try:
                init(self, *args, **kw)
            except BaseException as exc:
                if outermost:
                    self._half_built = True
                    if _BUILDING:                          # run_node destroys it
                        exc.half_built_node = self
                    else:
                        self.destroy_node()
                raise
            if outermost:                                  # the outermost __init__ is done
                self._constructed = True

        cls.__init__ = constructed_init

    def close(self) -> None:
        """Release what the node holds (a bag, a bus, ...); called once, by
        :meth:`release`, only on a fully constructed node. Override it."""

    def release(self) -> None:
        """Release what the node holds, once: :meth:`close` on a fully constructed
        node, nothing on a half-built one. :func:`teardown` calls it before the
        bounded DDS part; :meth:`destroy_node` calls it too."""
        if self.__dict__.pop("_constructed", False):
            self.close()

    def destroy_node(self) -> None:
        if self.__dict__.get("_destroyed"):
            return          # destroyed already (a half-built node); rclpy 9 asks again
        self._destroyed = True
        self.release()
        if self.__dict__.get("_half_built"):
            with contextlib.suppress(Exception):   # rclpy's own __init__ may have failed
                super().destroy_node()
            return
        super().destroy_node()

    def __init__(self, name: str, *, core: bool = False, **node_kwargs: Any) -> None:
        node_kwargs.setdefault("namespace", DEFAULT_NAMESPACE)
        cli = param_cli_args()
        if cli is not None and "cli_args" not in node_kwargs:
            node_kwargs["cli_args"] = cli
        node_kwargs.setdefault("automatically_declare_parameters_from_overrides", True)
        super().__init__(name, **node_kwargs)
        #: the overrides of the params file, ``-p`` and the constructor, by name
        self.overrides = take_overrides(self)
        self.cfg = declare_config(self, self.Config, self.RUNTIME)
        self.params: SecaParams | None = (
            declare_core_params(self, runtime=self.RUNTIME) if core else None)
        check_unknown_overrides(self)
        self.add_pre_set_parameters_callback(lambda ps: ints_as_doubles(self, ps))
        self.add_on_set_parameters_callback(self._on_set_parameters)

    def hardware_id(self) -> str:
        """The ``hardware_id`` parameter, or the namespace without its leading slash."""
        return self.cfg.hardware_id or self.get_namespace().strip("/") or "seca"

    def _on_set_parameters(self, params: list[Parameter]) -> Any:
        changes: dict[str, Any] = {}
        for p in params:
            if p.name == "use_sim_time":
                continue  # rclpy's TimeSource applies it (type checked by its descriptor)
            if p.name not in self.RUNTIME:
                return set_parameters_result(False, f"{p.name}: not changeable at run time")
            try:
                changes[p.name] = params_mod.coerce(p.name, self._meta(p.name), p.value,
                                                    core=self.params is not None)
            except ParamError as exc:
                return set_parameters_result(False, str(exc))
        if changes:
            reason = self.apply_runtime(changes)
            if reason:
                self.get_logger().warn(f"parameter change refused: {reason}")
                return set_parameters_result(False, reason)
        return set_parameters_result(True)

    def _meta(self, name: str) -> Any:
        group, _, key = name.partition(".")
        if group in GROUPS:
            return next(f.metadata for f in fields(GROUPS[group]) if f.name == key)
        return next(f.metadata for f in fields(self.Config)
                    if f.metadata.get("ros_name", f.name) == name)

    def apply_runtime(self, changes: dict[str, Any]) -> str | None:
        """Apply checked run-time changes ``name -> value``; a reason refuses them all."""
        return f"{', '.join(changes)}: not changeable at run time"


def hardware_id_field() -> Any:
    """The ``hardware_id`` parameter every node has (``/diagnostics``)."""
    return rule_field(params_mod.STRING, doc="hardware_id of this node's /diagnostics; "
                      "empty: the namespace without its slash (seca)", default="")


def diagnostics_period_field(default: float = 1.0) -> Any:
    """The period of ``/diagnostics`` [s]: 10 ms .. 1 h."""
    return rule_field(doc="period of /diagnostics", unit="s", lo=0.01, hi=3600.0,
                      default=default)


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


def point_raw(stamp_ns: int, x: float) -> bytes:
    """Serialized kiss-point ``PointStamped``: ``point.x`` [m of plate travel]."""
    return cdr.encode_point_stamped(stamp_ns, FRAME_CLUTCH, (float(x), 0.0, 0.0))


def wrench(stamp: Time, frame_id: str, torque_z: float, force_z: float = 0.0) -> WrenchStamped:
    """Truth/estimate message: ``torque.z`` [N·m], ``force.z`` normal force [N]."""
    msg = WrenchStamped()
    msg.header.stamp = stamp
    msg.header.frame_id = frame_id
    msg.wrench.torque.z = float(torque_z)
    msg.wrench.force.z = float(force_z)
    return msg


def read_joint_state(msg: JointState) -> tuple[float, float, float] | str:
    """``(θm, ωm, u)`` of joint ``seca_motor`` in a motor-state message, or the reason
    to reject it; other joints beside it are ignored, as offline."""
    names = list(msg.name)
    if JOINT_NAME not in names:
        return "wrong_joint_name"
    i = names.index(JOINT_NAME)
    if i >= len(msg.position) or i >= len(msg.velocity) or i >= len(msg.effort):
        return "bad_array_length"
    theta, omega, u = msg.position[i], msg.velocity[i], msg.effort[i]
    if not (math.isfinite(theta) and math.isfinite(omega) and math.isfinite(u)):
        return "non_finite"
    return theta, omega, u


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


_ONE_JOINT = (JOINT_NAME,)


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


# The task of each node's status, by node name: the status is named
# ``<node name>: <task>`` (status_name), as diagnostic_updater names it.
DIAG_TASKS = {
    "plant_sim": "plant",
    "observer": "estimators",
    "recorder": "recording",
    "replay": "playback",
    "can_bridge": "CAN motor frames",
    "live_view": "live view",
}


def status_name(node_name: str, task: str | None = None) -> str:
    """``"observer: estimators"``: the ``/diagnostics`` status name of a node."""
    return f"{node_name}: {task or DIAG_TASKS[node_name]}"


class NodeDiagnostics:
    """The one diagnostics builder: one ``DiagnosticStatus`` per node on
    ``/diagnostics`` every ``period_s`` (wall clock).

    ``name`` is ``<node name>: <task>`` as diagnostic_updater forms it, and
    ``hardware_id`` the node's ``hardware_id`` parameter (default: the namespace
    without its slash), so several rigs on one network stay apart. The node
    updates the counters from its callbacks (``note_input``, ``processed``,
    ``drop``, ``set_level``); ``values_hook`` adds node-specific key/values (a
    mapping or ``(key, value)`` pairs), ``level_hook`` may set the level just
    before publishing. Standard keys: ``input_rate_hz``, ``last_input_age_s``
    (``inf`` before the first input), ``samples_in``, ``samples_processed``,
    ``dropped``, ``dropped.<reason>``, ``timer_overruns``.
    """

    def __init__(self, node: Node, task: str, period_s: float = 1.0,
                 loop: LoopMonitor | None = None,
                 values_hook: Callable[[], Any] | None = None,
                 level_hook: Callable[[NodeDiagnostics], None] | None = None,
                 hardware_id: str | None = None) -> None:
        self._node = node
        self.name = status_name(node.get_name(), task)
        if hardware_id is None:
            hardware_id = (node.hardware_id() if isinstance(node, SecaNode)
                           else node.get_namespace().strip("/"))
        self.hardware_id = hardware_id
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
            extra = self.values_hook()
            values += list(extra.items() if isinstance(extra, Mapping) else extra)
        return self._array(values)

    def status(self) -> DiagnosticStatus:
        """The status as it would be published now (without moving the rate mark)."""
        mark = self._rate_mark
        try:
            return self.build().status[0]
        finally:
            self._rate_mark = mark

    def _array(self, values: list[tuple[str, Any]]) -> DiagnosticArray:
        status = DiagnosticStatus(level=bytes([self.level]), name=self.name,
                                  message=self.message, hardware_id=self.hardware_id)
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

    return SetParametersResult(successful=successful, reason=reason)

