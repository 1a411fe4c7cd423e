"""The CAN half of the end-to-end chain test, run as one process (never collected by
pytest): the real ``plant_sim`` node emitting its motor-controller frames onto a
python-can ``virtual`` bus and the real ``can_bridge`` node receiving them from the
same channel, spun on one executor.

Why one process: python-can's ``virtual`` interface only connects Bus objects
inside one process. Everything else of the chain is real and across processes: the
plant publishes the direct path (``/seca/motor/state``), the bridge the CAN path
(``<bridge-ns>/motor/state``, default ``/seca_can``), and the observer and the
watching probe are separate processes on DDS.

Order: the bridge first; once its bus is open and its ``motor/state`` has
``--bridge-subscribers`` matched subscriptions (observer and probe) the plant is
built and waits, as in production, for its own subscribers. Plant parameters come
after ``--ros-args`` (the bridge gets its own as overrides, so the two parameter
sets cannot mix). At the end (the plant's ``at_end: exit``) the host waits until the
bridge has published every emitted sample and its readers acknowledged them, then
prints one line ``SUMMARY {json}`` with the decoder's counts, the bus status and
the bridge's diagnostic values, and exits 0 (3 if the bridge fell short). SIGINT or
SIGTERM end it early (exit 1); every wait is bounded.

Usage: ``can_chain_host.py --channel NAME [--bridge-ns /seca_can] [--reanchor-threshold S]
--ros-args -p ...`` (the plant's parameters after ``--ros-args``).
"""

from __future__ import annotations

import argparse
import gc
import json
import signal
import sys
import time

import rclpy
from rclpy.duration import Duration
from rclpy.exceptions import ParameterException
from rclpy.parameter import Parameter
from rclpy.signals import SignalHandlerOptions

from seca_ros.errors import SecaError, one_line
from seca_ros.nodes.can_bridge import CanBridgeNode
from seca_ros.nodes.diagnostics import diagnostic_values
from seca_ros.nodes.parameters import load_settings
from seca_ros.nodes.plant_sim import PlantSimNode
from seca_ros.nodes.runtime import SPIN_SLICE_S, make_executor, teardown


def main() -> int:
    argv = sys.argv[1:]
    ros_args = argv[argv.index("--ros-args"):] if "--ros-args" in argv else []
    own = argv[: len(argv) - len(ros_args)]
    ap = argparse.ArgumentParser()
    ap.add_argument("--channel", required=True, help="python-can virtual channel")
    ap.add_argument("--bridge-ns", default="/seca_can")
    ap.add_argument("--bridge-subscribers", type=int, default=2,
                    help="matched subscriptions of the bridge's motor/state before the plant")
    ap.add_argument("--reanchor-threshold", type=float, default=5e-3,
                    help="the bridge's reanchor_threshold [s] (production default 5 ms)")
    ap.add_argument("--match-timeout", type=float, default=15.0)
    ap.add_argument("--timeout", type=float, default=30.0, help="longest run of the plant [s]")
    ap.add_argument("--drain-timeout", type=float, default=5.0,
                    help="longest wait for the bridge's last samples and acks [s]")
    args = ap.parse_args(own)

    stop = {"signal": None}

    def on_signal(signum, _frame) -> None:
        stop["signal"] = signum

    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, on_signal)
    rclpy.init(args=["host", *ros_args], signal_handler_options=SignalHandlerOptions.NO)
    bridge = plant = executor = None
    code = 0
    try:
        # the -p of the command line are the plant's: the bridge takes only its own
        bridge = CanBridgeNode(load_settings(
            CanBridgeNode, namespace=args.bridge_ns, use_global_arguments=False,
            parameter_overrides=[
                Parameter("interface", value="virtual"),
                Parameter("channel", value=args.channel),
                Parameter("diagnostics_period", value=0.25),
                Parameter("reanchor_threshold", value=args.reanchor_threshold),
            ]))
        executor = make_executor()
        executor.add_node(bridge)

        def spin_until(pred, timeout_s: float) -> bool:
            deadline = time.monotonic() + timeout_s
            while not pred():
                if stop["signal"] is not None or time.monotonic() > deadline:
                    return False
                executor.spin_once(timeout_sec=0.02)
            return True

        if not spin_until(lambda: bridge.reader.bus is not None
                          and bridge.state_pub.get_subscription_count()
                          >= args.bridge_subscribers, args.match_timeout):
            print(f"can_chain_host: bridge not ready: bus "
                  f"{'open' if bridge.reader.bus else 'closed'}, "
                  f"{bridge.state_pub.get_subscription_count()}/{args.bridge_subscribers} "
                  f"subscribers", file=sys.stderr)
            return 1
        try:
            plant = PlantSimNode(load_settings(PlantSimNode, ["host", *ros_args]))
        except (SecaError, ParameterException) as exc:
            print(f"can_chain_host: plant_sim: {one_line(exc)}", file=sys.stderr)
            return 2
        executor.add_node(plant)
        gc.freeze()  # as run_node: no full collection of the setup garbage at 1 kHz
        deadline = time.monotonic() + args.timeout
        while not plant.done.done():
            if stop["signal"] is not None or time.monotonic() > deadline:
                print(f"can_chain_host: plant not done ({plant.rig.k} samples)", file=sys.stderr)
                return 1
            executor.spin_until_future_complete(plant.done, timeout_sec=SPIN_SLICE_S)

        def published() -> int:
            with bridge.reader.lock:
                return bridge.decoder.counts["samples"]

        drained = spin_until(lambda: published() >= plant.rig.k, args.drain_timeout)
        acked = bridge.state_pub.wait_for_all_acked(Duration(seconds=args.drain_timeout))
        with bridge.reader.lock:
            counts = dict(bridge.decoder.counts)
            pending = bridge.decoder.pending_frames
        bus = bridge.reader.status()
        summary = {
            "samples_emitted": plant.rig.k,
            "can_frames_sent": plant.can.frames_sent if plant.can is not None else 0,
            "decoder": counts,
            "pending_frames": pending,
            "drained": drained,
            "acked": bool(acked),
            "bus": {"connected": bus.connected, "state": bus.state, "errors": bus.bus_errors,
                    "error_frames": bus.error_frames, "reconnects": bus.reconnects,
                    "last_error": bus.last_error},
            "bridge_diag": diagnostic_values(bridge.diagnostic_status()),
        }
        print("SUMMARY " + json.dumps(summary), flush=True)
        code = 0 if drained else 3
    finally:
        teardown(executor, plant, bridge)
    return code


if __name__ == "__main__":
    sys.exit(main())
