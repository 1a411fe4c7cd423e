"""Refusing hostile YAML (seca_ros/inputs.py): the time to refuse each file of issue 16
(a 480-byte billion-laughs file, 50,000 nested brackets, a 5,000-digit number) with the
event walk on libyaml's parser (what seca uses where PyYAML has it) and on PyYAML's
pure-Python parser (the fallback), against the time to load the shipped parameter file,
median of ``--repeat`` runs each, with their ratios. The peak memory of the whole run
shows nothing was unfolded.

    .venv/bin/python bench/bench_inputs.py [--repeat 5]
"""

from __future__ import annotations

import argparse
import resource
import statistics
import time

import yaml

from seca_ros import inputs
from seca_ros.params import default_params_file, read_yaml_file


def laughs(levels: int = 10, fan: int = 9) -> str:
    lines = [f"a0: &a0 [{', '.join(['lol'] * fan)}]"]
    lines += [f"a{i}: &a{i} [{', '.join([f'*a{i - 1}'] * fan)}]" for i in range(1, levels)]
    return "\n".join(lines) + "\n"


def timed(fn, repeat: int) -> float:
    runs = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        runs.append(time.perf_counter() - t0)
    return statistics.median(runs)


def refuse(text: str, loader: type | None) -> None:
    """Refuse ``text`` as seca does (``loader`` None) or with the event walk on that
    loader's parser only."""
    try:
        if loader is None:
            inputs.check_yaml_limits(text, "f")
        else:
            inputs._walk_events(text, "f", inputs.InputError, loader)
    except inputs.InputError:
        return
    raise AssertionError("not refused")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=5)
    args = ap.parse_args()
    docs = {"billion laughs (480 B)": laughs(),
            "50,000 brackets": "x: " + "[" * 50_000 + "1" + "]" * 50_000 + "\n",
            "5,000 digits": "x: " + "1" * 5000 + "\n"}
    path = default_params_file()
    base = timed(lambda: read_yaml_file(path), args.repeat)
    print(f"load of the shipped parameter file ({path.stat().st_size:,} B, all checks): "
          f"{base * 1e3:.2f} ms (median of {args.repeat})")
    print(f"libyaml: {yaml.__with_libyaml__}")
    print(f"{'file':26} {'seca [ms]':>10} {'pure Python [ms]':>17} {'param load / seca':>18}")
    for name, text in docs.items():
        c = timed(lambda t=text: refuse(t, None), args.repeat)
        py = timed(lambda t=text: refuse(t, yaml.SafeLoader), args.repeat)
        print(f"{name:26} {c * 1e3:10.2f} {py * 1e3:17.2f} {base / c:17.1f}x")
    print(f"peak RSS of this run: {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} "
          f"MiB")


if __name__ == "__main__":
    main()
