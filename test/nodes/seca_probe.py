"""An independent ROS process that watches a rig, for the node tests and benchmarks
(run as a script, never collected by pytest).

Subscribes (raw, EventsExecutor, the contract's QoS) to ``--topics``, keeping per
message the receive time (system clock, ns), the header stamp and the values;
optionally records ``/diagnostics``, publishes ``motor/voltage_cmd`` at 100 Hz
for ``--cmd-for`` seconds from the first motor-state sample on, or sets one
parameter of a node once some samples have arrived. Ends
after ``--count`` messages on every topic, ``--idle`` seconds without any, or
``--timeout``, and writes everything as JSON to ``--out``. Prints READY once
its subscriptions exist.
"""

from __future__ import annotations

import argparse
import gc
import json
import sys
import time

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import WrenchStamped
from rcl_interfaces.msg import Parameter as ParameterMsg
from rcl_interfaces.srv import SetParameters
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64

from seca_ros.io import cdr
from seca_ros.nodes.diagnostics import diagnostic_values, level_of
from seca_ros.nodes.messages import stamp_to_ns
from seca_ros.nodes.qos import (
    CLOCK_QOS,
    COMMAND_QOS,
    DIAGNOSTICS_QOS,
    STREAM_QOS,
    TOPIC_CLOCK,
    TOPIC_DIAGNOSTICS,
)


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--topics", default="/seca/motor/state")
    ap.add_argument("--count", type=int, default=0, help="stop after this many on every topic")
    ap.add_argument("--timeout", type=float, default=30.0)
    ap.add_argument("--idle", type=float, default=0.0, help="stop after this long without data")
    ap.add_argument("--out", required=True)
    ap.add_argument("--diag", action="store_true")
    ap.add_argument("--clock", action="store_true", help="count /clock messages, keep the last")
    ap.add_argument("--until-diag", default=None, help="stop once this status name was seen")
    ap.add_argument(
        "--ready-when-published",
        default="",
        help="TOPICS: print READY only once each has a publisher in the graph",
    )
    ap.add_argument("--cmd", type=float, default=None, help="voltage_cmd value [V]")
    ap.add_argument("--cmd-for", type=float, default=0.5, help="publish it this long [s]")
    ap.add_argument(
        "--set", default=None, help="NODE:NAME=VALUE, e.g. /seca/observer:observer.gamma0=-1"
    )
    ap.add_argument("--set-after", type=int, default=500, help="after this many first-topic msgs")
    args = ap.parse_args()

    rclpy.init()
    node = rclpy.create_node("seca_probe")
    topics = [t for t in args.topics.split(",") if t]
    data: dict[str, dict[str, list]] = {t: {"stamp": [], "recv": [], "v": []} for t in topics}
    diag: dict[str, dict] = {}
    out: dict = {"topics": data, "diag": diag, "set": None, "cmd_sent": 0}

    def on_joint(store):
        def cb(raw: bytes) -> None:
            now = time.time_ns()
            js = cdr.decode_joint_state(raw)
            store["recv"].append(now)
            store["stamp"].append(js.stamp_ns)
            # tuples, not lists: the collector untracks a tuple of numbers, so millions of
            # them (a 10-minute soak) do not make each full collection a long pause
            store["v"].append(
                (
                    js.position[0] if js.position else None,
                    js.velocity[0] if js.velocity else None,
                    js.effort[0] if js.effort else None,
                )
            )

        return cb

    def on_wrench(store):
        def cb(raw: bytes) -> None:
            now = time.time_ns()
            w = cdr.decode_wrench_stamped(raw)
            store["recv"].append(now)
            store["stamp"].append(w.stamp_ns)
            store["v"].append((w.torque[2], w.force[2]))

        return cb

    for t in topics:
        if t.endswith("motor/state"):
            node.create_subscription(JointState, t, on_joint(data[t]), STREAM_QOS, raw=True)
        else:
            node.create_subscription(WrenchStamped, t, on_wrench(data[t]), STREAM_QOS, raw=True)

    if args.until_diag:
        args.diag = True
    if args.diag:

        def on_diag(msg: DiagnosticArray) -> None:
            for st in msg.status:
                d = diag.setdefault(st.name, {"levels": [], "messages": [], "last": {}})
                d["levels"].append(level_of(st))
                d["messages"].append(st.message)
                d["last"] = diagnostic_values(st)
                d["hardware_id"] = st.hardware_id

        node.create_subscription(DiagnosticArray, TOPIC_DIAGNOSTICS, on_diag, DIAGNOSTICS_QOS)

    if args.clock:
        from rosgraph_msgs.msg import Clock

        out["clock"] = {"count": 0, "last_ns": None}

        def on_clock(msg: Clock) -> None:
            out["clock"]["count"] += 1
            out["clock"]["last_ns"] = stamp_to_ns(msg.clock)
        node.create_subscription(Clock, TOPIC_CLOCK, on_clock, CLOCK_QOS)

    cmd_pub = None
    if args.cmd is not None:
        cmd_pub = node.create_publisher(Float64, "/seca/motor/voltage_cmd", COMMAND_QOS)

    set_future = None
    set_client = None
    if args.set:
        target, assign = args.set.split(":", 1)
        pname, pvalue = assign.split("=", 1)
        set_client = node.create_client(SetParameters, f"{target}/set_parameters")
        value = Parameter(pname, value=float(pvalue)).to_parameter_msg()

    from rclpy.experimental import EventsExecutor
    from rclpy.task import Future

    executor = EventsExecutor()
    never = Future()
    executor.add_node(node)
    gc.freeze()
    t_start = time.monotonic()
    wait_for = [t for t in args.ready_when_published.split(",") if t]
    if wait_for:
        # publishers known from discovery: the subscriptions match them right after
        while time.monotonic() - t_start < args.timeout and not all(
            node.count_publishers(t) >= 1 for t in wait_for
        ):
            executor.spin_until_future_complete(never, timeout_sec=0.05)
        executor.spin_until_future_complete(never, timeout_sec=0.3)
    print("READY", flush=True)
    last_total, last_change = 0, time.monotonic()
    cmd_start = None
    first = data[topics[0]] if topics else None
    try:
        while time.monotonic() - t_start < args.timeout:
            # a 5 ms slice handles every event in it (spin_once: one event per call)
            executor.spin_until_future_complete(never, timeout_sec=0.005)
            now = time.monotonic()
            total = sum(len(d["stamp"]) for d in data.values())
            if total != last_total:
                last_total, last_change = total, now
            if cmd_pub is not None and first is not None and first["stamp"]:
                if cmd_start is None:  # command from the first motor-state sample on
                    cmd_start = now
                if now - cmd_start < args.cmd_for and now - out.get("_last_cmd", 0.0) >= 0.01:
                    cmd_pub.publish(Float64(data=args.cmd))
                    out["_last_cmd"] = now
                    out["cmd_last_ns"] = time.time_ns()
                    out.setdefault("cmd_times_ns", []).append(out["cmd_last_ns"])
                    out["cmd_sent"] += 1
            if (
                set_client is not None
                and set_future is None
                and first is not None
                and len(first["stamp"]) >= args.set_after
                and set_client.service_is_ready()
            ):
                req = SetParameters.Request()
                req.parameters = [ParameterMsg(name=value.name, value=value.value)]
                set_future = set_client.call_async(req)
                out["set_at_sample"] = len(first["stamp"])
            if set_future is not None and set_future.done() and out["set"] is None:
                res = set_future.result().results[0]
                out["set"] = {"successful": bool(res.successful), "reason": res.reason}
            if args.count and topics and all(len(d["stamp"]) >= args.count for d in data.values()):
                break
            if args.idle and total and now - last_change > args.idle:
                break
            if args.until_diag and args.until_diag in diag:
                break
    except KeyboardInterrupt:
        pass
    out.pop("_last_cmd", None)
    with open(args.out, "w") as f:
        json.dump(out, f)
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
