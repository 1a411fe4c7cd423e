"""``live_view``: the rig's topics in Foxglove while it runs, without ROS's C++ bridge.

A Foxglove WebSocket server (``foxglove-sdk``, subprotocol ``foxglove.sdk.v1``)
that relays ROS topics as they arrive. Each topic is one channel: ``topic`` =
the ROS name, ``encoding`` = ``cdr``, ``schemaName`` = the ROS type
(``geometry_msgs/msg/WrenchStamped``), ``schemaEncoding`` = ``ros2msg``,
``schema`` = the full definition with its dependencies, the very text the bag
writer puts in an MCAP schema (:func:`seca_ros.io.msgdefs.full_definition`), so
the layout of ``config/`` works live as on a bag. Payloads are the CDR bytes of
a raw subscription (``raw=True``), unchanged, in the order received; log time =
receive time (the ROS clock with ``use_sim_time``, whose time is then also
broadcast as the server's time: ``/clock`` is no channel).

Cost. A ROS subscription exists only while some client subscribes to its
channel (created on the first client subscription, destroyed on the last
unsubscribe), so an idle live view relays nothing. Channels follow the graph
(polled every ``discovery_period_s``): a configured topic is advertised once it
has a publisher, and unadvertised when its last publisher is gone.

Threads: why this is safe. foxglove-sdk calls the listener (subscribe,
unsubscribe, parameters) on its own threads. Those callbacks call neither rclpy
nor foxglove-sdk: they only append a job to a ``collections.deque``
(``append``/``popleft`` are atomic, documented thread-safe) and, for parameters,
wait on a ``concurrent.futures.Future`` (made for a result crossing threads; the
wait releases the GIL). A steady timer of the executor (every
:data:`JOB_PERIOD_S`; the EventsExecutor supports no guard condition to wake it
sooner) runs the jobs, so every ROS subscription, service call and graph query
and every call into foxglove-sdk of ours (channels, ``log``, ``close``, status,
time) happens on the executor's one thread: nothing of ours is shared between
threads but the deque and the futures. Calling into the server from inside its
own callback is what foxglove-sdk warns may deadlock; this never does.

Parameters. With ``parameter_node`` (default ``observer``, relative names follow
``__ns``) the server has the parameters capability: Foxglove shows that node's
parameters that are settable at run time (not ``read_only`` in their
descriptor; ``use_sim_time`` left out), named ``<node's full name>.<parameter>``
as foxglove_bridge names them, e.g. ``/seca/observer.observer.gamma0``. A set
goes to the node's ``set_parameters_atomically`` service, with the value's own
type as ``ros2 param set`` sends it (so the node's own rules decide: an integer
for a double is stored as a double, a string is refused); all of one request
are applied or none, a refusal is a status message to the clients with the
node's reason, and the values read back afterwards are what the client shows.
"""

from __future__ import annotations

import collections
import concurrent.futures
import time
from dataclasses import dataclass
from typing import Any

import foxglove
from foxglove.websocket import Capability, ChannelView, Client, StatusLevel
from rcl_interfaces.msg import Parameter as RosParameter
from rcl_interfaces.msg import ParameterEvent
from rcl_interfaces.msg import ParameterType as RosType
from rcl_interfaces.msg import ParameterValue as RosValue
from rcl_interfaces.srv import (
    DescribeParameters,
    GetParameters,
    ListParameters,
    SetParametersAtomically,
)
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.qos import (
    DurabilityPolicy,
    HistoryPolicy,
    QoSProfile,
    ReliabilityPolicy,
    qos_profile_parameter_events,
)

from seca_ros import topics as T
from seca_ros.errors import ParamError
from seca_ros.io import msgdefs
from seca_ros.nodes.base import SecaNode, steady_clock
from seca_ros.nodes.diagnostics import DIAG_TASKS, NodeDiagnostics
from seca_ros.nodes.parameters import NodeSettings, diagnostics_period_field, hardware_id_field
from seca_ros.nodes.qos import relative
from seca_ros.nodes.recorder import message_class
from seca_ros.nodes.runtime import run_node
from seca_ros.params import BOOL, INTEGER, STRING, STRINGS, rule_field

