"""Recorder throughput: the highest publish rate the recorder keeps with zero loss,
beside the raw pub/sub rate (raw subscription, EventsExecutor) measured in the same run.

Load generator (``pub`` mode of this script, one or more processes): a realistic
``sensor_msgs/JointState`` of the rig (header, one joint, position/velocity/effort)
serialized once; per message only position[0] (the message index) and, per batch,
the stamp are spliced into the bytes, which go to ``publish`` as serialized data
(no rclpy serialization). Rate control by batches: every ~1 ms the publisher sends
what is due since the start (no sleep per message); ``--rate 0`` goes flat out. One
Python publisher tops out around 20-30k msgs/s, so by default (``--publishers 2``) the
total rate is split over two processes on two topics (``/seca/motor/state`` and
``/seca/bench/state1``, which the recorder discovers under its namespace); they start
together on a signal from this script. The machine's cores are shared by the
publishers, the receiver and anything else running: the output says how many, and the
CPU used by each over every point.

Baseline (``sub`` mode): raw subscriptions (``raw=True``) on the same topics with the
recorder's QoS (reliable, keep-last 10,000), EventsExecutor spun in 0.1 s slices like
every node (``run_node``), a callback that only counts.

Sweep: for each total target rate, the raw subscriber and then the recorder receive
``--seconds`` of messages; published vs received (the bag read back with
:class:`seca_ros.io.bag.BagReader`, message indexes checked for gaps and duplicates),
loss, achieved publish rate, receive rate, CPU of the receiver and of the publishers
[% of one core] and of the rest of the machine. Medians over ``--runs`` (raw and recorder
interleaved, so both see the same machine); a rate counts as lossless only if every run
lost nothing and the generators reached >= 97 % of it. "flat out" rows: generators not
rate controlled; a saturated reliable writer and a starved receiver lose messages
there, so those rows show a ceiling, not a lossless rate. Each point takes ~8 s; every
process has a timeout; every process gets ``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``
and one ``ROS_DOMAIN_ID`` chosen here.

    .venv/bin/python bench/bench_recorder.py [--rates 10000 20000 30000 40000 50000 60000]
        [--seconds 4] [--runs 3] [--publishers 2] [--target 20000]
"""

from __future__ import annotations

import argparse
import gc
import os
import selectors
import signal
import statistics
import struct
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

TOPIC_BASE = "/seca/motor/state"  # recorded by the recorder's contract list
TOPIC_EXTRA = "/seca/bench/state{}"  # further publishers: discovered under /seca
DEPTH = 10000  # the recorder's default queue_depth
DRAIN_S = 1.5  # after the last publish, before the receiver is stopped [s]
_CLK = os.sysconf("SC_CLK_TCK") if hasattr(os, "sysconf") else 100


def _topics(n: int) -> list[str]:
    return [TOPIC_BASE] + [TOPIC_EXTRA.format(i) for i in range(1, n)]


