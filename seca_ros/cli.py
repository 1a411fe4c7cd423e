"""The ``seca`` user command. Each subcommand lives in ``seca_ros/commands/<name>.py``
and provides ``HELP``, ``add_arguments(parser)`` and ``run(args) -> int``; this
module only dispatches. Bad input ends with a one-line ``seca: error: ...`` and
a non-zero exit status, never a traceback."""

from __future__ import annotations

import argparse
import importlib
import os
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
    except Exception as exc:  # noqa: BLE001 - one line for the user, never a traceback
        if os.environ.get("SECA_DEBUG"):
            raise
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        if _is_user_error(exc):
            print(f"seca: error: {msg}", file=sys.stderr)
            return 2
        print(f"seca: internal error ({type(exc).__name__}): {msg} "
              f"(SECA_DEBUG=1 shows the traceback)", file=sys.stderr)
        return 1


def _is_user_error(exc: Exception) -> bool:
    """Bad input (files, parameters, bags, CAN logs) rather than a bug of ours."""
    kinds: tuple[type, ...] = (CommandError, ValueError, OSError, LookupError)
    try:
        from seca_ros.io.bag import BagError

        kinds += (BagError,)
    except ImportError:
        pass
    return isinstance(exc, kinds)


if __name__ == "__main__":
    sys.exit(main())