# Relative names of every contract topic (INTERFACES.md, seca_ros/topics.py) but /clock.
DEFAULT_TOPICS = [relative(t) for t in T.CONTRACT_TYPES if t != T.CLOCK]
JOB_PERIOD_S = 0.02  # [s] longest wait of a client's request for the executor thread
# the parameter node's services (rcl_interfaces), as `ros2 param` calls them
PARAMETER_SERVICES = {
    "list": (ListParameters, "list_parameters"),
    "describe": (DescribeParameters, "describe_parameters"),
    "get": (GetParameters, "get_parameters"),
    "set": (SetParametersAtomically, "set_parameters_atomically"),  # all or none
}
PARAMETER_EVENTS = "/parameter_events"  # rclpy's: every node's parameter changes
SCHEMA_ENCODING = "ros2msg"
MESSAGE_ENCODING = "cdr"


@dataclass(frozen=True)
class LiveViewConfig:
    """The live view's own parameters."""

    host: str = rule_field(STRING, default="127.0.0.1",
                           doc="address to listen on (127.0.0.1: only this machine)")
    port: int = rule_field(INTEGER, lo=0, hi=65535, default=8765,
                           doc="TCP port of the WebSocket server; 0: any free port (logged)")
    topics: list = rule_field(STRINGS, default=list(DEFAULT_TOPICS),
                              doc="topics offered to clients (relative names follow __ns)")
    parameter_node: str = rule_field(STRING, default="observer",
                                     doc="node whose run-time parameters clients may set "
                                         "(relative names follow __ns); empty: none")
    reliable: bool = rule_field(BOOL, default=True,
                                doc="subscribe the per-sample streams reliable (every message "
                                    "relayed); false: best effort, cheaper for the "
                                    "publishers, but a lagging relay then loses most "
                                    "messages (docs/live_view.md)")
    queue_depth: int = rule_field(INTEGER, unit="messages", lo=1, hi=1_000_000, default=10000,
                                  doc="keep-last depth of each ROS subscription")
    client_backlog: int = rule_field(INTEGER, unit="messages", lo=16, hi=10_000_000,
                                     default=50_000,
                                     doc="messages buffered per client before the oldest "
                                         "is dropped")
    discovery_period_s: float = rule_field(unit="s", lo=0.01, hi=3600.0, default=0.5,
                                           doc="graph polling period for topics that come "
                                               "and go")
    parameter_timeout_s: float = rule_field(unit="s", lo=0.01, hi=60.0, default=2.0,
                                            doc="longest wait for the parameter node's "
                                                "services")
    diagnostics_period_s: float = diagnostics_period_field()
    hardware_id: str = hardware_id_field()

    def check(self) -> None:
        if not self.host:
            raise ParamError("host: empty; 127.0.0.1 (this machine only) or an address")


def to_foxglove(name: str, value: RosValue) -> foxglove.Parameter | None:
    """A ROS parameter value as a Foxglove parameter (scalars and their arrays)."""
    t = value.type
    if t == RosType.PARAMETER_DOUBLE:
        return foxglove.Parameter(name, value=float(value.double_value),
                                  type=foxglove.ParameterType.Float64)
    if t == RosType.PARAMETER_INTEGER:
        return foxglove.Parameter(name, value=int(value.integer_value))
    if t == RosType.PARAMETER_BOOL:
        return foxglove.Parameter(name, value=bool(value.bool_value))
    if t == RosType.PARAMETER_STRING:
        return foxglove.Parameter(name, value=str(value.string_value))
    if t == RosType.PARAMETER_DOUBLE_ARRAY:
        return foxglove.Parameter(name, value=[float(v) for v in value.double_array_value],
                                  type=foxglove.ParameterType.Float64Array)
    if t == RosType.PARAMETER_INTEGER_ARRAY:
        return foxglove.Parameter(name, value=[int(v) for v in value.integer_array_value])
    if t == RosType.PARAMETER_STRING_ARRAY:
        return foxglove.Parameter(name, value=list(value.string_array_value))
    return None


def _number(v: Any) -> bool:
    return isinstance(v, (int, float)) and not isinstance(v, bool)


