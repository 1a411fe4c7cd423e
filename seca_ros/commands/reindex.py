"""``seca reindex BAG``: make a bag whose recorder died whole again.

A recorder killed with SIGKILL (or a power cut) leaves MCAP files without their
summary, a split file ``metadata.yaml`` does not list yet, or no ``metadata.yaml``
at all; tools that need the summary (``rosbags``, ``ros2 bag info``) refuse them.
This rewrites each such file (and each damaged one) from every message it still
holds and writes ``metadata.yaml`` afresh from all the bag's ``.mcap`` files
(:func:`seca_ros.io.bag.reindex`). What was skipped is printed as warnings on
stderr; exit 0 while anything is readable, 2 (one line) when nothing is.
"""

from __future__ import annotations

import argparse
import sys

from seca_ros.errors import CommandError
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
        print(f"seca: warning: {warning}", file=sys.stderr)
    rewritten = ", ".join(result.rewritten) or "none (all files were complete)"
    print(
        f"{args.bag}: {result.messages} messages in {len(result.files)} file(s); "
        f"rewritten: {rewritten}; {result.lost_bytes} bytes unreadable"
    )
    if result.metadata_path is not None:
        print(f"{result.metadata_path}: written (version 9) from {', '.join(result.files)}")
    return 0
