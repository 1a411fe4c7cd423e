"""Bag I/O throughput: BagWriter, BagReader.messages, BagReader.joint_states (the
offline-analysis path: MCAP read + JointState decode to numpy), CDR encode/decode.

A bag like the demo's: /seca/motor/state plus six WrenchStamped topics (truth and
estimates), all at 1 kHz. Prints the median of --runs runs.

    .venv/bin/python bench/bench_bag_io.py [--samples 200000] [--runs 3]
"""

from __future__ import annotations

import argparse
import shutil
import statistics
import tempfile
import time
from pathlib import Path

from seca_ros.io import cdr
from seca_ros.io.bag import BagReader, BagWriter

WRENCH_TOPICS = [
    "/seca/truth/load_torque", "/seca/truth/clutch", "/seca/rise/load_torque",
    "/seca/pi/load_torque", "/seca/rise/clutch", "/seca/pi/clutch",
]  # fmt: skip
T0 = 1_700_000_000_000_000_000


def run_once(root: Path, n: int, compression: str) -> dict[str, float]:
    bag = root / f"bag_{compression}"
    shutil.rmtree(bag, ignore_errors=True)
    js = [
        cdr.encode_joint_state(
            T0 + k * 1_000_000, "seca_motor", ["seca_motor"], [k * 1e-3], [1.0], [0.5]
        )
        for k in range(n)
    ]
    ws = cdr.encode_wrench_stamped(T0, "seca_clutch", (0, 0, 1.0), (0, 0, 2.0))
    out = {}
    t = time.perf_counter()
    with BagWriter(bag, compression=compression) as w:
        motor = w.add_topic("/seca/motor/state", "sensor_msgs/msg/JointState")
        wrenches = [w.add_topic(topic, "geometry_msgs/msg/WrenchStamped")
                    for topic in WRENCH_TOPICS]
        write = w.write
        for k in range(n):
            tk = T0 + k * 1_000_000
            write(motor, tk, js[k])
            for conn in wrenches:
                write(conn, tk, ws)
    out["writer msgs/s"] = 7 * n / (time.perf_counter() - t)
    out["bag MB"] = sum(p.stat().st_size for p in bag.glob("*.mcap")) / 1e6

    t = time.perf_counter()
    count = sum(1 for _ in BagReader(bag).messages())
    out["reader messages() msgs/s"] = count / (time.perf_counter() - t)

    t = time.perf_counter()
    batch, _ = BagReader(bag).joint_states("/seca/motor/state")
    dt = time.perf_counter() - t
    assert len(batch) == n and batch.valid.all()
    out["joint_states end-to-end samples/s"] = n / dt

    t = time.perf_counter()
    cdr.decode_joint_states_batch(js)
    out["decode_joint_states_batch samples/s"] = n / (time.perf_counter() - t)

    m = min(n, 100_000)
    t = time.perf_counter()
    for k in range(m):
        cdr.decode_joint_state(js[k])
    out["decode_joint_state msgs/s"] = m / (time.perf_counter() - t)
    t = time.perf_counter()
    for k in range(m):
        cdr.encode_joint_state(k, "seca_motor", ["seca_motor"], [1.0], [2.0], [3.0])
    out["encode_joint_state msgs/s"] = m / (time.perf_counter() - t)
    return out


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--samples", type=int, default=200_000)
    p.add_argument("--runs", type=int, default=3)
    p.add_argument("--compression", default="zstd", choices=["zstd", "lz4", "none"])
    args = p.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        runs = [run_once(Path(tmp), args.samples, args.compression) for _ in range(args.runs)]
    print(f"bag I/O, {args.samples} samples x 7 topics, {args.compression}, median of {args.runs}")
    for key in runs[0]:
        values = [r[key] for r in runs]
        print(
            f"  {key:38s} {statistics.median(values):>14,.0f}   (runs: "
            + ", ".join(f"{v:,.0f}" for v in values)
            + ")"
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