def to_ros(value: Any, like: int = RosType.PARAMETER_NOT_SET) -> RosValue | None:
    """A Foxglove value as the ROS value to send, for a parameter whose current type is
    ``like``. Its own type, as ``ros2 param set`` sends it, except numbers for a
    double or a double array: JSON has no float type (Foxglove sends ``1.0`` as ``1``),
    so these go as doubles, and a list that mixes integers and floats is a double array."""
    if isinstance(value, bool):
        return RosValue(type=RosType.PARAMETER_BOOL, bool_value=value)
    if isinstance(value, int) and like != RosType.PARAMETER_DOUBLE:
        return RosValue(type=RosType.PARAMETER_INTEGER, integer_value=value)
    if _number(value):
        return RosValue(type=RosType.PARAMETER_DOUBLE, double_value=float(value))
    if isinstance(value, str):
        return RosValue(type=RosType.PARAMETER_STRING, string_value=value)
    if not isinstance(value, list):
        return None
    if value and all(isinstance(v, int) and not isinstance(v, bool) for v in value) \
            and like != RosType.PARAMETER_DOUBLE_ARRAY:
        return RosValue(type=RosType.PARAMETER_INTEGER_ARRAY, integer_array_value=value)
    if value and all(_number(v) for v in value):
        return RosValue(type=RosType.PARAMETER_DOUBLE_ARRAY,
                        double_array_value=[float(v) for v in value])
    if all(isinstance(v, str) for v in value):
        return RosValue(type=RosType.PARAMETER_STRING_ARRAY, string_array_value=value)
    return None


class Listener(foxglove.websocket.ServerListener):
    """foxglove-sdk's callbacks, on its threads: only queue a job for the executor
    thread (and wait for its answer where the protocol wants one back)."""

    def __init__(self, node: LiveViewNode) -> None:
        self.node = node

    def on_subscribe(self, client: Client, channel: ChannelView) -> None:
        self.node.jobs.append(("subscribe", channel.id))

    def on_unsubscribe(self, client: Client, channel: ChannelView) -> None:
        self.node.jobs.append(("unsubscribe", channel.id))

    def on_get_parameters(self, client: Client, param_names: list[str],
                          request_id: str | None = None) -> list[foxglove.Parameter]:
        return self.node.wait_for(("get", list(param_names)))

    def on_set_parameters(self, client: Client, parameters: list[foxglove.Parameter],
                          request_id: str | None = None) -> list[foxglove.Parameter]:
        wanted = [(p.name, p.get_value()) for p in parameters]
        return self.node.wait_for(("set", wanted))

    def on_parameters_subscribe(self, param_names: list[str]) -> None:
        self.node.jobs.append(("watch_parameters", list(param_names)))

    def on_parameters_unsubscribe(self, param_names: list[str]) -> None:
        self.node.jobs.append(("unwatch_parameters", list(param_names)))


