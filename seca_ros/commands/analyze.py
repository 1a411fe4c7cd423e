"""``seca analyze BAG``: re-run both observers over a bag's motor-state samples.

The same :class:`~seca_ros.estimation.bank.EstimatorBank` as the live observer
node, fed in the bag's (log-time) order: non-finite samples and stamps not after
the previous one are rejected and counted, a gap longer than
``observer.gap_reset`` restarts the observers, exactly as live.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np
from rich.console import Console
from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

from seca_ros import topics as T
from seca_ros.estimation.bank import EstimatorBank
from seca_ros.params import load_params
from seca_ros.report.fusion_metrics import fused_fields
from seca_ros.report.metrics import EstimateSeries, ReportMeta
from seca_ros.report.report import write_report
from seca_ros.report.tables import print_summary
from seca_ros.scenario.scenarios import SCENARIO_NAMES, get_scenario

HELP = "re-run both observers over the motor-state messages of a bag and write the report"
LONG_BAG = 100_000   # samples above which progress is shown


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("bag", help="rosbag2 directory or single .mcap file")
    p.add_argument("--out", default=None, help="report directory (default: <bag>_analysis)")
    p.add_argument("--params", default=None, help="parameter file: gains and nominal model")
    p.add_argument("--topic", default=T.MOTOR_STATE, help="motor-state topic (%(default)s)")
    p.add_argument("--scenario", default=None, choices=SCENARIO_NAMES,
                   help="scenario the bag was recorded on: its contact and engagement times "
                        "define the metric windows where the bag has no truth")


def analyze(bag: str | Path, params_file: str | None = None, topic: str = T.MOTOR_STATE,
            progress: Progress | None = None):
    """(run data, batch estimates, series, params, timings) of a bag."""
    from seca_ros.io.session import read_run

    params = load_params(params_file)
    timings = {}
    t0 = time.perf_counter()
    task = progress.add_task("reading bag", total=3) if progress else None
    run = read_run(bag, topic)
    timings["read_decode_s"] = time.perf_counter() - t0
    if progress:
        progress.update(task, advance=1, description=f"estimating {len(run.stamps_ns)} samples")
    t1 = time.perf_counter()
    bank = EstimatorBank(params)
    est = bank.run_batch(run.stamps_ns, run.theta_m, run.omega_m, run.u_volts)
    timings["estimate_s"] = time.perf_counter() - t1
    if progress:
        progress.update(task, advance=1, description="writing report")
    t_rel = (run.stamps_ns - run.stamps_ns[0]) * 1e-9
    series = EstimateSeries(t_rel, run.theta_m, run.omega_m, run.u_volts, est.rise_load,
                            est.pi_load, est.rise_clutch, est.pi_clutch, run.get("truth_load"),
                            run.get("truth_clutch"), run.get("truth_normal_force"),
                            **fused_fields(est, params, run.get("truth_clutch"),
                                           run.get("truth_normal_force"),
                                           run.get("truth_kiss")))
    return run, est, series, params, timings, task


def run(args: argparse.Namespace) -> int:
    t_start = time.perf_counter()
    err = Console(stderr=True)
    show = err.is_terminal
    progress = Progress(TextColumn("{task.description}"), BarColumn(), TimeElapsedColumn(),
                        console=err, transient=True, disable=not show)
    with progress:
        run_data, est, series, params, timings, task = analyze(args.bag, args.params, args.topic,
                                                               progress)
        if len(run_data.stamps_ns) >= LONG_BAG and not show:
            print(f"analyzing {len(run_data.stamps_ns)} samples ...", file=sys.stderr)
        t_c = t_e = None
        name = None
        if args.scenario:
            sc = get_scenario(args.scenario, params)
            name, t_c, t_e = sc.name, sc.t_contact, sc.t_engaged
        elif series.has_truth:
            # a bag with truth but no scenario named: the shipped timing
            t_c, t_e = params.scenario.t_contact, params.scenario.t_engaged
        t2 = time.perf_counter()
        out = Path(args.out) if args.out else Path(str(Path(args.bag)).rstrip("/") + "_analysis")
        metrics = write_report(out, series, ReportMeta(name, t_c, t_e),
                               title=f"seca analyze {Path(args.bag).name}")
        timings["report_s"] = time.perf_counter() - t2
        if task is not None:
            progress.update(task, advance=1)
    for w in run_data.warnings:
        print(f"seca: warning: {w}", file=sys.stderr)
    n = len(run_data.stamps_ns)
    counts = est.counts
    lines = [
        f"{n} samples from {args.topic}: {counts['nonfinite']} non-finite and "
        f"{counts['out_of_order']} out-of-order/duplicate rejected, {counts['resets']} gap "
        f"resets, {run_data.invalid} messages without joint '{T.MOTOR_JOINT}'",
    ]
    live = [k for k in ("rise_load", "pi_load") if run_data.get(k) is not None]
    for key in live:
        rec = run_data.get(key)
        mine = getattr(est, key)
        both = np.isfinite(rec) & np.isfinite(mine)
        if both.any():
            lines.append(f"recorded live {key} vs re-estimated: max |diff| "
                         f"{np.max(np.abs(rec[both] - mine[both])):.3g} over {int(both.sum())} "
                         f"samples")
    total = time.perf_counter() - t_start
    lines.append(f"wrote {out}/estimates.csv, estimates.png, metrics.json in {total:.2f} s "
                 f"({n / total:,.0f} samples/s; read+decode {timings['read_decode_s']:.2f} s, "
                 f"estimate {timings['estimate_s']:.3f} s, report {timings['report_s']:.2f} s)")
    print_summary(metrics, lines)
    return 0
