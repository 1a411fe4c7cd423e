"""``seca can-decode LOG [--out BAG] [--dbc FILE] [--params FILE]``: a CAN log of the
rig (candump ``.log``, Vector ``.asc``, ``.blf``) through the bridge's own decoder
into a rosbag2 bag with ``/seca/motor/state``, plus one ``/diagnostics`` message at
the end carrying the decoder's counts (also printed), so ``seca analyze`` can run the
observers over a recorded drive exactly as over a live one."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from seca_ros import outdir
from seca_ros import topics as T
from seca_ros.errors import CanLogError, CommandError, SecaError, one_line
from seca_ros.inputs import check_file
from seca_ros.io import can_diag
from seca_ros.io.bag import BagError, BagWriter
from seca_ros.io.can_log_report import LOG_SUFFIXES, LogReport
from seca_ros.io.cdr import encode_diagnostic_array, encode_joint_state
from seca_ros.params import load_params
from seca_ros.sources.can import CanLogSource

HELP = ("decode a CAN log (candump .log, Vector .asc, .blf) into a bag with "
        "/seca/motor/state")

MOTOR_STATE = T.MOTOR_STATE
DIAGNOSTICS = T.DIAGNOSTICS
JOINT_STATE = T.JOINT_STATE
DIAGNOSTIC_ARRAY = T.DIAGNOSTIC_ARRAY
MOTOR_JOINT = (T.MOTOR_JOINT,)
MOTOR_FRAME = T.MOTOR_FRAME
STATUS_NAME = "seca can-decode: CAN motor frames"


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("log", metavar="LOG", type=Path,
                        help="CAN log: candump .log, Vector .asc or .blf")
    parser.add_argument("--out", metavar="BAG", type=Path, default=None,
                        help="bag directory to create (default: <log stem>_bag next to LOG)")
    parser.add_argument("--dbc", metavar="FILE", type=Path, default=None,
                        help="DBC of the motor controller (default: config/seca_motor.dbc)")
    parser.add_argument("--params", metavar="FILE", type=Path, default=None,
                        help="parameter file for sensor.encoder_counts and sample_period "
                             "(default: config/seca_params.yaml)")
    outdir.add_overwrite_argument(parser)


def run(args: argparse.Namespace) -> int:
    log: Path = args.log
    if not log.exists():
        raise CommandError(f"no such CAN log: {log}")
    check_file(log, "CAN log", CommandError)   # a FIFO or a device: refused unopened
    if log.suffix.lower() not in LOG_SUFFIXES:
        raise CommandError(f"{log}: unknown CAN log format {log.suffix!r} "
                           f"(expected one of {', '.join(LOG_SUFFIXES)})")
    source = CanLogSource(log, sensor=load_params(args.params).sensor, dbc=args.dbc)
    decoder, report = source.decoder, source.report
    out: Path = args.out if args.out is not None else log.with_name(f"{log.stem}_bag")
    try:
        # an existing bag: refused unless --overwrite; links resolved once
        out = outdir.prepare_bag(out, args.overwrite)
    except outdir.OutputExistsError as exc:
        raise CommandError(str(exc)) from None
    existed = out.exists()
    try:
        writer = BagWriter(out, compression="zstd")
    except BagError as exc:
        raise CommandError(str(exc)) from None
    last_ns = 0
    try:
        motor = writer.add_topic(MOTOR_STATE, JOINT_STATE)
        diagnostics = writer.add_topic(DIAGNOSTICS, DIAGNOSTIC_ARRAY)
        for s in source:
            last_ns = s.stamp_ns
            writer.write(motor, s.stamp_ns, encode_joint_state(
                s.stamp_ns, MOTOR_FRAME, MOTOR_JOINT, (s.theta_m,), (s.omega_m,),
                (s.u_volts,)))
        counts = decoder.counts
        if counts["samples"]:
            writer.write(diagnostics, last_ns, encode_diagnostic_array(
                last_ns, [_summary_status(counts, report)]))
        writer.close()
    except BaseException as exc:
        # no half-written bag is left behind, whatever stopped us; only bad input
        # becomes one line, a bug keeps its traceback
        writer.close()
        if not existed:
            outdir.remove_tree(out, ignore_errors=True)
        if isinstance(exc, SecaError):
            raise
        if isinstance(exc, OSError):
            raise CanLogError(f"{log}: cannot read CAN log: {one_line(exc)}") from None
        raise
    summary = can_diag.summary_line(counts, report.bad_lines, report.bad_blocks)
    if not counts["samples"]:
        if not existed:
            outdir.remove_tree(out, ignore_errors=True)
        raise CommandError(source.no_samples())
    for warning in report.warnings:
        print(f"seca: warning: {warning}", file=sys.stderr)
    print(f"{log}: {summary}")
    print(f"wrote {out} ({counts['samples']} messages on {MOTOR_STATE}, summary on "
          f"{DIAGNOSTICS})")
    return 0


def _summary_status(counts: dict[str, int], report: LogReport) -> can_diag.DiagStatus:
    rejected = can_diag.rejected_frames(counts)
    damaged = report.damaged
    level = can_diag.WARN if rejected or counts["lost_samples"] or damaged else can_diag.OK
    message = "ok" if level == can_diag.OK else (
        f"{rejected} frames rejected, {counts['lost_samples']} samples lost"
        + (f", {report.bad_lines} bad lines, {report.bad_blocks} bad blocks skipped"
           if damaged else ""))
    values = can_diag.decoder_values(counts) + [("bad_lines", str(report.bad_lines)),
                                                ("bad_blocks", str(report.bad_blocks))]
    return can_diag.DiagStatus(level, STATUS_NAME, message, f"log:{report.path.name}",
                               tuple(values))
