"""`seca analyze` of a recorder-style bag holding every topic (motor state, truth, the
six estimate topics, kiss points: nine messages a sample), against a plain Python script
that only reads and deserializes every message of the same bag with mcap + rosbags, in
the same run; and the peak RSS of `seca analyze` on a short and a long bag (its growth
per sample).

The bags are written by `seca simulate --params` of the nominal scenario with
`scenario.duration` set to --seconds (and --short-seconds), which writes all those
topics. Each `seca analyze` is a fresh process (start-up, imports and numba's cache
load included); its peak RSS is the largest of the command and the child it forks
(``wait4``). The plain reader's time is measured inside its process (its imports
excluded, in its favour). Prints medians and the ratio.

    .venv/bin/python bench/bench_analyze_alltopics.py [--seconds 300] [--short-seconds 30]
        [--runs 3] [--keep DIR]     # --keep: write the bags there once, reuse them after
"""

from __future__ import annotations

import argparse
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
SECA = [sys.executable, "-m", "seca_ros.cli"]

PLAIN_READER = r"""
import sys, time
from pathlib import Path
from mcap.reader import make_reader
from rosbags.typesys import Stores, get_typestore
t0 = time.perf_counter()
ts = get_typestore(Stores.ROS2_JAZZY)
cols = {}
n = 0
for f in sorted(Path(sys.argv[1]).glob("*.mcap")):
    with open(f, "rb") as fh:
        for schema, ch, m in make_reader(fh).iter_messages():
            msg = ts.deserialize_cdr(m.data, schema.name)
            st = msg.header.stamp.sec * 10**9 + msg.header.stamp.nanosec
            if schema.name == "sensor_msgs/msg/JointState":
                row = (st, msg.position[0], msg.velocity[0], msg.effort[0])
            elif schema.name == "geometry_msgs/msg/PointStamped":
                row = (st, msg.point.x)
            else:
                row = (st, msg.wrench.force.z, msg.wrench.torque.z)
            cols.setdefault(ch.topic, []).append(row)
            n += 1
print(n, time.perf_counter() - t0)
"""


def env() -> dict[str, str]:
    e = dict(os.environ)
    e["PYTHONPATH"] = os.pathsep.join([str(REPO), e.get("PYTHONPATH", "")])
    return e


def timed(cmd: list[str]) -> tuple[float, int, str, float]:
    """(wall [s], peak RSS [bytes] of the process and its waited children, stdout, CPU
    [s] user + system of the process and its waited children)."""
    t0 = time.perf_counter()
    with tempfile.TemporaryFile("w+") as out, tempfile.TemporaryFile("w+") as err:
        p = subprocess.Popen(cmd, stdout=out, stderr=err, env=env())
        _pid, status, usage = os.wait4(p.pid, 0)
        wall = time.perf_counter() - t0
        p.returncode = os.waitstatus_to_exitcode(status)
        out.seek(0)
        err.seek(0)
        if p.returncode != 0:
            sys.exit(f"{' '.join(cmd[2:4])} failed ({p.returncode}): {err.read().strip()}")
        return wall, usage.ru_maxrss * 1024, out.read(), usage.ru_utime + usage.ru_stime


def make_bag(root: Path, seconds: float) -> Path:
    out = root / f"sim_{seconds:g}s"
    bag = out / "bag"
    if (bag / "metadata.yaml").exists():
        return bag
    params = root / f"params_{seconds:g}s.yaml"
    text = (REPO / "config" / "seca_params.yaml").read_text()
    new, n = re.subn(r"(?m)^(\s+duration:\s*)[0-9.eE+-]+", rf"\g<1>{seconds:.1f}", text)
    if n != 1:
        sys.exit("config/seca_params.yaml: no single scenario duration to set")
    params.write_text(new)
    t0 = time.perf_counter()
    timed([*SECA, "simulate", "--params", str(params), "--out", str(out), "--overwrite"])
    print(f"wrote {bag} ({seconds:g} s) with seca simulate in {time.perf_counter() - t0:.0f} s")
    return bag


def analyze(bag: Path, out: Path) -> tuple[float, int, float]:
    """(wall [s], peak RSS [bytes], CPU [s]) of one fresh `seca analyze`."""
    wall, rss, _out, cpu = timed([*SECA, "analyze", str(bag), "--out", str(out),
                                  "--overwrite"])
    return wall, rss, cpu


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, default=300.0, help="length of the long bag")
    ap.add_argument("--short-seconds", type=float, default=30.0, help="the short bag (RSS)")
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--keep", type=Path, help="folder to write the bags to once and reuse")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        root = args.keep or Path(tmp)
        root.mkdir(parents=True, exist_ok=True)
        long_bag = make_bag(root, args.seconds)
        short_bag = make_bag(root, args.short_seconds)
        mb = sum(f.stat().st_size for f in long_bag.glob("*.mcap")) / 1e6
        n_long = round(args.seconds * 1000)
        n_short = round(args.short_seconds * 1000)
        print(f"bags: {args.seconds:g} s ({n_long:,} samples, {mb:.0f} MB) and "
              f"{args.short_seconds:g} s; {os.cpu_count()} cores, load "
              f"{os.getloadavg()[0]:.1f}")

        results = []
        plain, plain_cpu = [], []
        for i in range(args.runs):  # interleaved: a load change hits both alike
            _w, _rss, text, cpu = timed([sys.executable, "-c", PLAIN_READER, str(long_bag)])
            count, secs = text.split()
            plain.append(float(secs))
            plain_cpu.append(cpu)
            results.append(analyze(long_bag, Path(tmp) / f"out{i}"))
        p_s, p_cpu = statistics.median(plain), statistics.median(plain_cpu)
        s_s = statistics.median(w for w, _r, _c in results)
        s_cpu = statistics.median(c for _w, _r, c in results)
        rss_long = statistics.median(r for _w, r, _c in results)
        print(f"plain mcap + rosbags read + deserialize of every message ({int(count):,}), "
              f"median of {args.runs}: {p_s:.2f} s -> {n_long / p_s:,.0f} samples/s "
              f"(process CPU {p_cpu:.2f} s)")
        print(f"seca analyze (fresh process, all topics), median of {args.runs}: {s_s:.2f} s "
              f"-> {n_long / s_s:,.0f} samples/s; {p_s / s_s:.1f}x the plain reader "
              f"(target >= 10x); CPU {s_cpu:.2f} s, {p_cpu / s_cpu:.1f}x less than the plain "
              f"reader's")
        short = [analyze(short_bag, Path(tmp) / f"short{i}") for i in range(args.runs)]
        rss_short = statistics.median(r for _w, r, _c in short)
        growth = (rss_long - rss_short) / (n_long - n_short)
        print(f"peak RSS (median): {args.short_seconds:g} s bag {rss_short / 1e6:.0f} MB, "
              f"{args.seconds:g} s bag {rss_long / 1e6:.0f} MB -> {growth:,.0f} bytes/sample "
              f"growth (target <= 100)")


if __name__ == "__main__":
    main()
