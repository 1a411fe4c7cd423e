"""The one runtime of the nodes: ``main()`` is ``return run_node(MyNode, args, prog="name")``.

:func:`run_node` has the shape of ros2/examples' minimal nodes (init, construct,
spin, destroy, shutdown) with what a rig needs around it:

- configuration first: the ``--ros-args`` and the params files are read and every
  value checked (:func:`~seca_ros.nodes.parameters.load_settings`) before rclpy is
  initialised, so bad input is one line ``<prog>: error: ...`` and exit status 2 and
  never a half-built node; the node's own ``__init__`` opens its files and buses
  before it builds the rclpy node, for the same reason;
- one signal path: SIGINT/SIGTERM handled from the first line; while the node starts
  they abandon the start (:class:`StartInterrupted`), then they set a flag that the
  loop sees within :data:`SPIN_SLICE_S` (rclpy's own handler would raise
  ``KeyboardInterrupt`` inside whatever callback runs at that moment); exit status 0;
- one executor (:func:`make_executor`), spun in slices with a timeout;
- a teardown bounded against a Fast DDS hang (:func:`bounded`).

Bad input while running (a :class:`~seca_ros.errors.SecaError`, or rclpy refusing a
parameter value) is one line and exit status 2 too; any other exception is a bug:
its traceback, exit status 1. A node that finishes on its own sets ``self.done`` (an
``rclpy.task.Future``) and may set ``self.exit_code``; a node that drives its own work
(``replay``) has a ``step()`` method, called between executor slices: it returns the
seconds until it needs the CPU again, or None when it has finished.
"""

from __future__ import annotations

import contextlib
import faulthandler
import gc
import signal
import sys
from collections.abc import Iterator
from typing import Any

import rclpy
from rclpy.exceptions import ParameterException
from rclpy.executors import Executor, ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from rclpy.task import Future

try:
    from rclpy.experimental import EventsExecutor
except ImportError:         # an rclpy without it: the SingleThreadedExecutor
    EventsExecutor = None

from seca_ros.errors import SecaError, one_line
from seca_ros.nodes.parameters import NodeSettings, load_settings
from seca_ros.nodes.qos import DEFAULT_NAMESPACE

SPIN_SLICE_S = 0.1  # longest time a signal waits for the spin loop [s]
STEP_MARGIN_S = 0.002  # a stepping node gets the CPU back this long before it asked [s]

# The DDS part of a teardown (executor, endpoints, participant) takes 7-11 ms here (an
# observer, the machine loaded); one that has not finished after 500 times that is
# stuck in Fast DDS: a deadlock of its event thread against a discovery thread while
# other participants remove their endpoints (eProsima/Fast-DDS#6502, #6193; gdb saw it
# with 16 nodes failing at once in one domain). 5 s is as long as ros2 launch waits after
# its SIGINT before it sends SIGTERM, which a stuck process could not honour anyway.
TEARDOWN_TIMEOUT_S = 5.0


def make_executor(context: Any = None) -> Executor:
    """``rclpy.experimental.EventsExecutor`` where it works, else SingleThreaded.

    Why: at 1 kHz the EventsExecutor costs 5-8 % CPU against 26-30 % and
    lost nothing across processes where the SingleThreadedExecutor lost 11-19
    samples in 20 s (PLATFORM_NOTES.md; the SingleThreadedExecutor's ``spin`` costs
    about 250 µs a callback). Its ``spin()`` never fires timers on the Jazzy wheels
    and ``spin_until_future_complete`` without a timeout does not return, so
    :func:`run_node` always spins in slices with a timeout.
    """
    if EventsExecutor is None:
        return SingleThreadedExecutor(context=context)
    return EventsExecutor(context=context)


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


def teardown(executor: Executor | None, *nodes: Node | None) -> None:
    """Shut the executor down, release the nodes' own resources (``close``: a bag, a
    bus), destroy the nodes, shut rclpy down; each step tolerant of a context that is
    already gone. The DDS steps are :func:`bounded`; releasing is not (a bag's summary
    must be written, however long it takes)."""
    if executor is not None:
        with bounded():
            try:
                executor.shutdown()
            except RuntimeError:  # context already gone
                pass
    live = [node for node in nodes if node is not None]
    try:
        for node in live:
            close = getattr(node, "close", None)
            if close is not None:
                close()
    finally:  # a close that raised (a bug) still leaves the graph while rclpy runs
        with bounded():
            for node in live:
                node.destroy_node()
            # A node whose __init__ raised after rclpy's Node.__init__ is held only by
            # reference cycles now: collected here, while rclpy runs, rather than at
            # the interpreter's exit after the shutdown (an order that can hang).
            gc.collect()
            rclpy.try_shutdown()