def _cpu_s(pid: int) -> float | None:
    """User + system CPU time [s] of a live process (Linux /proc), else None."""
    try:
        with open(f"/proc/{pid}/stat", "rb") as f:
            fields = f.read().rsplit(b")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / _CLK
    except (OSError, IndexError, ValueError):
        return None


def _machine_busy_s() -> float | None:
    """Busy CPU time of the whole machine [core-s] (Linux /proc/stat), else None."""
    try:
        with open("/proc/stat", "rb") as f:
            v = [int(x) for x in f.readline().split()[1:]]
        return (sum(v[:8]) - v[3] - v[4]) / _CLK  # all but idle and iowait
    except (OSError, IndexError, ValueError):
        return None


def _load() -> str:
    try:
        return "load average " + " ".join(f"{x:.2f}" for x in os.getloadavg())
    except OSError:
        return "load average n/a"


def _process_cpu_s() -> float:
    t = os.times()
    return t.user + t.system


# ---------------------------------------------------------------------- child processes


def _qos():
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    return QoSProfile(
        reliability=ReliabilityPolicy.RELIABLE,
        history=HistoryPolicy.KEEP_LAST,
        depth=DEPTH,
        durability=DurabilityPolicy.VOLATILE,
    )


def _template() -> tuple[bytes, bytes, bytes]:
    """The serialized message split around its stamp (8 bytes) and position[0] (8 bytes)."""
    from seca_ros.io import cdr

    stamp_mark = 0x5EC0_0001 * 1_000_000_000 + 0x1234_5678
    pos_mark = 1.234567890123e300
    data = cdr.encode_joint_state(
        stamp_mark, "seca_motor", ["seca_motor"], [pos_mark], [12.5], [3.25]
    )
    i = data.index(struct.pack("<iI", *divmod(stamp_mark, 1_000_000_000)))
    j = data.index(struct.pack("<d", pos_mark))
    assert i == 4 and j > i + 8, (i, j)
    return data[:i], data[i + 8 : j], data[j + 8 :]


def child_pub(args: argparse.Namespace) -> int:
    import rclpy
    from sensor_msgs.msg import JointState

    rclpy.init()
    node = rclpy.create_node(f"bench_pub_{os.getpid()}")
    pub = node.create_publisher(JointState, args.topic, _qos())
    deadline = time.monotonic() + args.match_timeout
    while pub.get_subscription_count() < 1 and time.monotonic() < deadline:
        time.sleep(0.01)
    if pub.get_subscription_count() < 1:
        print("NOSUB", flush=True)
        return 3
    time.sleep(args.settle)
    print("MATCHED", flush=True)
    with selectors.DefaultSelector() as sel:  # start together with the other publishers
        sel.register(sys.stdin, selectors.EVENT_READ)
        if not sel.select(timeout=args.match_timeout) or not sys.stdin.readline():
            print("NOGO", flush=True)
            return 3
    head, mid, tail = _template()
    pack_t = struct.Struct("<iI").pack
    pack_d = struct.Struct("<d").pack
    publish = pub.publish
    rate = args.rate
    batch_s = args.batch_ms / 1000.0
    gc.collect()
    gc.freeze()
    gc.disable()
    print("PUBLISHING", flush=True)
    cpu0 = _process_cpu_s()
    t0 = time.monotonic()
    end = t0 + args.seconds
    total = int(rate * args.seconds) if rate > 0 else None
    sent = 0
    while True:
        now = time.monotonic()
        if total is None:
            if now >= end:
                break
            due = sent + 256
        else:
            if sent >= total:
                break
            due = min(total, int((now - t0) * rate) + 1)
        if due > sent:
            sec, nsec = divmod(time.time_ns(), 1_000_000_000)
            pre = head + pack_t(sec, nsec) + mid
            for k in range(sent, due):
                publish(pre + pack_d(float(k)) + tail)
            sent = due
        else:
            time.sleep(batch_s)
    elapsed = time.monotonic() - t0
    cpu = _process_cpu_s() - cpu0
    print(f"DONE {sent} {elapsed:.6f} {cpu:.4f}", flush=True)
    time.sleep(args.linger)  # reliable: let the last samples be acknowledged
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


def child_sub(args: argparse.Namespace) -> int:
    import rclpy
    from rclpy.experimental import EventsExecutor
    from rclpy.task import Future
    from sensor_msgs.msg import JointState

    rclpy.init()
    node = rclpy.create_node(f"bench_sub_{os.getpid()}")
    state = [0, 0.0, 0.0]  # count, first, last receive time

    def on_msg(_data: bytes) -> None:
        if state[0] == 0:
            state[1] = time.monotonic()
        state[0] += 1
        state[2] = time.monotonic()

    for topic in args.topics:
        node.create_subscription(JointState, topic, on_msg, _qos(), raw=True)
    executor = EventsExecutor()
    executor.add_node(node)
    gc.collect()
    gc.freeze()
    print("READY", flush=True)
    never = Future()
    stop = {"sig": False}
    signal.signal(signal.SIGINT, lambda *_: stop.update(sig=True))
    deadline = time.monotonic() + args.timeout
    while not stop["sig"] and time.monotonic() < deadline:
        executor.spin_until_future_complete(never, timeout_sec=0.1)
    print(f"RESULT {state[0]} {state[1]:.6f} {state[2]:.6f}", flush=True)
    executor.shutdown()
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


# ---------------------------------------------------------------------- orchestration


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env["ROS_DOMAIN_ID"] = str(100 + os.getpid() % 100)
    env["PYTHONUNBUFFERED"] = "1"
    return env


class _Proc:
    """A child process whose stdout lines are read with a deadline (never blocks)."""

    def __init__(self, argv: list[str], env: dict[str, str]) -> None:
        self.p = subprocess.Popen(
            argv, env=env, stdin=subprocess.PIPE, stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
        )  # fmt: skip
        self._buf = b""
        self.lines: list[str] = []

    def wait_line(self, needle: str, timeout: float) -> str:
        fd = self.p.stdout.fileno()
        deadline = time.monotonic() + timeout
        with selectors.DefaultSelector() as sel:
            sel.register(fd, selectors.EVENT_READ)
            while True:
                while b"\n" in self._buf:
                    raw, self._buf = self._buf.split(b"\n", 1)
                    line = raw.decode(errors="replace")
                    self.lines.append(line)
                    if needle in line:
                        return line
                left = deadline - time.monotonic()
                if left <= 0:
                    break
                if sel.select(timeout=min(left, 0.2)):
                    chunk = os.read(fd, 65536)
                    if not chunk:
                        break
                    self._buf += chunk
        tail = "\n".join(self.lines[-15:])
        raise RuntimeError(f"no {needle!r} within {timeout:.0f} s from {self.p.args[:4]}: {tail}")

    def cpu(self) -> float | None:
        return _cpu_s(self.p.pid)

    def stop(self, timeout: float = 15.0) -> None:
        if self.p.poll() is None:
            self.p.send_signal(signal.SIGINT)
            try:
                self.p.wait(timeout=timeout)
            except subprocess.TimeoutExpired:
                self.p.kill()
                self.p.wait(timeout=10)

    def kill(self) -> None:
        if self.p.poll() is None:
            self.p.kill()
            self.p.wait(timeout=10)


SELF = [sys.executable, str(Path(__file__).resolve())]
RECORDER = [
    sys.executable,
    "-c",
    "import sys; from seca_ros.nodes.recorder import main; sys.exit(main())",
]


@dataclass
class Point:
    target: float  # total msgs/s asked, 0 = flat out
    sent: int
    received: int
    pub_rate: float  # achieved total publish rate [msgs/s]
    recv_rate: float  # receive rate over the receiver's own first..last message [msgs/s]
    rx_cpu: float  # receiver CPU over the publishing window [% of one core]
    pub_cpu: float  # publishers' CPU, summed [% of one core]
    other_cpu: float  # the rest of the machine (other users) [% of one core]
    bad: str = ""  # gaps/duplicates found in the bag

    @property
    def lost(self) -> int:
        return self.sent - self.received


def run_point(
    kind: str, env: dict[str, str], tmp: Path, target: float, seconds: float, npub: int
) -> Point:
    """One measurement: ``kind`` 'raw' (counting subscriber) or 'recorder'."""
    topics = _topics(npub)
    bag = tmp / f"bag_{int(target)}_{time.monotonic_ns()}"
    if kind == "raw":
        rx = _Proc([*SELF, "sub", "--timeout", str(seconds + 40), "--topics", *topics], env)
        ready = "READY"
    else:
        rx = _Proc([*RECORDER, "--ros-args", "-p", f"output:={bag}"], env)
        ready = "recording to"
    pubs: list[_Proc] = []
    try:
        rx.wait_line(ready, 30)
        per = target / npub
        for topic in topics:
            pubs.append(_Proc([*SELF, "pub", "--topic", topic, "--rate", str(per),
                               "--seconds", str(seconds)], env))  # fmt: skip
        for p in pubs:
            p.wait_line("MATCHED", 30)
        for p in pubs:
            p.p.stdin.write(b"GO\n")
            p.p.stdin.flush()
        for p in pubs:
            p.wait_line("PUBLISHING", 10)
        cpu0, m0 = rx.cpu(), _machine_busy_s()
        t0 = time.monotonic()
        done = [p.wait_line("DONE", seconds * 3 + 30).split() for p in pubs]
        t1 = time.monotonic()
        cpu1, m1 = rx.cpu(), _machine_busy_s()
        time.sleep(DRAIN_S)  # what is still queued reaches the receiver
        for p in pubs:  # counts are in; a teardown that hangs is not waited for
            p.stop(timeout=5)
        rx.stop()
    finally:
        for p in [*pubs, rx]:
            p.kill()
    sent = sum(int(d[1]) for d in done)
    pub_rate = sum(int(d[1]) / float(d[2]) for d in done)
    pub_cpu = 100.0 * sum(float(d[3]) / float(d[2]) for d in done)
    window = t1 - t0 + 1e-9
    rx_cpu = 100.0 * (cpu1 - cpu0) / window if cpu0 is not None and cpu1 is not None else -1.0
    other = (
        100.0 * (m1 - m0) / window - rx_cpu - pub_cpu
        if m0 is not None and m1 is not None and rx_cpu >= 0
        else -1.0
    )
    other = max(other, 0.0) if other != -1.0 else other
    if kind == "raw":
        n, first, last = rx.wait_line("RESULT", 5).split()[1:]
        received = int(n)
        recv_rate = (received - 1) / (float(last) - float(first)) if received > 1 else 0.0
        return Point(target, sent, received, pub_rate, recv_rate, rx_cpu, pub_cpu, other)
    per_topic = {t: int(d[1]) for t, d in zip(topics, done, strict=True)}
    received, recv_rate, bad = _read_bag(bag, topics, per_topic)
    return Point(target, sent, received, pub_rate, recv_rate, rx_cpu, pub_cpu, other, bad)


def _read_bag(bag: Path, topics: list[str], sent: dict[str, int]) -> tuple[int, float, str]:
    import numpy as np

    from seca_ros.io.bag import BagReader

    reader = BagReader(bag)
    received = 0
    first, last = [], []
    bad = []
    for topic in topics:
        if topic not in reader.topics:
            bad.append(f"{topic}: missing")
            continue
        batch, log_t = reader.joint_states(topic)
        idx = batch.position.astype(np.int64)
        received += idx.size
        uniq = np.unique(idx)
        if uniq.size != idx.size:
            bad.append(f"{topic}: {idx.size - uniq.size} duplicates")
        if uniq.size and (uniq[0] < 0 or uniq[-1] >= sent[topic]):
            bad.append(f"{topic}: index out of range")
        if log_t.size:
            first.append(int(log_t[0]))
            last.append(int(log_t[-1]))
    span = (max(last) - min(first)) / 1e9 if first else 0.0
    return received, (received - 1) / span if span > 0 else 0.0, "; ".join(bad)


def _median(points: list[Point]) -> Point:
    """Field-wise median of repeated runs of one point (integers stay integers)."""

    def med(name: str) -> float:
        return statistics.median(getattr(q, name) for q in points)

    sent = int(med("sent"))
    lost = int(med("lost"))
    return Point(
        points[0].target, sent, sent - lost,
        med("pub_rate"), med("recv_rate"), med("rx_cpu"), med("pub_cpu"), med("other_cpu"),
        "; ".join(q.bad for q in points if q.bad),
    )  # fmt: skip


def _us(p: Point) -> str:
    """Receiver CPU per message [µs]."""
    return f"{1e4 * p.rx_cpu / p.recv_rate:.1f}" if p.recv_rate > 0 and p.rx_cpu >= 0 else "-"


def _row(kind: str, p: Point, note: str = "") -> str:
    tgt = "flat out" if p.target == 0 else f"{p.target:,.0f}"
    bad = f"  [{p.bad}]" if p.bad else ""
    return (
        f"  {kind:<8} {tgt:>9} | {p.pub_rate:>9,.0f} | {p.sent:>8,} {p.received:>8,} "
        f"{p.lost:>7,} {100.0 * p.lost / max(p.sent, 1):>6.2f}% | {p.recv_rate:>9,.0f} | "
        f"{p.rx_cpu:>5.0f}% {_us(p):>5} {p.pub_cpu:>5.0f}% {p.other_cpu:>6.0f}% | {note}{bad}"
    )


HEADER = (
    "  receiver    target |  pub rate |     sent     recv    lost   loss% |  rx rate | "
    "rx CPU µs/msg  pubs others | lossless runs"
)
SHORT = 0.97  # a point counts only if the generator reached this fraction of its target


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = p.add_subparsers(dest="mode")
    pp = sub.add_parser("pub", help="(child) load generator")
    pp.add_argument("--topic", default=TOPIC_BASE)
    pp.add_argument("--rate", type=float, default=0.0, help="msgs/s; 0: flat out")
    pp.add_argument("--seconds", type=float, default=4.0)
    pp.add_argument("--batch-ms", type=float, default=1.0)
    pp.add_argument("--match-timeout", type=float, default=20.0)
    pp.add_argument("--settle", type=float, default=0.5)
    pp.add_argument("--linger", type=float, default=1.0)
    sp = sub.add_parser("sub", help="(child) raw counting subscriber")
    sp.add_argument("--topics", nargs="+", default=[TOPIC_BASE])
    sp.add_argument("--timeout", type=float, default=60.0)
    p.add_argument(
        "--rates", type=float, nargs="+", default=[10000, 20000, 30000, 40000, 50000, 60000]
    )
    p.add_argument("--seconds", type=float, default=4.0, help="publishing time per point [s]")
    p.add_argument("--runs", type=int, default=3, help="repetitions of each point (median)")
    p.add_argument("--publishers", type=int, default=2, help="publisher processes (topics)")
    p.add_argument("--target", type=float, default=20000.0, help="required zero-loss rate")
    args = p.parse_args()
    if args.mode == "pub":
        return child_pub(args)
    if args.mode == "sub":
        return child_sub(args)

    env = _env()
    n = args.publishers
    print(
        f"recorder throughput bench: {os.cpu_count()} CPU cores shared by the receiver, "
        f"{n} publisher process(es) on {n} topic(s) and whatever else runs on the machine "
        f"({_load()})"
    )
    print(
        f"  ROS_DOMAIN_ID={env['ROS_DOMAIN_ID']}, ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST; "
        f"JointState {len(b''.join(_template())) + 8} bytes, reliable keep-last {DEPTH}; "
        f"{args.seconds:g} s per point, {args.runs} run(s) each, medians shown"
    )
    print(
        "  pub rate: achieved by the generator(s); rx rate: receiver's first..last message "
        "(recorder: bag log times); CPU: % of one core over the publishing window "
        "(others: rest of the machine)"
    )
    print(HEADER)
    rows: dict[str, list[tuple[Point, list[Point]]]] = {"raw": [], "recorder": []}
    with tempfile.TemporaryDirectory() as tmp:
        tmp_path = Path(tmp)
        for rate in [0.0, *args.rates]:
            runs: dict[str, list[Point]] = {"raw": [], "recorder": []}
            for _ in range(args.runs):  # interleaved: both see the same machine
                for kind in runs:
                    try:
                        runs[kind].append(run_point(kind, env, tmp_path, rate, args.seconds, n))
                    except (RuntimeError, subprocess.SubprocessError, OSError) as exc:
                        print(f"      {kind} {rate:,.0f}: run failed: {exc}", flush=True)
            if not all(runs.values()):
                continue
            for kind, pts in runs.items():
                m = _median(pts)
                ok = sum(q.lost == 0 and not q.bad for q in pts)
                note = f"{ok}/{len(pts)}"
                if rate and m.pub_rate < SHORT * rate:
                    note += " (generator short of target)"
                print(_row(kind, m, note), flush=True)
                rows[kind].append((m, pts))
    print(f"  ({_load()})")
    print()
    flat = {k: next((m for m, _ in v if m.target == 0), None) for k, v in rows.items()}
    if flat["raw"] is not None and flat["recorder"] is not None:
        print(
            f"raw pub/sub baseline, generators flat out: {flat['raw'].recv_rate:,.0f} msgs/s "
            f"received ({flat['raw'].pub_rate:,.0f} published, {flat['raw'].lost:,} lost); "
            f"recorder, same load: {flat['recorder'].recv_rate:,.0f} msgs/s "
            f"({flat['recorder'].lost:,} lost)"
        )
    best: dict[str, float] = {}
    for kind, pts in rows.items():
        good = [
            (m.target, m.pub_rate)
            for m, runs in pts
            if m.target > 0
            and all(q.lost == 0 and not q.bad for q in runs)
            and m.pub_rate >= SHORT * m.target
        ]
        target, achieved = max(good, default=(0.0, 0.0))
        best[kind] = target
        print(
            f"highest target rate with 0 loss in every run, {kind}: {target:,.0f} msgs/s "
            f"({achieved:,.0f} achieved by the generators)"
        )
    for kind, pts in rows.items():
        costs = [1e4 * m.rx_cpu / m.recv_rate for m, _ in pts if m.recv_rate > 0 and m.target]
        if costs and min(costs) > 0:
            c = statistics.median(costs)
            print(
                f"{kind} receiver CPU: {c:.1f} µs a message (median over the sweep), i.e. "
                f"about {1e6 / c:,.0f} msgs/s if it had one core to itself (extrapolated)"
            )
    ok = best["recorder"] >= args.target
    print(f"target >= {args.target:,.0f} msgs/s lossless: {'MET' if ok else 'NOT met'}")
    top = max(args.rates)
    if best["recorder"] >= top:
        print(f"the recorder was lossless at every rate tried: its limit is above {top:,.0f}")
    elif best["raw"] <= best["recorder"]:
        print(
            "the recorder kept up wherever the raw pub/sub path did: above that rate the "
            "limit is the publishers and DDS on this machine, not the recorder"
        )
    else:
        print(
            f"the recorder is the limit: raw pub/sub lossless up to {best['raw']:,.0f}, "
            f"the recorder up to {best['recorder']:,.0f} msgs/s"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
