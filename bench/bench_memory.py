"""Peak RSS against run length of `seca simulate` and `seca analyze` (issue 18 item 3:
memory must not grow with the run's length by more than 100 bytes a sample).

Each command is a fresh process; its peak RSS is the largest of the command and the
figure's child it forks (``wait4``). The runs are the nominal scenario with
`scenario.duration` set to each length (one engagement, then a hold: the longest
engagement a run can have); `seca simulate` writes the bag `seca analyze` then reads
(every topic: motor state, truth, six estimate topics, kiss points). Prints each peak,
the growth per sample between the shortest and each longer run beside its target, and
with ``--endurance`` the peak of `seca simulate --scenario endurance` (target 1.5 GB).

    .venv/bin/python bench/bench_memory.py [--seconds 30 300] [--endurance] [--keep DIR]
"""

from __future__ import annotations

import argparse
import os
import re
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
SECA = [sys.executable, "-m", "seca_ros.cli"]
GROWTH_TARGET = 100.0          # bytes per sample
ENDURANCE_TARGET = 1.5e9       # bytes
HOUR_TARGET = 1.0e9            # an hour-long bag analysed


def env() -> dict[str, str]:
    e = dict(os.environ)
    e["PYTHONPATH"] = os.pathsep.join([str(REPO), e.get("PYTHONPATH", "")])
    return e


def peak(cmd: list[str]) -> tuple[float, int]:
    """(wall [s], peak RSS [bytes] of the process and its waited children)."""
    t0 = time.perf_counter()
    with tempfile.TemporaryFile("w+") as err:
        p = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=err, env=env())
        _pid, status, usage = os.wait4(p.pid, 0)
        if os.waitstatus_to_exitcode(status) != 0:
            err.seek(0)
            sys.exit(f"{' '.join(cmd[2:4])} failed: {err.read().strip()}")
    return time.perf_counter() - t0, usage.ru_maxrss * 1024


def params_for(root: Path, seconds: float) -> Path:
    text = (REPO / "config" / "seca_params.yaml").read_text()
    new, n = re.subn(r"(?m)^(\s+duration:\s*)[0-9.eE+-]+", rf"\g<1>{seconds:.1f}", text)
    if n != 1:
        sys.exit("config/seca_params.yaml: no single scenario duration to set")
    path = root / f"params_{seconds:g}s.yaml"
    path.write_text(new)
    return path


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seconds", type=float, nargs="+", default=[30.0, 300.0],
                    help="run lengths [s]; the first is the baseline of the growth")
    ap.add_argument("--endurance", action="store_true",
                    help="also `seca simulate --scenario endurance` (30+ min of samples)")
    ap.add_argument("--keep", type=Path, help="folder for the runs (default: a temporary one)")
    args = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        root = args.keep or Path(tmp)
        root.mkdir(parents=True, exist_ok=True)
        print(f"{os.cpu_count()} cores, load {os.getloadavg()[0]:.1f}; peak RSS of fresh "
              f"processes (nominal scenario, duration set)")
        rows = []
        for s in args.seconds:
            out = root / f"sim_{s:g}s"
            w_sim, rss_sim = peak([*SECA, "simulate", "--params", str(params_for(root, s)),
                                   "--out", str(out), "--overwrite"])
            w_an, rss_an = peak([*SECA, "analyze", str(out / "bag"), "--out",
                                 str(root / f"an_{s:g}s"), "--overwrite"])
            rows.append((s, round(s * 1000), rss_sim, rss_an))
            print(f"{s:8g} s ({round(s * 1000):>9,} samples): simulate {rss_sim / 1e6:7.0f} MB "
                  f"in {w_sim:6.1f} s; analyze (all topics) {rss_an / 1e6:7.0f} MB in "
                  f"{w_an:6.1f} s")
        base = rows[0]
        for s, n, rss_sim, rss_an in rows[1:]:
            for what, a, b in (("simulate", base[2], rss_sim), ("analyze", base[3], rss_an)):
                growth = (b - a) / (n - base[1])
                print(f"{what} growth {base[0]:g} s -> {s:g} s: {growth:,.1f} bytes/sample "
                      f"(target <= {GROWTH_TARGET:g})")
            if s >= 3600:
                print(f"analyze of a {s:g} s bag: {rss_an / 1e6:.0f} MB peak "
                      f"(target <= {HOUR_TARGET / 1e6:.0f} MB)")
        if args.endurance:
            w, rss = peak([*SECA, "simulate", "--scenario", "endurance", "--out",
                           str(root / "endurance"), "--overwrite"])
            print(f"simulate --scenario endurance: {rss / 1e6:.0f} MB peak in {w:.0f} s "
                  f"(target <= {ENDURANCE_TARGET / 1e6:.0f} MB)")


if __name__ == "__main__":
    main()
