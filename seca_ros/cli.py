"""The ``seca`` user command. Each subcommand lives in ``seca_ros/commands/<name>.py``
and provides ``HELP``, ``add_arguments(parser)`` and ``run(args) -> int``; this
module only dispatches. Bad input ends with a one-line ``seca: error: ...`` and
a non-zero exit status, never a traceback."""

from __future__ import annotations

import argparse
import importlib
import sys

# subcommand name -> module under seca_ros.commands
COMMANDS = {
    "demo": "demo",
    "simulate": "simulate",
    "analyze": "analyze",
    "reindex": "reindex",
    "can-decode": "can_decode",
}


class CommandError(Exception):
    """Bad user input: printed as one line, exit status 2."""


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="seca", description="SECA clutch-torque estimation")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for name, module_name in COMMANDS.items():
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
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args._run(args) or 0)
    except KeyboardInterrupt:
        print("seca: interrupted", file=sys.stderr)
        return 130
    except (CommandError, ValueError, OSError) as exc:
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        print(f"seca: error: {msg}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