class LiveViewNode(SecaNode):
    """Topics relayed to a Foxglove WebSocket server while a client watches them."""

    NAME = "live_view"
    Config = LiveViewConfig

    def __init__(self, settings: NodeSettings, **node_kwargs: Any) -> None:
        super().__init__(settings, **node_kwargs)
        p = self.cfg
        self.jobs: collections.deque[tuple[Any, ...]] = collections.deque()
        self._use_sim_time = bool(self.get_parameter("use_sim_time").value)
        # /clock is the server's time, never a channel (INTERFACES.md), even if listed
        self._wanted = {self.resolve_topic_name(t) for t in p.topics} - {T.CLOCK}
        self._channels: dict[str, foxglove.Channel] = {}   # topic -> channel
        self._types: dict[str, str] = {}                   # topic -> ROS type
        self._topic_of: dict[int, str] = {}                # channel id -> topic
        self._watchers: collections.Counter[int] = collections.Counter()  # channel id
        self._subs: dict[str, Any] = {}                    # topic -> ROS subscription
        self._matched: dict[str, int] = {}                 # topic -> publishers matched
        self.relayed: collections.Counter[str] = collections.Counter()
        self.refusals = 0
        self._param_node = (self.resolve_topic_name(p.parameter_node)
                            if p.parameter_node else "")
        self._param_clients: dict[str, Any] = {}
        self._param_watched: set[str] = set()  # Foxglove names some client subscribes to
        self._param_events: Any = None         # /parameter_events while any are watched
        if self._param_node:
            self._param_clients = {
                name: self.create_client(srv, f"{self._param_node}/{service}")
                for name, (srv, service) in PARAMETER_SERVICES.items()}
        capabilities = [Capability.Parameters] if self._param_node else []
        if self._use_sim_time:
            capabilities.append(Capability.Time)
        self.context_fg = foxglove.Context()
        try:
            self.server = foxglove.start_server(
                name=f"seca live_view {self.get_namespace()}", host=p.host, port=p.port,
                capabilities=capabilities, server_listener=Listener(self),
                context=self.context_fg, message_backlog_size=p.client_backlog)
        except RuntimeError as exc:  # foxglove-sdk's FoxgloveError: address in use, bad host
            raise ParamError(f"port: cannot listen on {p.host}:{p.port}: {exc}") from None
        self.diagnostics = NodeDiagnostics(
            self, DIAG_TASKS["live_view"], p.diagnostics_period_s,
            values_hook=self._diag_values)
        self.create_timer(JOB_PERIOD_S, self._run_jobs, clock=steady_clock())
        self.create_timer(p.discovery_period_s, self._discover, clock=steady_clock())
        if self._use_sim_time:
            self.create_timer(0.05, self._broadcast_time, clock=steady_clock())
        self._last_time = 0
        self._discover()
        self.get_logger().info(
            f"Foxglove WebSocket server on ws://{p.host}:{self.server.port} "
            f"({len(self._wanted)} topics offered)")

    # -- channels follow the graph
    def _discover(self) -> None:
        present: dict[str, str] = {}
        for topic, types in self.get_topic_names_and_types():
            if topic in self._wanted and types and self.count_publishers(topic) > 0:
                present[topic] = types[0]
        for topic in list(self._channels):
            if present.get(topic) != self._types[topic]:
                self._unadvertise(topic)
        for topic, msgtype in present.items():
            if topic not in self._channels:
                self._advertise(topic, msgtype)

    def _advertise(self, topic: str, msgtype: str) -> None:
        try:
            schema = msgdefs.full_definition(msgtype)
        except msgdefs.MessageDefinitionError as exc:
            self.get_logger().warning(f"{topic}: {exc}; not offered")
            self._wanted.discard(topic)
            return
        channel = foxglove.Channel(
            topic, message_encoding=MESSAGE_ENCODING, context=self.context_fg,
            schema=foxglove.Schema(name=msgdefs.normalize_type(msgtype),
                                   encoding=SCHEMA_ENCODING, data=schema.encode()))
        self._channels[topic] = channel
        self._types[topic] = msgtype
        self._topic_of[channel.id()] = topic

    def _unadvertise(self, topic: str) -> None:
        channel = self._channels.pop(topic)
        self._types.pop(topic)
        self._topic_of.pop(channel.id(), None)
        self._watchers.pop(channel.id(), None)
        self._unsubscribe(topic)
        channel.close()

    # -- ROS subscriptions only while watched
    def _subscribe(self, topic: str) -> None:
        infos = self.get_publishers_info_by_topic(topic)
        qos = [i.qos_profile for i in infos]
        # transient local when every publisher offers it (as rosbag2's
        # adapt_request_to_offers): a latched kiss point then reaches a late client,
        # reliably. The streams reliable (the contract: every message relayed), best
        # effort with `reliable:=false` or where every publisher offers only that.
        durable = bool(qos) and all(
            q.durability == DurabilityPolicy.TRANSIENT_LOCAL for q in qos)
        best_effort = not durable and (not self.cfg.reliable or (bool(qos) and all(
            q.reliability == ReliabilityPolicy.BEST_EFFORT for q in qos)))
        profile = QoSProfile(
            reliability=ReliabilityPolicy.BEST_EFFORT if best_effort
            else ReliabilityPolicy.RELIABLE,
            history=HistoryPolicy.KEEP_LAST, depth=self.cfg.queue_depth,
            durability=DurabilityPolicy.TRANSIENT_LOCAL if durable
            else DurabilityPolicy.VOLATILE)
        self._matched[topic] = 0

        def matched(info: Any) -> None:   # rmw_matched_status_t, on the executor's thread
            self._matched[topic] = info.current_count

        self._subs[topic] = self.create_subscription(
            message_class(self._types[topic]), topic, self._relay(topic), profile, raw=True,
            event_callbacks=SubscriptionEventCallbacks(matched=matched))

    def _unsubscribe(self, topic: str) -> None:
        self._matched.pop(topic, None)
        sub = self._subs.pop(topic, None)
        if sub is not None:
            self.destroy_subscription(sub)

    def _relay(self, topic: str):
        log = self._channels[topic].log
        relayed = self.relayed
        diag = self.diagnostics
        clock = self.get_clock()
        now_ns = (lambda: clock.now().nanoseconds) if self._use_sim_time else time.time_ns

        def on_message(data: bytes) -> None:
            log(data, log_time=now_ns())
            relayed[topic] += 1
            diag.note_input()

        return on_message

    # -- jobs from foxglove-sdk's threads, run here on the executor's
    def _run_jobs(self) -> None:
        while self.jobs:
            job = self.jobs.popleft()
            kind = job[0]
            if kind == "subscribe":
                topic = self._topic_of.get(job[1])
                if topic is not None:
                    self._watchers[job[1]] += 1
                    if topic not in self._subs:
                        self._subscribe(topic)
            elif kind == "unsubscribe":
                topic = self._topic_of.get(job[1])
                if topic is not None and self._watchers[job[1]] > 0:
                    self._watchers[job[1]] -= 1
                    if self._watchers[job[1]] == 0:
                        self._unsubscribe(topic)
            elif kind == "get":
                self._get_parameters(job[1], job[2])
            elif kind == "set":
                self._set_parameters(job[1], job[2])
            elif kind == "status":
                self.server.publish_status(job[1], StatusLevel.Warning)
            elif kind == "watch_parameters":
                self._watch_parameters(set(job[1]), True)
            elif kind == "unwatch_parameters":
                self._watch_parameters(set(job[1]), False)

    def wait_for(self, request: tuple[str, Any]) -> list[foxglove.Parameter]:
        """Run a parameter request on the executor thread and wait for its answer
        (called on foxglove-sdk's thread; the wait releases the GIL)."""
        if not self._param_node:
            return []
        answer: concurrent.futures.Future = concurrent.futures.Future()
        self.jobs.append((request[0], request[1], answer))
        try:
            return answer.result(timeout=self.cfg.parameter_timeout_s * 3 + JOB_PERIOD_S)
        except concurrent.futures.TimeoutError:
            self.jobs.append(("status", f"{self._param_node}: no answer from its parameter "
                                        f"services"))
            return []

    def _call(self, name: str, request: Any, then: Any, answer: concurrent.futures.Future
              ) -> None:
        """Call the parameter node's service ``name``; ``then(response)`` on success."""
        client = self._param_clients[name]
        if not client.service_is_ready():
            answer.set_result([])
            self.server.publish_status(f"{self._param_node}: its parameter services are not "
                                       f"up", StatusLevel.Warning)
            return
        future = client.call_async(request)
        timer = self.create_timer(self.cfg.parameter_timeout_s, lambda: future.cancel(),
                                  clock=steady_clock())

        def done(f: Any) -> None:
            self.destroy_timer(timer)
            if f.cancelled() or f.exception() is not None or f.result() is None:
                if not answer.done():
                    answer.set_result([])
                return
            then(f.result())

        future.add_done_callback(done)

    def _get_parameters(self, names: list[str], answer: concurrent.futures.Future) -> None:
        prefix = self._param_node + "."
        wanted = [n.removeprefix(prefix) for n in names if n.startswith(prefix)]
        if names and not wanted:
            answer.set_result([])
            return

        def listed(resp: Any) -> None:
            ros_names = wanted or [n for n in resp.result.names if n != "use_sim_time"]
            self._call("describe", DescribeParameters.Request(names=ros_names),
                       lambda d: described(ros_names, d), answer)

        def described(ros_names: list[str], resp: Any) -> None:
            settable = [n for n, d in zip(ros_names, resp.descriptors, strict=False)
                        if not d.read_only and n != "use_sim_time"]
            self._call("get", GetParameters.Request(names=settable),
                       lambda g: got(settable, g), answer)

        def got(settable: list[str], resp: Any) -> None:
            out = [to_foxglove(prefix + n, v) for n, v in zip(settable, resp.values,
                                                              strict=False)]
            answer.set_result([p for p in out if p is not None])

        self._call("list", ListParameters.Request(), listed, answer)

    def _set_parameters(self, wanted: list[tuple[str, Any]],
                        answer: concurrent.futures.Future) -> None:
        prefix = self._param_node + "."
        names = [n for n, _ in wanted]
        foreign = [n for n in names if not n.startswith(prefix)]
        if foreign:
            self._refused(f"{', '.join(foreign)}: not a parameter of {self._param_node}")
            self._get_parameters(names, answer)
            return
        ros_names = [n.removeprefix(prefix) for n in names]

        def typed(resp: Any) -> None:  # the current values: their types convert numbers
            if len(resp.values) != len(wanted):
                answer.set_result([])
                return
            ros: list[RosParameter] = []
            for (name, value), current in zip(wanted, resp.values, strict=True):
                ros_value = to_ros(value, current.type)
                if ros_value is None:
                    self._refused(f"{name}: cannot set {value!r} (an unsupported type)")
                    self._get_parameters(names, answer)
                    return
                ros.append(RosParameter(name=name.removeprefix(prefix), value=ros_value))
            self._call("set", SetParametersAtomically.Request(parameters=ros),
                       lambda r: applied(ros, r), answer)

        def applied(ros: list[RosParameter], resp: Any) -> None:
            if not resp.result.successful:
                self._refused(f"{self._param_node}: {', '.join(p.name for p in ros)} "
                              f"refused: {resp.result.reason}")
            self._get_parameters(names, answer)

        self._call("get", GetParameters.Request(names=ros_names), typed, answer)

    def _watch_parameters(self, names: set[str], watched: bool) -> None:
        """Follow the parameter node's ``/parameter_events`` while a client subscribes to
        some of its parameters, so that a change from elsewhere (``ros2 param set``)
        reaches Foxglove too (the server itself forwards those set by a client)."""
        prefix = self._param_node + "."
        names = {n for n in names if self._param_node and n.startswith(prefix)}
        if watched:
            self._param_watched |= names
        else:
            self._param_watched -= names
        if self._param_watched and self._param_events is None:
            self._param_events = self.create_subscription(
                ParameterEvent, PARAMETER_EVENTS, self._on_parameter_event,
                qos_profile_parameter_events)
        elif not self._param_watched and self._param_events is not None:
            self.destroy_subscription(self._param_events)
            self._param_events = None

    def _on_parameter_event(self, event: ParameterEvent) -> None:
        if event.node != self._param_node:
            return
        prefix = self._param_node + "."
        values = [to_foxglove(prefix + p.name, p.value)
                  for p in (*event.new_parameters, *event.changed_parameters)
                  if prefix + p.name in self._param_watched]
        values = [v for v in values if v is not None]
        if values:
            self.server.publish_parameter_values(values)

    def _refused(self, reason: str) -> None:
        self.get_logger().warning(f"parameter change refused: {reason}")
        self.refusals += 1
        self.server.publish_status(reason, StatusLevel.Error)

    def _broadcast_time(self) -> None:
        now = self.get_clock().now().nanoseconds
        if now > self._last_time:
            self._last_time = now
            self.server.broadcast_time(now)

    def _diag_values(self) -> list[tuple[str, Any]]:
        values: list[tuple[str, Any]] = [
            ("port", self.server.port),
            ("channels", len(self._channels)),
            ("channels_watched", len(self._subs)),
            # publishers in the graph that a watched topic's subscription has not matched
            # yet: 0 = every message published from now on reaches the relay
            ("publishers_unmatched", sum(max(0, self.count_publishers(t) - self._matched[t])
                                         for t in self._subs)),
            ("messages_relayed", sum(self.relayed.values())),
            ("parameter_refusals", self.refusals),
        ]
        values += [(f"{t}.messages", n) for t, n in sorted(self.relayed.items())]
        return values

    def close(self) -> None:
        """Stop the server (clients see the connection close) before leaving the graph."""
        for channel in self._channels.values():
            channel.close()
        self._channels.clear()
        self.server.stop()


def main(args: list[str] | None = None) -> int:
    """Entry point of the ``live_view`` console script (init, construct, spin, destroy,
    shutdown: :func:`seca_ros.nodes.runtime.run_node`)."""
    return run_node(LiveViewNode, args, prog="live_view")


if __name__ == "__main__":
    raise SystemExit(main())
