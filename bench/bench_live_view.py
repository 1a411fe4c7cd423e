"""The cost of the live view: a Foxglove client watching every topic of a 1 kHz rig.

Processes on localhost DDS: ``plant_sim`` (the ``cycles`` scenario, 26.6 s at
1 kHz, wall clock) and ``observer``: 9 per-sample topics (motor state, 2 truth,
6 estimates) = 9,000 messages/s; a feeder (this script, ``--feed``) adds
``--extra-rate`` WrenchStamped/s on ``/seca/reference/clutch`` stamped with their
publish time (default 3,000: 12,000 messages/s in total, the contract's bound);
an independent probe (``test/nodes/seca_probe.py``) on ``rise/load_torque`` for
the observer's own latency (stamp -> estimate) and loss. Each repetition runs the
rig without the live view, then once per ``--config`` (live view parameter overrides,
``nice=N``; default: reliable and best effort) with ``live_view`` plus one WebSocket
client (this script, ``--client``, a separate process) subscribed to every channel it
advertises (``--watch``: only to these topics and the feeder's, as a Foxglove layout
that shows a few plots). The live view runs at the niceness the launch files and ``seca demo
--live`` give it (0; ``--nice``), and so does the client, which stands in for Foxglove.
The control, ``--config burn=PCT``: no live view, a process that keeps PCT % of one core
busy in 2 ms bursts, to tell what any load of the relay's size does to the observer.

Figures, over a 10 s window of the run (``--window``, by receive time):
- relayed / published: per stream topic, messages received by the client against
  the sequence it spans (1 ms stamps; the feeder's running index): missing %;
- latency publish -> client (the feeder's topic: stamp = publish time) p50/p99,
  and live view -> client (log time -> receive) over every message;
- CPU of the relay (live_view's user+system time over the window, /proc) and per
  message relayed; CPU of the client and of the rig (plant + observer), with the load;
- the observer's p99 (probe) and loss (whole run), without and with, and the ratio;
- seconds from SIGINT to the live view's exit with the client still streaming.
Targets: <= 0.5 % missing, p99 <= 5 ms, observer p99 ratio <= 1.10 and no extra
loss, exit <= 2 s.

    .venv/bin/python bench/bench_live_view.py [--reps 2] [--extra-rate 3000] \
        [--config reliable:=true --config reliable:=true,nice=0 ...] [--watch T1,T2]

Medians over the repetitions; every process is bounded in time.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import signal
import statistics
import struct
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from seca_ros import topics as T
from seca_ros.procs import cpu_seconds
from seca_ros.procs import stop_process as stop

REPO = Path(__file__).resolve().parent.parent
PROBE = REPO / "test" / "nodes" / "seca_probe.py"
PARAMS = REPO / "config" / "seca_params.yaml"
SCENARIO = "cycles"
SCENARIO_S = 26.6
EXTRA_TOPIC = T.REFERENCE_CLUTCH
STREAMS = (T.MOTOR_STATE, *T.TRUTH_TOPICS, *T.ESTIMATE_TOPICS, *T.FUSED_TOPICS)
# the live view's subscriptions compared: as DDS delivers to a reliable reader, and best effort
DEFAULT_CONFIGS = ["reliable:=true", "reliable:=false"]
WINDOW_START_S = 6.0   # [s] after the plant's first sample: every subscription settled
SUBSCRIBE_DELAY_S = 0.1  # [s] after an advertisement (see client())


def ros_env() -> dict[str, str]:
    env = dict(os.environ)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env.setdefault("ROS_DOMAIN_ID", str(151 + os.getpid() % 80))
    env["PYTHONUNBUFFERED"] = "1"
    return env


def node_cmd(module: str, *args: str) -> list[str]:
    return [sys.executable, "-m", f"seca_ros.nodes.{module}", "--ros-args",
            "--params-file", str(PARAMS), *args]


# --- helper processes --------------------------------------------------------------

def feed(rate: float, seconds: float) -> int:
    """``rate`` WrenchStamped/s on EXTRA_TOPIC: stamp = publish time, torque.z = index."""
    import gc

    import rclpy
    from geometry_msgs.msg import WrenchStamped

    from seca_ros.io.cdr import encode_wrench_stamped
    from seca_ros.nodes.qos import STREAM_QOS

    rclpy.init()
    node = rclpy.create_node("bench_feeder")
    pub = node.create_publisher(WrenchStamped, EXTRA_TOPIC, STREAM_QOS)
    gc.freeze()
    t0 = time.monotonic()
    k = 0
    while (now := time.monotonic() - t0) < seconds:
        due = int(now * rate) + 1
        while k < due:
            pub.publish(encode_wrench_stamped(time.time_ns(), "seca_clutch",
                                              (0.0, 0.0, 0.0), (0.0, 0.0, float(k))))
            k += 1
        time.sleep(0.0005)
    print(json.dumps({"sent": k}), flush=True)
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


def burn(pct: float, seconds: float) -> int:
    """Keep ``pct`` % of one core busy for ``seconds``: busy, then asleep, in 2 ms periods
    (as the relay's work comes, in bursts at the rig's rate)."""
    period = 0.002
    end = time.monotonic() + seconds
    try:
        while (t := time.monotonic()) < end:
            busy_until = t + period * pct / 100.0
            while time.monotonic() < busy_until:
                pass
            time.sleep(max(0.0, t + period - time.monotonic()))
    except KeyboardInterrupt:  # stopped with the rig (SIGINT), as every process here
        pass
    return 0


def client(port: int, seconds: float, out: str, watch: str = "") -> int:
    """A Foxglove client subscribed to every advertised channel (``watch``: only to
    those of these comma-separated topics), as cheap per message
    as Python allows, so that the measuring tool takes little of the 2 cores from the
    rig it measures: websockets' sans-I/O protocol on a blocking socket, one
    ``recv`` per burst of frames, and per binary frame only ``(receive time, bytes)``
    kept; headers are decoded after the run. (asyncio's client took 30-48 % of a core
    at 11,000 msgs/s and fell seconds behind; this one 15-22 %.)"""
    import gc
    import socket

    from websockets.client import ClientProtocol
    from websockets.frames import Frame, Opcode
    from websockets.uri import parse_uri

    gc.freeze()
    wanted = set(watch.split(",")) if watch else None
    topic_of: dict[int, str] = {}
    frames: list[tuple[int, bytes]] = []
    pending: list[tuple[int, int]] = []  # (advertised at [ns], channel id)
    keep = frames.append
    proto = ClientProtocol(parse_uri(f"ws://127.0.0.1:{port}"),
                           subprotocols=["foxglove.sdk.v1"], max_size=None)
    sock = socket.create_connection(("127.0.0.1", port), timeout=30)
    sock.settimeout(0.5)
    proto.send_request(proto.connect())
    end = time.monotonic() + seconds
    stopping = False
    while True:
        # foxglove-sdk 0.30.3 sends an advertisement before it enters the channel in its
        # own map (connected_client.rs, advertise_channels): a subscription that comes
        # first is dropped ("attempted to subscribe to unknown channel"), as it was for
        # one channel in some runs; subscribe SUBSCRIBE_DELAY_S after the advertisement
        due = [cid for t, cid in pending if time.time_ns() - t > SUBSCRIBE_DELAY_S * 1e9]
        if due:
            pending = [(t, cid) for t, cid in pending if cid not in due]
            proto.send_text(json.dumps({"op": "subscribe", "subscriptions": [
                {"id": cid, "channelId": cid} for cid in due]}).encode())
        sock.settimeout(SUBSCRIBE_DELAY_S / 2 if pending else 0.5)
        for data in proto.data_to_send():
            if data:
                sock.sendall(data)
        if not stopping and time.monotonic() >= end:
            # keep the connection while the live view is stopped: it must exit with a
            # client on it; the server closing the connection ends this
            print("STOPPING", flush=True)
            stopping = True
            end += 10.0
        elif stopping and time.monotonic() >= end:
            break
        try:
            chunk = sock.recv(1 << 20)
        except TimeoutError:
            continue
        except ConnectionResetError:  # the live view stopped: the end
            break
        if not chunk:
            break
        rx = time.time_ns()
        proto.receive_data(chunk)
        for event in proto.events_received():
            if not isinstance(event, Frame):
                continue
            if event.opcode is Opcode.BINARY:
                if not stopping:
                    keep((rx, event.data))
            elif event.opcode is Opcode.TEXT:
                doc = json.loads(event.data)
                if doc["op"] == "advertise":
                    topic_of.update((ch["id"], ch["topic"]) for ch in doc["channels"])
                    pending += [(rx, ch["id"]) for ch in doc["channels"]
                                if wanted is None or ch["topic"] in wanted]
    sock.close()
    rows: dict[str, list[tuple[int, int, int, float]]] = {}
    unpack_head = struct.Struct("<IQ").unpack_from
    unpack_stamp = struct.Struct("<iI").unpack_from
    unpack_last = struct.Struct("<d").unpack_from  # torque.z: the last double of a wrench
    for rx, msg in frames:
        if msg[0] != 1:  # opcode 1: message data
            continue
        sub_id, log_time = unpack_head(msg, 1)
        sec, nsec = unpack_stamp(msg, 17)  # payload at 13, CDR header 4 bytes
        topic = topic_of[sub_id]
        index = unpack_last(msg, len(msg) - 8)[0] if topic == EXTRA_TOPIC else 0.0
        rows.setdefault(topic, []).append((sec * 1_000_000_000 + nsec, log_time, rx, index))
    np.savez(out, **{key(t, "index"): np.asarray([r[3] for r in v], dtype=np.float64)
                     for t, v in rows.items()},
             **{key(t, "times"): np.asarray([r[:3] for r in v], dtype=np.int64)
                for t, v in rows.items()})
    return 0


def key(topic: str, what: str) -> str:
    """An npz member name for a topic's array (no slashes in zip member names)."""
    return f"{what}:{topic.replace('/', '~')}"


