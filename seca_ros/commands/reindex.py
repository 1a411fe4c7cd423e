"""``seca reindex BAG``: make a bag whose recorder died whole again.

A recorder killed with SIGKILL (or a power cut) leaves MCAP files without their
summary and no ``metadata.yaml``; tools that need the summary (``rosbags``,
``ros2 bag info``) refuse them. This rewrites each such file from its readable
chunks and writes a fresh ``metadata.yaml``.
"""

from __future__ import annotations

import argparse

from seca_ros.cli import CommandError
from seca_ros.io.bag import BagError, reindex

HELP = "rebuild the MCAP summary and metadata.yaml of a bag whose recorder died"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("bag", help="rosbag2 directory or single .mcap file")


def run(args: argparse.Namespace) -> int:
    try:
        result = reindex(args.bag)
    except BagError as exc:
        raise CommandError(str(exc)) from exc
    for warning in result.warnings:
        print(f"warning: {warning}")
    rewritten = ", ".join(result.rewritten) or "none (all files were complete)"
    print(
        f"{args.bag}: {result.messages} messages in {len(result.files)} file(s); "
        f"rewritten: {rewritten}; {result.lost_bytes} bytes unreadable"
    )
    return 0
