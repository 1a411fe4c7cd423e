"""Same-run A/B of two checkouts of seca_ros, each with its own ``.venv`` (``--before``,
default /work/main; ``--after``, default this repository): every workload runs as a
fresh process of each checkout in turn (before, after, before, after, ...), so both meet
the same machine. Prints, per workload, the median wall time and the median CPU time
(the process and its children: on a loaded shared machine the CPU time is the steadier
figure) of each side and the ratio after/before.

Workloads:
- ``seca simulate`` nominal (report and bag), numba's cache warm (one run per side
  first, not counted): the whole process, interpreter exit included;
- ``seca analyze`` of one synthetic bag (``--minutes`` of 1 kHz motor state, the nominal
  run tiled): bag reading, decoding, estimation, report;
- a campaign: ``seca analyze`` of ``--bags`` copies of that bag on 2 local workers;
- bag writing: ``write_run_bag`` of that bag's samples in a fresh process of each side
  (the time printed by the child, without its start-up);
- ``alltopics``: ``seca analyze`` of a recorder-like bag of every topic (``seca simulate``
  of the nominal scenario lasting ``--minutes``, written by the after side: nine messages
  a sample), and ``read``: that bag read by each side's ``BagReader`` in a fresh process,
  every message (``messages()``) and the analysis columns (``run_columns``), the times
  printed by the child;
- ``--recorder``: each side's ``bench/bench_recorder.py`` at ``--recorder-rate`` msgs/s
  (lossless or not, and its receive CPU per message).

    .venv/bin/python bench/bench_ab.py [--before /work/main] [--runs 5] [--minutes 5]
        [--bags 4] [--recorder] [--recorder-rate 20000]
"""

from __future__ import annotations

import argparse
import os
import re
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from seca_ros.io.session import write_run_bag
from seca_ros.params import load_params
from seca_ros.scenario.rig import run_scenario
from seca_ros.scenario.scenarios import get_scenario

REPO = Path(__file__).resolve().parent.parent
WORKLOADS = ("simulate", "analyze", "campaign", "write", "alltopics", "read")

WRITE_CHILD = """
import sys, time
import numpy as np
from seca_ros.io.session import write_run_bag
from seca_ros.params import load_params
from seca_ros.scenario.rig import run_scenario
from seca_ros.scenario.scenarios import get_scenario
class M:
    pass
run = run_scenario(get_scenario("nominal", load_params()))
n = int(sys.argv[2])
reps = -(-n // len(run.stamps_ns))
m = M()
m.theta_m, m.omega_m, m.u_volts = (np.tile(a, reps)[:n] for a in (run.theta_m, run.omega_m,
                                                                  run.u_volts))
m.tau_load = None
stamps = 1_700_000_000 * 10**9 + np.arange(n, dtype=np.int64) * 1_000_000
t0 = time.perf_counter()
write_run_bag(sys.argv[1], stamps, m)
print("WRITE", time.perf_counter() - t0)
"""


READ_CHILD = """
import sys, time
from seca_ros import topics as T
from seca_ros.io.bag import BagReader
t0 = time.perf_counter()
n = sum(1 for _ in BagReader(sys.argv[1]).messages())
t1 = time.perf_counter()
r = BagReader(sys.argv[1])
fields = {t: [5] for t in r.topics if t != T.MOTOR_STATE
          and r.topics[t].msgtype == "geometry_msgs/msg/WrenchStamped"}
batch = r.run_columns(T.MOTOR_STATE, T.MOTOR_JOINT, fields)[0]
t2 = time.perf_counter()
print("READ", n, t1 - t0, len(batch), t2 - t1)
"""


def make_alltopics_bag(side: Side, root: Path, minutes: float) -> Path:
    """A bag of every topic: ``seca simulate`` of nominal lasting ``minutes``."""
    text = (side.tree / "config" / "seca_params.yaml").read_text()
    new, k = re.subn(r"(?m)^(\s+duration:\s*)[0-9.eE+-]+", rf"\g<1>{minutes * 60:.1f}", text)
    if k != 1:
        sys.exit("config/seca_params.yaml: no single scenario duration to set")
    params = root / "alltopics.yaml"
    params.write_text(new)
    side.run("-m", "seca_ros.cli", "simulate", "--params", str(params), "--out",
             str(root / "alltopics"), "--overwrite", timeout=3600)
    return root / "alltopics" / "bag"


