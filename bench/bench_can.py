"""CAN decoding throughput and CPU, against the physical bound of the rig's bus.

Claim: the bridge's decoder (pairing, unwrapping, stamps) handles at least 3 × the
most frames classical CAN at 1 Mbit/s can carry (~7,400 worst-case 8-byte frames/s,
135 bits each), and costs little CPU at the rig's 2,000 frames/s (1 kHz × 2 frames).

Measures (medians of a few runs; the machines are shared and noisy):
1. decode only: ``MotorFrameDecoder.feed_message`` over messages in memory;
2. from a log file: python-can ``LogReader`` + decoder (candump ``.log`` and ``.blf``);
3. from a ``virtual`` bus: a sender thread flat out, the bridge's ``BusReader`` thread
   receiving and decoding (the virtual bus itself caps this, ~70-80 k frames/s);
4. CPU of the ``BusReader`` thread at 2,000 frames/s, paced for a few seconds.

Run: ``.venv/bin/python bench/bench_can.py [--quick]``
"""

from __future__ import annotations

import argparse
import math
import statistics
import sys
import tempfile
import threading
import time
from pathlib import Path

import can

from seca_ros.io.can_bus import BusReader, open_bus
from seca_ros.io.can_decoder import MotorFrameDecoder
from seca_ros.io.can_emitter import CanEmitter
from seca_ros.io.can_log import read_log

CAN_BOUND_FPS = 7400.0  # 1 Mbit/s / 135 bits: worst-case stuffed 8-byte standard frames
TARGET = 3.0 * CAN_BOUND_FPS
RIG_FPS = 2000.0


def make_messages(n_samples: int) -> list[can.Message]:
    out: list[can.Message] = []
    em = CanEmitter(out.append)
    for k in range(n_samples):
        em.emit(k, 1000.0 + k * 1e-3, math.sin(k * 1e-3) * 20.0, 6.0 * math.cos(k * 1e-3), 1.0)
    return out


def bench_decode(msgs: list[can.Message], runs: int) -> float:
    rates = []
    for _ in range(runs):
        d = MotorFrameDecoder()
        t = time.perf_counter()
        for m in msgs:
            d.feed_message(m)
        rates.append(len(msgs) / (time.perf_counter() - t))
        assert d.counts["samples"] == len(msgs) // 2
    return statistics.median(rates)


def bench_log(path: Path, n_frames: int, runs: int) -> float:
    rates = []
    for _ in range(runs):
        d = MotorFrameDecoder()
        t = time.perf_counter()
        n = sum(1 for _ in read_log(path, d))
        rates.append(n_frames / (time.perf_counter() - t))
        assert n == n_frames // 2
    return statistics.median(rates)


def bench_virtual(msgs: list[can.Message], runs: int) -> float:
    rates = []
    for i in range(runs):
        channel = f"bench_can_{i}"
        d = MotorFrameDecoder()
        got = []
        done = threading.Event()
        target = len(msgs) // 2

        def on_samples(samples, got=got, done=done, target=target) -> None:
            got.extend(samples)
            if len(got) >= target:
                done.set()

        reader = BusReader(lambda ch=channel: open_bus("virtual", ch), d, on_samples)
        reader.start()
        while reader.bus is None:
            time.sleep(0.001)
        tx = can.Bus(interface="virtual", channel=channel)
        t = time.perf_counter()
        for m in msgs:
            tx.send(m)
        done.wait(60)
        rates.append(d.counts["frames"] / (time.perf_counter() - t))
        reader.stop()
        tx.shutdown()
    return statistics.median(rates)


def bench_virtual_baseline(msgs: list[can.Message], runs: int) -> float:
    """The same transfer with a bare ``recv`` loop and no decoding: what the virtual
    bus and the GIL shared with the sender allow at all."""
    rates = []
    for i in range(runs):
        rx = can.Bus(interface="virtual", channel=f"bench_base_{i}")
        tx = can.Bus(interface="virtual", channel=f"bench_base_{i}")
        n = len(msgs)

        def loop(rx=rx, n=n) -> None:
            for _ in range(n):
                if rx.recv(5.0) is None:
                    return

        th = threading.Thread(target=loop)
        th.start()
        t = time.perf_counter()
        for m in msgs:
            tx.send(m)
        th.join(60)
        rates.append(n / (time.perf_counter() - t))
        rx.shutdown()
        tx.shutdown()
    return statistics.median(rates)


def bench_cpu_at_rig_rate(seconds: float) -> float:
    """CPU of the receive+decode thread [% of one core] at 2,000 frames/s."""
    d = MotorFrameDecoder()
    reader = BusReader(lambda: open_bus("virtual", "bench_cpu"), d, lambda s: None)
    reader.start()
    while reader.bus is None:
        time.sleep(0.001)
    tx = can.Bus(interface="virtual", channel="bench_cpu")
    em = CanEmitter(tx)
    clock = time.pthread_getcpuclockid(reader._thread.ident)  # type: ignore[union-attr]
    n = int(seconds * 1000)
    cpu0, t0 = time.clock_gettime(clock), time.perf_counter()
    for k in range(n):
        target = t0 + k * 1e-3
        while (now := time.perf_counter()) < target:
            time.sleep(min(5e-4, target - now))
        em.emit(k, 0.0, k * 1e-3, 1.0, 0.1)
    time.sleep(0.05)
    cpu = time.clock_gettime(clock) - cpu0
    wall = time.perf_counter() - t0
    reader.stop()
    tx.shutdown()
    assert d.counts["samples"] >= n - 5, d.counts
    return 100.0 * cpu / wall


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="fewer frames and runs")
    args = ap.parse_args()
    n_samples = 20_000 if args.quick else 100_000
    runs = 3 if args.quick else 5
    msgs = make_messages(n_samples)
    n_frames = len(msgs)
    print(f"CAN decoding, {n_frames} frames ({n_samples} samples), median of {runs} runs")
    print(f"physical bound, 1 Mbit/s classical CAN, worst case: {CAN_BOUND_FPS:,.0f} frames/s; "
          f"target >= {TARGET:,.0f} frames/s")
    results = {"decode only (in memory)": bench_decode(msgs, runs)}
    with tempfile.TemporaryDirectory() as tmp:
        for suffix in (".log", ".blf"):
            path = Path(tmp) / f"bench{suffix}"
            with CanEmitter(path) as em:
                for k in range(n_samples):
                    em.emit(k, 1000.0 + k * 1e-3, k * 1e-3, 1.0, 0.1)
            results[f"log file {suffix} (LogReader + decode)"] = bench_log(path, n_frames, runs)
    results["virtual bus (BusReader thread)"] = bench_virtual(msgs[: min(n_frames, 100_000)],
                                                              runs)
    baseline = bench_virtual_baseline(msgs[: min(n_frames, 100_000)], runs)
    ok = True
    for name, fps in results.items():
        ratio = fps / CAN_BOUND_FPS
        ok &= fps >= TARGET
        print(f"  {name:40s} {fps:12,.0f} frames/s  = {ratio:5.1f} x bound  "
              f"{'ok' if fps >= TARGET else 'BELOW TARGET'}")
    print(f"  {'virtual bus, bare recv loop (baseline)':40s} {baseline:12,.0f} frames/s  "
          f"(the bus + GIL shared with the sender, no decoding)")
    cpu = bench_cpu_at_rig_rate(2.0 if args.quick else 5.0)
    print(f"  CPU of receive+decode at {RIG_FPS:,.0f} frames/s: {cpu:.1f} % of one core "
          f"(decode alone: {100.0 * RIG_FPS / results['decode only (in memory)']:.1f} %)")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
