"""The interpreter's exit after `seca simulate`: the time from :func:`seca_ros.cli.main`'s
return to the end of the process, as :func:`seca_ros.cli.entry` exits (``gc.freeze()``,
then ``sys.exit``) and with a plain ``sys.exit``, interleaved in one run. The difference
is the exit's garbage collections over numba's object graph.

    .venv/bin/python bench/bench_exit.py [--runs 5]
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

CHILD = """
import gc, sys, time
from seca_ros.cli import main
code = main(sys.argv[2:])
print("END", time.time(), flush=True)
if sys.argv[1] == "freeze":
    gc.freeze()
sys.exit(code)
"""


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=5)
    args = ap.parse_args()
    res: dict[str, list[float]] = {"entry (gc.freeze)": [], "plain sys.exit": []}
    with tempfile.TemporaryDirectory() as tmp:
        cmd = ["simulate", "--out", str(Path(tmp) / "sim"), "--overwrite"]
        subprocess.run([sys.executable, "-m", "seca_ros.cli", *cmd], check=True,
                       capture_output=True, timeout=600)               # numba's cache warm
        for _ in range(args.runs):
            for mode in res:
                p = subprocess.run(
                    [sys.executable, "-c", CHILD, "freeze" if "freeze" in mode else "plain",
                     *cmd], capture_output=True, text=True, timeout=600, check=True)
                t_exit = time.time()
                end = next(ln for ln in p.stdout.splitlines() if ln.startswith("END"))
                res[mode].append(t_exit - float(end.split()[1]))
    for mode, v in res.items():
        print(f"exit after seca simulate, {mode}: median {statistics.median(v):.2f} s "
              f"(runs {', '.join(f'{x:.2f}' for x in v)})")
    a, b = (statistics.median(v) for v in res.values())
    print(f"ratio plain/entry: {b / a:.1f}")


if __name__ == "__main__":
    main()