# --- one run -----------------------------------------------------------------------

def percentile(xs, q: float) -> float:
    xs = np.sort(np.asarray(xs, dtype=np.float64))
    return float(xs[min(len(xs) - 1, int(q * len(xs)))]) if len(xs) else float("nan")


def wait_port(log: Path, proc: subprocess.Popen, timeout: float = 60.0) -> int:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        m = re.search(r"ws://127\.0\.0\.1:(\d+)", log.read_text())
        if m:
            return int(m.group(1))
        if proc.poll() is not None:
            raise SystemExit(f"live_view ended: {log.read_text()}")
        time.sleep(0.1)
    raise SystemExit("live_view logged no port")


def one_run(env: dict[str, str], tmp: Path, live_args: list[str] | None, extra_rate: float,
            window_s: float, nice: list[str], watch: str = "", burn_pct: float = 0.0,
            live_prefix: tuple[str, ...] = ()) -> dict:
    """The rig once; with ``live_args`` (``-p`` overrides, [] = as shipped) also the live
    view and the client; with ``burn_pct`` instead a process that keeps that share of one
    core busy (the control). CPU of every process over the window, /proc."""
    live = live_args is not None
    tag = f"{'live' if live else 'base'}_{time.monotonic_ns()}"
    procs: dict[str, subprocess.Popen] = {}
    res: dict = {"live": live, "live_args": live_args, "load_before": os.getloadavg()[0]}
    try:
        if burn_pct:
            procs["burner"] = subprocess.Popen(
                [*nice, sys.executable, __file__, "--burn", str(burn_pct), "--seconds",
                 str(SCENARIO_S + 40)], env=env)
        procs["observer"] = subprocess.Popen(node_cmd("observer"), env=env,
                                             stdout=subprocess.DEVNULL,
                                             stderr=subprocess.DEVNULL)
        if live:
            lv_log = tmp / f"{tag}_live_view.log"
            overrides = [a for arg in live_args for a in ("-p", arg)]
            procs["live_view"] = subprocess.Popen(
                [*live_prefix, *nice, *node_cmd("live_view", "-p", "port:=0", *overrides)],
                env=env,
                stdout=lv_log.open("w"), stderr=subprocess.STDOUT)
            port = wait_port(lv_log, procs["live_view"])
            client_out = tmp / f"{tag}_client.npz"
            procs["client"] = subprocess.Popen(
                [*nice, sys.executable, __file__, "--client", str(port), "--seconds",
                 str(SCENARIO_S + 25), "--out", str(client_out), "--watch", watch], env=env,
                stdout=subprocess.PIPE, text=True)
        probe_out = tmp / f"{tag}_probe.json"
        procs["probe"] = subprocess.Popen(
            [sys.executable, str(PROBE), "--topics", T.RISE_LOAD, "--out", str(probe_out),
             "--idle", "3", "--ready-when-published", T.RISE_LOAD,
             "--timeout", str(SCENARIO_S + 80)], env=env, stdout=subprocess.PIPE, text=True)
        assert procs["probe"].stdout.readline().strip() == "READY"
        procs["feeder"] = subprocess.Popen(
            [sys.executable, __file__, "--feed", str(extra_rate), "--seconds",
             str(SCENARIO_S + 8)], env=env, stdout=subprocess.PIPE, text=True)
        procs["plant"] = subprocess.Popen(
            node_cmd("plant_sim", "-p", f"scenario:={SCENARIO}", "-p", "at_end:=exit",
                     "-p", "min_subscribers:=1", "-p", "min_truth_subscribers:=0",
                     "-p", "start_delay_s:=1.0"),
            env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
        # CPU over the window (the plant starts within a few seconds)
        time.sleep(WINDOW_START_S + 2.0)
        c0, t0 = {k: cpu_seconds(p.pid) for k, p in procs.items()}, time.monotonic()
        time.sleep(window_s)
        dt = time.monotonic() - t0
        res["cpu_pct"] = {k: round(100.0 * (cpu_seconds(p.pid) - c0[k]) / dt, 1)
                          for k, p in procs.items()}
        res["load_window"] = os.getloadavg()[0]
        procs["plant"].wait(SCENARIO_S + 60)
        procs["probe"].wait(60)
        res["feeder_sent"] = json.loads(procs["feeder"].stdout.readline())["sent"]
        procs["feeder"].wait(30)
        if live:
            assert procs["client"].stdout.readline().strip() == "STOPPING"
            t0 = time.monotonic()
            procs["live_view"].send_signal(signal.SIGINT)
            res["live_view_exit"] = procs["live_view"].wait(30)
            res["exit_s"] = time.monotonic() - t0
            procs["client"].wait(60)
    finally:
        for p in reversed(list(procs.values())):
            stop(p)
    probe = json.loads(probe_out.read_text())["topics"][T.RISE_LOAD]
    lat = (np.asarray(probe["recv"]) - np.asarray(probe["stamp"])) / 1e6
    n = int(round(SCENARIO_S * 1000))
    res["observer_received"] = len(probe["stamp"])
    res["observer_lost"] = n - len(probe["stamp"])
    res["observer_p99_ms"] = percentile(lat, 0.99)
    res["observer_p50_ms"] = percentile(lat, 0.50)
    if live:
        res.update(relay_figures(np.load(client_out), window_s))
        res["relay_cpu_pct"] = res["cpu_pct"]["live_view"]
        res["client_cpu_pct"] = res["cpu_pct"]["client"]
        # CPU time of the relay per message it relayed in the window [µs]
        res["relay_us_per_msg"] = (1e4 * res["relay_cpu_pct"]
                                   / max(res["window_msgs_per_s"], 1.0))
    res["rig_cpu_pct"] = res["cpu_pct"]["plant"] + res["cpu_pct"]["observer"]
    res["burner_cpu_pct"] = res["cpu_pct"].get("burner", 0.0)
    return res


def relay_figures(data, window_s: float) -> dict:
    """Missing %, latencies and rates in the window, from the client's records."""
    first_rx = min(int(data[name][0, 2]) for name in data.files
                   if name.startswith("times:"))
    w0 = first_rx + int(WINDOW_START_S * 1e9)
    w1 = w0 + int(window_s * 1e9)
    expected = received = 0
    per_topic: dict[str, object] = {}
    pub_lat = np.zeros(0)
    for topic in (*STREAMS, EXTRA_TOPIC):
        if key(topic, "times") not in data:
            per_topic[topic] = "absent"
            continue
        rows = data[key(topic, "times")]
        inside = (rows[:, 2] >= w0) & (rows[:, 2] < w1)
        if not inside.any():
            per_topic[topic] = "none in window"
            continue
        if topic == EXTRA_TOPIC:
            seq = data[key(topic, "index")][inside].astype(np.int64)
        else:
            seq = np.rint((rows[inside, 0] - rows[inside, 0].min()) / 1e6).astype(np.int64)
        exp = int(seq.max() - seq.min() + 1)
        got = len(np.unique(seq))
        expected += exp
        received += got
        per_topic[topic] = exp - got
        if topic == EXTRA_TOPIC:
            pub_lat = (rows[inside, 2] - rows[inside, 0]) / 1e6
        in_order = bool(np.all(np.diff(seq) > 0))
        if not in_order:
            per_topic[topic] = f"{exp - got}, OUT OF ORDER"
    relay_lat = []
    total_in_window = 0
    for name in data.files:
        if name.startswith("times:"):
            rows = data[name]
            inside = (rows[:, 2] >= w0) & (rows[:, 2] < w1)
            total_in_window += int(inside.sum())
            relay_lat.append((rows[inside, 2] - rows[inside, 1]) / 1e6)
    relay_lat = np.concatenate(relay_lat) if relay_lat else np.zeros(0)
    return {
        "window_msgs_per_s": total_in_window / window_s,
        "expected": expected, "received": received,
        "missing_pct": 100.0 * (expected - received) / max(expected, 1),
        "missing_by_topic": per_topic,
        "publish_to_client_p50_ms": percentile(pub_lat, 0.50),
        "publish_to_client_p99_ms": percentile(pub_lat, 0.99),
        "relay_to_client_p50_ms": percentile(relay_lat, 0.50),
        "relay_to_client_p99_ms": percentile(relay_lat, 0.99),
    }


CONFIG_OPTIONS = ("nice", "sched", "burn")  # the bench's own, NAME=VALUE; the rest NAME:=VALUE


def split_config(config: str) -> tuple[list[str], dict[str, str]]:
    """A ``--config`` string: the live view's ``-p`` overrides (``name:=value``) and the
    bench's own options (``nice=N``, ``sched=POLICY``, ``burn=PCT``)."""
    items = [a for a in config.split(",") if a]
    opts = dict(a.partition("=")[::2] for a in items if ":=" not in a)
    unknown = set(opts) - set(CONFIG_OPTIONS)
    if unknown:
        raise SystemExit(f"--config {config!r}: unknown {sorted(unknown)}; "
                         f"options are {', '.join(CONFIG_OPTIONS)}, overrides name:=value")
    return [a for a in items if ":=" in a], opts


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--reps", type=int, default=2, help="repetitions of the set of runs")
    ap.add_argument("--config", action="append", default=None,
                    help="live view parameter overrides, comma-separated, and nice=N for "
                         "its niceness, sched=batch its scheduling policy (chrt; the live "
                         "view only) (repeatable; '' = as shipped); burn=PCT: no live "
                         "view, a process busy PCT %% of one core (the control); default: "
                         + " and ".join(DEFAULT_CONFIGS))
    ap.add_argument("--extra-rate", type=float, default=3000.0,
                    help="messages/s of the feeder on top of the rig's 9,000")
    ap.add_argument("--window", type=float, default=10.0, help="measurement window [s]")
    ap.add_argument("--watch", default="",
                    help="comma-separated topics the client subscribes to (default: every "
                         "channel; the feeder's topic is added for the publish -> client "
                         "latency)")
    ap.add_argument("--nice", type=int, default=0,
                    help="niceness of the live view and the client (default 0, as launched)")
    ap.add_argument("--feed", type=float, default=None, help=argparse.SUPPRESS)
    ap.add_argument("--burn", type=float, default=None, help=argparse.SUPPRESS)
    ap.add_argument("--client", type=int, default=None, help=argparse.SUPPRESS)
    ap.add_argument("--seconds", type=float, default=0.0, help=argparse.SUPPRESS)
    ap.add_argument("--out", default="", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.feed is not None:
        return feed(args.feed, args.seconds)
    if args.burn is not None:
        return burn(args.burn, args.seconds)
    if args.client is not None:
        return client(args.client, args.seconds, args.out, args.watch)
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env = ros_env()
    configs = args.config or DEFAULT_CONFIGS
    nice = ["nice", "-n", str(args.nice)] if args.nice else []
    watch = ",".join(sorted({*args.watch.split(","), EXTRA_TOPIC})) if args.watch else ""
    watched = f"the {len(watch.split(','))} topics {watch}" if watch else "every channel"
    base: list[dict] = []
    live: dict[str, list[dict]] = {c: [] for c in configs}
    load_start = os.getloadavg()[0]
    with tempfile.TemporaryDirectory() as td:
        for i in range(args.reps):
            r = one_run(env, Path(td), None, args.extra_rate, args.window, nice)
            base.append(r)
            print(f"run {i + 1} without live view: {json.dumps(r)}", flush=True)
            for c in configs:
                overrides, opts = split_config(c)
                burn_pct = float(opts.get("burn", 0.0))
                r = one_run(env, Path(td), None if burn_pct else overrides,
                            args.extra_rate, args.window,
                            ["nice", "-n", opts["nice"]] if "nice" in opts else nice, watch,
                            burn_pct,
                            ("chrt", f"--{opts['sched']}", "0") if "sched" in opts else ())
                live[c].append(r)
                print(f"run {i + 1} with {c or '(as shipped)'}: {json.dumps(r)}", flush=True)
    load_end = os.getloadavg()[0]

    def med(runs: list[dict], key: str) -> float:
        return statistics.median(r[key] for r in runs)

    print(f"{args.reps} reps, medians; 1-min load average {load_start:.1f} at the start, "
          f"{load_end:.1f} at the end, median in the windows "
          f"{statistics.median(r['load_window'] for r in base):.1f} on {os.cpu_count()} cores")
    print(f"  without live view: observer p99 {med(base, 'observer_p99_ms'):.2f} ms "
          f"(p50 {med(base, 'observer_p50_ms'):.2f}), lost "
          f"{sum(r['observer_lost'] for r in base)}; rig CPU (plant + observer) "
          f"{med(base, 'rig_cpu_pct'):.0f} %")
    for c, runs in live.items():
        ratio = med(runs, "observer_p99_ms") / med(base, "observer_p99_ms")
        extra_loss = (sum(r["observer_lost"] for r in runs)
                      - sum(r["observer_lost"] for r in base))
        if not runs[0]["live"]:  # the control: a CPU burner instead of the live view
            print(f"  no live view, {c}: burner CPU {med(runs, 'burner_cpu_pct'):.0f} %, rig "
                  f"CPU {med(runs, 'rig_cpu_pct'):.0f} %; observer p99 without "
                  f"{med(base, 'observer_p99_ms'):.2f} ms, with "
                  f"{med(runs, 'observer_p99_ms'):.2f} ms (ratio {ratio:.2f}); lost "
                  f"{sum(r['observer_lost'] for r in runs)}")
            continue
        worst = max(r["missing_pct"] for r in runs)
        print(f"  with live view {c or '(as shipped)'}, one client on {watched}: "
              f"relayed {med(runs, 'received'):,.0f} of {med(runs, 'expected'):,.0f} "
              f"published in the {args.window:g} s window "
              f"({med(runs, 'window_msgs_per_s'):,.0f} msgs/s)")
        print(f"    missing {med(runs, 'missing_pct'):.3f} % (worst {worst:.3f} %); "
              f"publish -> client p50 {med(runs, 'publish_to_client_p50_ms'):.2f} ms, "
              f"p99 {med(runs, 'publish_to_client_p99_ms'):.2f} ms; live view -> client "
              f"p99 {med(runs, 'relay_to_client_p99_ms'):.2f} ms")
        print(f"    relay CPU {med(runs, 'relay_cpu_pct'):.0f} % of one core "
              f"({med(runs, 'relay_us_per_msg'):.0f} µs a message), the test client "
              f"{med(runs, 'client_cpu_pct'):.0f} %; rig CPU {med(runs, 'rig_cpu_pct'):.0f} % "
              f"(without: {med(base, 'rig_cpu_pct'):.0f} %); exit after SIGINT "
              f"{max(r['exit_s'] for r in runs):.2f} s (worst), status "
              f"{sorted({r['live_view_exit'] for r in runs})}")
        print(f"    observer p99 without {med(base, 'observer_p99_ms'):.2f} ms, with "
              f"{med(runs, 'observer_p99_ms'):.2f} ms (ratio {ratio:.2f}); lost without "
              f"{sum(r['observer_lost'] for r in base)}, with "
              f"{sum(r['observer_lost'] for r in runs)}")
        ok = {
            "missing <= 0.5 %": worst <= 0.5,
            "p99 <= 5 ms": med(runs, "publish_to_client_p99_ms") <= 5.0,
            "observer p99 ratio <= 1.10": ratio <= 1.10,
            "no extra observer loss": extra_loss <= 0,
            "exit <= 2 s": max(r["exit_s"] for r in runs) <= 2.0,
        }
        print("    targets: " + ", ".join(f"{k} {'met' if v else 'NOT met'}"
                                          for k, v in ok.items()))
    return 0


if __name__ == "__main__":
    sys.exit(main())