class _Motor:
    def __init__(self, theta: np.ndarray, omega: np.ndarray, u: np.ndarray) -> None:
        self.theta_m, self.omega_m, self.u_volts = theta, omega, u
        self.tau_load = None


def make_bag(path: Path, minutes: float) -> int:
    run = run_scenario(get_scenario("nominal", load_params()))
    n = int(minutes * 60_000)
    reps = -(-n // len(run.stamps_ns))
    motor = _Motor(np.tile(run.theta_m, reps)[:n], np.tile(run.omega_m, reps)[:n],
                   np.tile(run.u_volts, reps)[:n])
    write_run_bag(path, 1_700_000_000 * 10**9 + np.arange(n, dtype=np.int64) * 1_000_000,
                  motor)
    return n


class Side:
    def __init__(self, name: str, tree: Path, venv: Path | None = None) -> None:
        self.name, self.tree = name, tree
        self.python = (venv or tree / ".venv") / "bin" / "python"
        if not self.python.is_file():
            sys.exit(f"{self.python}: no venv (make .venv/.installed in {tree})")
        self.env = dict(os.environ, PYTHONPATH=str(tree))   # this checkout's seca_ros
        self.env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"

    def run(self, *args: str, timeout: float = 900) -> tuple[float, float, str]:
        """(wall [s], CPU of the process and its children [s], stdout)."""
        before = resource.getrusage(resource.RUSAGE_CHILDREN)
        t0 = time.perf_counter()
        r = subprocess.run([str(self.python), *args], cwd=self.tree, env=self.env,
                           capture_output=True, text=True, timeout=timeout)
        wall = time.perf_counter() - t0
        after = resource.getrusage(resource.RUSAGE_CHILDREN)
        if r.returncode != 0:
            sys.exit(f"{self.name}: {' '.join(args[:4])} failed ({r.returncode}): "
                     f"{r.stderr.strip()[-2000:]}")
        cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
        return wall, cpu, r.stdout


def compare(title: str, sides: list[Side], runs: int, job) -> None:  # noqa: ANN001
    """``job(side, i) -> (wall, cpu)``; interleaved, medians and the ratio."""
    walls: dict[str, list[float]] = {s.name: [] for s in sides}
    cpus: dict[str, list[float]] = {s.name: [] for s in sides}
    for i in range(runs):
        for s in sides:
            w, c = job(s, i)
            walls[s.name].append(w)
            cpus[s.name].append(c)
    med = {n: (statistics.median(walls[n]), statistics.median(cpus[n])) for n in walls}
    b, a = med["before"], med["after"]
    print(f"{title} (median of {runs}): before {b[0]:.2f} s wall, {b[1]:.2f} s CPU; "
          f"after {a[0]:.2f} s wall, {a[1]:.2f} s CPU; after/before {a[0] / b[0]:.2f} wall, "
          f"{a[1] / b[1]:.2f} CPU", flush=True)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--before", default="/work/main")
    ap.add_argument("--after", default=str(REPO))
    ap.add_argument("--after-venv", default=None,
                    help="the after side's venv (default: <after>/.venv), e.g. for a copy "
                         "of the tree")
    ap.add_argument("--runs", type=int, default=5)
    ap.add_argument("--minutes", type=float, default=5.0, help="length of the analyzed bag")
    ap.add_argument("--bags", type=int, default=4, help="bags of the campaign")
    ap.add_argument("--workloads", nargs="+", default=list(WORKLOADS), choices=WORKLOADS)
    ap.add_argument("--recorder", action="store_true")
    ap.add_argument("--recorder-rate", type=float, default=20000.0)
    args = ap.parse_args()
    sides = [Side("before", Path(args.before)), Side("after", Path(args.after),
                                                  args.after_venv and Path(args.after_venv))]
    print(f"A/B: before {args.before}, after {args.after}; {os.cpu_count()} cores, load "
          f"{os.getloadavg()[0]:.1f} at start", flush=True)
    with tempfile.TemporaryDirectory() as tmp:
        root = Path(tmp)
        sim = ("-m", "seca_ros.cli", "simulate", "--overwrite")
        for s in sides:                                   # numba's cache warm
            s.run(*sim, "--out", str(root / f"warm_{s.name}"))
        if "simulate" in args.workloads:
            compare("seca simulate nominal, fresh process", sides, args.runs,
                    lambda s, i: s.run(*sim, "--out", str(root / f"sim_{s.name}"))[:2])

        bag = root / "bag"
        n = make_bag(bag, args.minutes)
        if "analyze" in args.workloads:
            compare(f"seca analyze of one {n:,}-sample bag", sides, args.runs,
                    lambda s, i: s.run("-m", "seca_ros.cli", "analyze", str(bag), "--out",
                                       str(root / f"an_{s.name}"), "--overwrite")[:2])

        bags = root / "campaign"
        for i in range(args.bags):
            shutil.copytree(bag, bags / f"bag_{i:02d}")
        if "campaign" in args.workloads:
            compare(f"campaign of {args.bags} such bags, 2 local workers (CPU: the command's "
                    f"process only, the forkserver's workers are not its children)", sides,
                    max(1, args.runs // 2),
                    lambda s, i: s.run("-m", "seca_ros.cli", "analyze", str(bags), "--out",
                                       str(root / f"camp_{s.name}"), "--overwrite",
                                       "--workers", "2")[:2])

        def write(s: Side, i: int) -> tuple[float, float]:
            out = root / f"w_{s.name}_{i}"
            _w, cpu, text = s.run("-c", WRITE_CHILD, str(out), str(n))
            shutil.rmtree(out)
            t = float(re.search(r"WRITE ([\d.]+)", text).group(1))
            return t, cpu
        if "write" in args.workloads:
            compare(f"bag writing, write_run_bag of {n:,} samples (wall: the write alone)",
                    sides, args.runs, write)

        if "alltopics" in args.workloads or "read" in args.workloads:
            every = make_alltopics_bag(sides[1], root, args.minutes)
            print(f"all-topics bag: {every} "
                  f"({sum(f.stat().st_size for f in every.glob('*.mcap')) / 1e6:.0f} MB)")
        if "alltopics" in args.workloads:
            compare(f"seca analyze of the all-topics bag ({args.minutes:g} min)", sides,
                    args.runs, lambda s, i: s.run("-m", "seca_ros.cli", "analyze", str(every),
                                                  "--out", str(root / f"all_{s.name}"),
                                                  "--overwrite")[:2])

        def read(s: Side, i: int, part: int) -> tuple[float, float]:
            _w, cpu, text = s.run("-c", READ_CHILD, str(every))
            got = text.split("READ", 1)[1].split()
            return float(got[part]), cpu
        if "read" in args.workloads:
            compare("BagReader.messages() of the all-topics bag, every message (wall: the "
                    "read alone)", sides, args.runs, lambda s, i: read(s, i, 1))
            compare("BagReader.run_columns of the all-topics bag, motor state and every "
                    "WrenchStamped (wall: the read alone)", sides, args.runs,
                    lambda s, i: read(s, i, 3))

    if args.recorder:
        for s in sides:
            _w, _c, text = s.run(str(s.tree / "bench" / "bench_recorder.py"), "--rates",
                                 str(int(args.recorder_rate)), "--seconds", "4", "--runs", "2",
                                 "--target", str(int(args.recorder_rate)), timeout=1200)
            rows = [ln for ln in text.splitlines()
                    if ln.lstrip().startswith("recorder") or "target >=" in ln]
            print(f"recorder, {s.name}:")
            for ln in rows:
                print(f"  {ln.strip()}")
    print(f"load {os.getloadavg()[0]:.1f} at the end")


if __name__ == "__main__":
    main()