class StartInterrupted(BaseException):
    """SIGINT or SIGTERM while a node starts: raised by the signal handler so that a
    start that waits (on DDS, on a slow file system) ends at once. A BaseException,
    like KeyboardInterrupt, so no ``except Exception`` on the way swallows it."""


class _Stop:
    """What the signal handler of one :func:`run_node` call tells its loop."""

    def __init__(self) -> None:
        self.signal: int | None = None
        self.starting = True

    def __call__(self, signum: int, _frame: Any) -> None:
        self.signal = signum
        if self.starting:     # nothing to finish yet: abandon whatever start is doing
            raise StartInterrupted(signum)


def run_node(node_class: type, args: list[str] | None = None, prog: str | None = None, *,
             namespace: str = DEFAULT_NAMESPACE) -> int:
    """``main()`` of every node: check the configuration, init, construct, spin, destroy,
    shutdown; returns the exit status (see the module docstring). Input files
    (``--params-file``, a state file) are checked with ``stat`` before they are opened
    (:mod:`seca_ros.inputs`), so a FIFO is one line, exit status 2, never a wait."""
    prog = prog or (sys.argv[0].rsplit("/", 1)[-1] if sys.argv else "node")
    argv = list(sys.argv if args is None else args)
    stop = _Stop()
    # First of all, before any file is opened or DDS is touched: from here on SIGINT and
    # SIGTERM end the node whatever it is doing.
    previous = {sig: signal.signal(sig, stop) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        try:
            settings = load_settings(node_class, argv, namespace=namespace)
        except SecaError as exc:
            print(f"{prog}: error: {one_line(exc)}", file=sys.stderr)
            return 2
        try:
            rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
        except RuntimeError as exc:
            # What read_ros_args does not know (a log level, an enclave, a remap rule's
            # syntax) rcl refuses here; rclpy raises it as a RuntimeError (its RCLError has
            # no public name), naming the argument: bad input, one line.
            print(f"{prog}: error: {one_line(exc)}", file=sys.stderr)
            return 2
        return _run(node_class, settings, prog, stop)
    except StartInterrupted:
        return 0                  # stopped before it ran: nothing half-done to report
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def _exit_code(node: Node | None) -> int:
    return int(getattr(node, "exit_code", 0) or 0)


def _run(node_class: type, settings: NodeSettings, prog: str, stop: _Stop) -> int:
    """The part of :func:`run_node` after ``rclpy.init``: construct, spin, tear down."""
    node: Node | None = None
    executor: Executor | None = None
    code = 0
    try:
        node = node_class(settings)
        executor = make_executor()
        executor.add_node(node)
        stop.starting = False  # running: a signal only sets the flag the loop sees
        # Setup garbage is now permanent: no full collection of it at run time
        # (a 17-23 ms pause longer than a small queue lasts at 1 kHz).
        gc.freeze()
        done = getattr(node, "done", None) or Future()
        step = getattr(node, "step", None)
        while stop.signal is None and rclpy.ok() and not done.done():
            if step is None:
                executor.spin_until_future_complete(done, timeout_sec=SPIN_SLICE_S)
                continue
            wait = step()
            if wait is None:
                break
            if wait > STEP_MARGIN_S:  # serve callbacks (services, timers) in the gap
                executor.spin_once(timeout_sec=min(wait - STEP_MARGIN_S, SPIN_SLICE_S))
        code = _exit_code(node)
    except (SecaError, ParameterException) as exc:
        print(f"{prog}: error: {one_line(exc)}", file=sys.stderr)
        code = 2
    except ExternalShutdownException:
        code = 0
    except StartInterrupted:
        code = 0                  # a signal while the node was being built
    finally:
        stop.starting = False     # a second signal during teardown only sets the flag
        teardown(executor, node)
    # closing may fail too (a recorder that cannot close its bag)
    return code or _exit_code(node)
