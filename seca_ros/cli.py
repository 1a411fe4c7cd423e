"""The ``seca`` user command. Each subcommand lives in ``seca_ros/commands/<name>.py``
and provides ``HELP``, ``add_arguments(parser)`` and ``run(args) -> int``; this
module only dispatches.

Bad input is a :class:`seca_ros.errors.SecaError` (parameters, files, bags, CAN
logs, output folders): one line ``seca: error: ...`` on stderr, exit status 2,
never a traceback. Any other exception is a bug of ours: Python's full
traceback, exit status 1."""

from __future__ import annotations

import argparse
import gc
import importlib
import os
import sys

from seca_ros.errors import CommandError, SecaError, one_line

# subcommand name -> module under seca_ros.commands
COMMANDS = {
    "demo": "demo",
    "simulate": "simulate",
    "analyze": "analyze",
    "reindex": "reindex",
    "can-decode": "can_decode",
    "calibrate": "calibrate",
}

__all__ = ["COMMANDS", "CommandError", "build_parser", "main"]


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The ``seca`` parser; ``only``: import just that subcommand's module (its
    dependencies, e.g. cantools for can-decode, cost 0.1-0.3 s each at start-up)."""
    parser = argparse.ArgumentParser(prog="seca", description="SECA clutch-torque estimation")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, module_name in COMMANDS.items():
        if only is not None and name != only:
            continue
        try:
            module = importlib.import_module(f"seca_ros.commands.{module_name}")
        except ModuleNotFoundError as exc:   # a command of a part not installed
            if exc.name != f"seca_ros.commands.{module_name}":
                raise
            continue
        p = sub.add_parser(name, help=module.HELP, description=module.HELP)
        module.add_arguments(p)
        p.set_defaults(_run=module.run)
    return parser


def main(argv: list[str] | None = None) -> int:
    # numpy's OpenBLAS starts a thread per core when imported, and they spin for about
    # 0.1 s of CPU with nothing to do: seca's commands use no BLAS (the compiled kernels
    # are scalar loops), and on a 2-core rig PC that CPU is taken from the figure's
    # process. Set before the command's modules import numpy; a value the user set stays.
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    words = sys.argv[1:] if argv is None else argv
    first = words[0] if words else None
    try:   # Ctrl-C while the command's modules import is 130 too, without a traceback
        parser = build_parser(first if first in COMMANDS else None)
        args = parser.parse_args(argv)
        return int(args._run(args) or 0)
    except KeyboardInterrupt:
        print("seca: interrupted", file=sys.stderr)
        return 130
    except SecaError as exc:  # bad input: one line; anything else propagates (traceback, 1)
        print(f"seca: error: {one_line(exc)}", file=sys.stderr)
        return 2


def entry() -> None:
    """The console script: :func:`main`'s status as the process's exit status.

    Before the interpreter's exit, the objects alive now are moved out of the garbage
    collector's reach (:func:`gc.freeze`): the exit's collections would otherwise walk
    numba's type system, a large graph of reference cycles, which took 2-5 s of a loaded
    2-core machine after a run that loaded the compiled kernels, 4× the time with the
    objects frozen (bench/bench_ab.py measures the whole process). The exit itself is the
    usual one: atexit handlers, module teardown, buffers flushed; only cyclic garbage
    that would be freed a moment before the process ends is left to the OS. Every file
    is closed and every worker joined by then (commands use context managers)."""
    code = main()
    gc.freeze()
    sys.exit(code)


if __name__ == "__main__":
    entry()
