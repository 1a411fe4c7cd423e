"""Soak: plant_sim -> observer -> an independent subscriber, 60 s at 1 kHz across processes.

Claim: over a minute of real-time running nothing is lost or dropped: the
subscriber (``test/nodes/seca_probe.py``) gets every sample of every stream
(motor state, both truth topics, the four estimates), each stamp exactly
t0 + k·Ts, and the observer's diagnostics show no drop, rejection or reset.
Also printed: latency from sample stamp to estimate receipt (medians over the
run's samples: p50, p99), the CPU of both nodes and the plant's largest
catch-up burst (samples published in one late tick); and, to show a long soak is
flat, per node its RSS at the start and at the end, and per minute of the run the
CPU of each node and the latency p50/p99.

    .venv/bin/python bench/bench_soak.py [--seconds 600]
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from seca_ros.nodes.diagnostics import status_name
from seca_ros.procs import cpu_seconds as cpu_s
from seca_ros.procs import stop_process as stop

REPO = Path(__file__).resolve().parent.parent
PROBE = REPO / "test" / "nodes" / "seca_probe.py"
STREAMS = ("/seca/motor/state", "/seca/truth/load_torque", "/seca/truth/clutch",
           "/seca/rise/load_torque", "/seca/pi/load_torque", "/seca/rise/clutch",
           "/seca/pi/clutch")


def rss_mb(pid: int) -> float:
    """Resident set size of a live process [MB], from /proc."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024.0
    return float("nan")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=60.0)
    args = ap.parse_args()
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    env.setdefault("ROS_DOMAIN_ID", str(1 + (os.getpid() * 11) % 100))
    n = int(round(args.seconds * 1000))
    node = [sys.executable, "-m"]
    procs: list[subprocess.Popen] = []
    with tempfile.TemporaryDirectory() as td:
        out = Path(td) / "probe.json"
        try:
            observer = subprocess.Popen([*node, "seca_ros.nodes.observer", "--ros-args",
                                         "-p", "diagnostics_period_s:=0.5"], env=env)
            procs.append(observer)
            probe = subprocess.Popen([sys.executable, str(PROBE), "--topics", ",".join(STREAMS),
                                      "--diag", "--out", str(out), "--idle", "2.0",
                                      "--ready-when-published", ",".join(STREAMS[3:]),
                                      "--timeout", str(args.seconds + 90)], env=env,
                                     stdout=subprocess.PIPE, text=True)
            procs.append(probe)
            assert probe.stdout.readline().strip() == "READY"
            plant = subprocess.Popen([*node, "seca_ros.nodes.plant_sim", "--ros-args",
                                      "-p", f"scenario.duration:={args.seconds}",
                                      "-p", "at_end:=exit", "-p", "min_subscribers:=2",
                                      "-p", "min_truth_subscribers:=1",
                                      "-p", "start_delay_s:=1.0",
                                      "-p", "diagnostics_period_s:=0.5"], env=env)
            procs.append(plant)
            time.sleep(6.0)  # startup and matching, inside the plant's wait
            c_obs0, c_pl0, t0 = cpu_s(observer.pid), cpu_s(plant.pid), time.monotonic()
            c_obs1, c_pl1, t1 = c_obs0, c_pl0, t0
            nodes = {"observer": observer.pid, "plant_sim": plant.pid}
            rss0 = {k: rss_mb(p) for k, p in nodes.items()}
            rss1 = dict(rss0)
            minutes: list[tuple[float, float, float]] = []     # (t, cpu obs, cpu plant)
            while plant.poll() is None and time.monotonic() - t0 < args.seconds + 60:
                c_obs1, c_pl1, t1 = cpu_s(observer.pid), cpu_s(plant.pid), time.monotonic()
                rss1 = {k: rss_mb(p) for k, p in nodes.items()}
                if t1 - t0 >= 60.0 * (len(minutes) + 1):
                    minutes.append((t1, c_obs1, c_pl1))
                time.sleep(0.5)
            assert plant.wait(30) == 0, "plant_sim failed"
            probe.wait(60)
        finally:
            for p in reversed(procs):
                stop(p)
        res = json.loads(out.read_text())
    counts = {t: len(res["topics"][t]["stamp"]) for t in STREAMS}
    stamps = res["topics"][STREAMS[0]]["stamp"]
    contiguous = all(b - a == 1_000_000 for a, b in zip(stamps, stamps[1:], strict=False))
    same = all(res["topics"][t]["stamp"] == stamps for t in STREAMS)
    est = res["topics"]["/seca/rise/load_torque"]
    lat = sorted((r - s) / 1e6 for r, s in zip(est["recv"], est["stamp"], strict=True))
    obs = res["diag"].get(status_name("observer"), {}).get("last", {})
    pl = res["diag"].get(status_name("plant_sim"), {}).get("last", {})
    lost = sum(n - c for c in counts.values())
    dropped = int(obs.get("dropped", -1)) + int(obs.get("samples_rejected", -1))
    dt = max(t1 - t0, 1e-9)
    print(f"soak {args.seconds:g} s at 1 kHz: {n} samples expected per stream; received "
          + ", ".join(f"{t.rsplit('/seca/', 1)[-1]} {c}" for t, c in counts.items()))
    print(f"lost {lost}, observer dropped+rejected {dropped}, resets "
          f"{obs.get('observer_resets')}, stamps contiguous {contiguous}, same stamps on "
          f"every stream {same}")
    print(f"latency stamp->estimate: p50 {lat[len(lat) // 2]:.2f} ms, "
          f"p99 {lat[int(0.99 * len(lat))]:.2f} ms; CPU observer "
          f"{100 * (c_obs1 - c_obs0) / dt:.1f} %, plant_sim {100 * (c_pl1 - c_pl0) / dt:.1f} %; "
          f"plant max burst {pl.get('max_burst')} samples, observer timer overruns "
          f"{obs.get('timer_overruns')}")
    print("RSS start -> end [MB]: " + ", ".join(
        f"{k} {rss0[k]:.1f} -> {rss1[k]:.1f}" for k in rss0))
    # per minute of sample stamps: latency; per minute of wall time: CPU
    by_min: dict[int, list[float]] = {}
    for r, s0 in zip(est["recv"], est["stamp"], strict=True):
        by_min.setdefault(int((s0 - est["stamp"][0]) // 60_000_000_000), []).append(
            (r - s0) / 1e6)
    prev = (t0, c_obs0, c_pl0)
    for i in sorted(by_min):
        v = sorted(by_min[i])
        cpu = ""
        if i < len(minutes):
            tm, co, cp = minutes[i]
            cpu = (f"; CPU observer {100 * (co - prev[1]) / (tm - prev[0]):.1f} %, "
                   f"plant_sim {100 * (cp - prev[2]) / (tm - prev[0]):.1f} %")
            prev = minutes[i]
        print(f"minute {i + 1}: {len(v)} estimates, latency p50 {v[len(v) // 2]:.2f} ms, "
              f"p99 {v[int(0.99 * (len(v) - 1))]:.2f} ms{cpu}")
    ok = lost == 0 and dropped == 0 and contiguous and same
    print("claim (0 lost, 0 dropped): " + ("met" if ok else "NOT met"))
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
