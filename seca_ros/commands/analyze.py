"""``seca analyze BAG [BAG ...]``: re-run the observers over the motor-state samples of
one bag (report files in ``--out``) or of many (a campaign: ``campaign.csv``,
``engagements.csv``, ``campaign.png``; per-bag reports with ``--per-bag``).

The same :class:`~seca_ros.estimation.bank.EstimatorBank` as the live observer
node, fed in header-stamp order (the stamp is the sample time; log times order only
equal stamps): non-finite samples and stamps not after the previous one are rejected
and counted (a warning; nothing usable is exit 2), a gap longer than
``observer.gap_reset`` restarts the observers, exactly as live. Every bag goes
through :func:`seca_ros.campaign.task.analyze_bag`, whether alone, on a local
worker process or on a Dask worker.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from dataclasses import replace
from pathlib import Path

from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    TextColumn,
    TimeElapsedColumn,
    TimeRemainingColumn,
)

from seca_ros import outdir
from seca_ros import topics as T
from seca_ros.campaign import runner
from seca_ros.campaign.files import write_campaign_files
from seca_ros.campaign.runner import DASK_CONNECT_TIMEOUT_S, check_scheduler
from seca_ros.campaign.summary import print_campaign
from seca_ros.campaign.task import (
    INTERRUPTED,
    OK,
    BagOptions,
    BagResult,
    analyze_bag,
    find_bags,
)
from seca_ros.errors import CommandError
from seca_ros.inputs import check_bag_path
from seca_ros.io.bag.errors import BagError
from seca_ros.pipeline.analyze import load_kiss_state
from seca_ros.pipeline.kernels import load_kernels
from seca_ros.report.background import BackgroundFigure
from seca_ros.report.report import ESTIMATE_FILES, FORMATS, check_format
from seca_ros.report.tables import print_summary
from seca_ros.scenario.scenarios import SCENARIO_NAMES
from seca_ros.sources.registry import check_dbc

HELP = "re-run the observers over the motor-state messages of one bag or a campaign of bags"
LONG_BAG = 100_000   # samples above which progress is shown


class CampaignArgumentError(CommandError):
    """A bad combination of campaign options (one line, exit status 2)."""


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("bag", nargs="+", metavar="BAG",
                   help="rosbag2 directory, .mcap file, CAN log (.log, .asc, .blf), or a "
                        "folder holding them; more than one is a campaign")
    p.add_argument("--out", default=None,
                   help="report directory (default: <BAG>_analysis; a campaign: "
                        "<first BAG>_campaign)")
    p.add_argument("--params", action="append", default=None, metavar="FILE",
                   help="parameter file: gains and nominal model; repeatable: later files "
                        "override earlier ones key by key")
    p.add_argument("--topic", default=T.MOTOR_STATE, help="motor-state topic (%(default)s)")
    p.add_argument("--scenario", default=None, choices=SCENARIO_NAMES,
                   help="scenario the bag was recorded on: its contact and engagement times "
                        "define the metric windows where the bag has no truth")
    p.add_argument("--kiss-state", default=None, metavar="FILE",
                   help="start the fused estimator from this kiss-point state file (the "
                        "observer's fusion.state_file); default: the configured x_kiss")
    p.add_argument("--dbc", default=None, metavar="FILE",
                   help="CAN logs: DBC of the motor controller (default: config/seca_motor.dbc)")
    p.add_argument("--format", default="csv", choices=FORMATS, dest="fmt",
                   help="estimates file: estimates.csv or estimates.parquet (%(default)s)")
    p.add_argument("--per-bag", action="store_true",
                   help="campaign: also write each bag's report files in DIR/bags/<n>_<stem>/")
    where = p.add_mutually_exclusive_group()
    where.add_argument("--workers", type=int, default=None, metavar="N",
                       help="campaign: local worker processes (default: all cores)")
    where.add_argument("--scheduler", default=None, metavar="tcp://HOST:PORT",
                       help="campaign: run the bags on this Dask distributed scheduler")
    p.add_argument("--scheduler-timeout", type=float, default=None, metavar="S",
                   help="with --scheduler: seconds the scheduler has to answer as a Dask "
                        "scheduler (default 20)")
    outdir.add_overwrite_argument(p)


def run(args: argparse.Namespace) -> int:
    t_start = time.perf_counter()
    check_format(args.fmt)
    if args.kiss_state:
        load_kiss_state(args.kiss_state)          # one line now, not once per bag
    if args.dbc:
        check_dbc(args.dbc)                       # a bad DBC: one line now, not once per log
    if args.workers is not None and args.workers < 1:
        raise CampaignArgumentError(f"--workers {args.workers}: must be at least 1")
    if args.scheduler is None and args.scheduler_timeout is not None:
        raise CampaignArgumentError("--scheduler-timeout needs --scheduler")
    if args.scheduler is not None:           # a bad address: refused before anything else
        if args.scheduler_timeout is None:
            args.scheduler_timeout = DASK_CONNECT_TIMEOUT_S
        check_scheduler(args.scheduler, args.scheduler_timeout)
    options = BagOptions(params_file=tuple(args.params) if args.params else None,
                         topic=args.topic, scenario=args.scenario,
                         kiss_state=args.kiss_state, fmt=args.fmt, dbc=args.dbc)
    bags = find_bags(args.bag)
    if len(bags) == 1:
        return _single(bags[0], args, options, t_start)
    return _campaign(bags, args, options, t_start)


def _single(bag: str, args: argparse.Namespace, options: BagOptions, t_start: float) -> int:
    if not Path(bag).exists():    # a mistyped path: told before any work (as the reader says)
        raise BagError(f"no such bag: {bag}")
    check_bag_path(bag, "bag", BagError)      # a FIFO or a device: told now, unopened
    out = Path(args.out) if args.out else Path(bag.rstrip("/") + "_analysis")

    # A child forked before any thread (the progress bar's starts below): it imports
    # matplotlib and draws the empty figure while this process reads and estimates.
    figure = BackgroundFigure().start()
    try:
        out = outdir.prepare(out, args.overwrite)     # links resolved once
        code = _single_run(bag, out, args, options, t_start, figure)
    except BaseException:
        figure.abandon()          # bad input is told now, not after matplotlib's import
        raise
    figure.wait()
    return code


def _single_run(bag: str, out: Path, args: argparse.Namespace, options: BagOptions,
                t_start: float, figure) -> int:
    err = Console(stderr=True)
    show = err.is_terminal
    progress = Progress(TextColumn("{task.description}"), BarColumn(), TimeElapsedColumn(),
                        console=err, transient=True, disable=not show)
    with progress:
        task = progress.add_task("reading bag", total=3)
        said = []

        def tell(what: str) -> None:
            if said:
                progress.update(task, advance=1)
            said.append(what)
            progress.update(task, description=what)
            if not show and what.startswith("estimating") and int(what.split()[1]) >= LONG_BAG:
                print(f"analyzing {what.split()[1]} samples ...", file=sys.stderr)

        load_kernels(csv=args.fmt == "csv")      # numba's cache, before the first chunk
        res = analyze_bag(bag, options, report_dir=out, label=bag, progress=tell,
                          title=f"seca analyze {Path(bag.rstrip('/')).name}", figure=figure)
        progress.update(task, completed=3)
    figure.wait()                 # estimates.png is complete before the summary says so
    for w in res.warnings:
        print(f"seca: warning: {w}", file=sys.stderr)
    n = res.metrics["samples"]
    total = time.perf_counter() - t_start
    tm = res.timings
    lines = [*res.lines,
             f"wrote {out}/{ESTIMATE_FILES[args.fmt]}, estimates.png, metrics.json in "
             f"{total:.2f} s ({n / total:,.0f} samples/s; read+decode {tm['read_decode_s']:.2f} "
             f"s, estimate {tm['estimate_s']:.3f} s, report {tm['report_s']:.2f} s)"]
    print_summary(res.metrics, lines)
    return 0


def _campaign(bags: list[str], args: argparse.Namespace, options: BagOptions,
              t_start: float) -> int:
    out = Path(args.out) if args.out else Path(args.bag[0].rstrip("/") + "_campaign")
    # a scheduler that does not answer is told before --out is touched
    client = (runner.connect_dask(args.scheduler, args.scheduler_timeout) if args.scheduler
              else None)
    try:
        out = outdir.prepare(out, args.overwrite)     # links resolved once
    except BaseException:
        if client is not None:
            client.close()
        raise
    # workers (Dask ones on other machines) open these files: absolute paths
    options = replace(options, keep_going=True,
                      params_file=(tuple(os.path.abspath(p) for p in options.params_file)
                                   if options.params_file else None),
                      kiss_state=_absolute(options.kiss_state), dbc=_absolute(options.dbc))
    jobs = runner.make_jobs(bags, out, args.per_bag)
    workers = args.workers or os.cpu_count() or 1
    err = Console(stderr=True)
    where = (f"Dask scheduler {args.scheduler}" if args.scheduler
             else f"{min(workers, len(jobs))} local worker process"
                  f"{'es' if min(workers, len(jobs)) > 1 else ''}")
    with _CampaignProgress(err, len(jobs), where) as progress:
        if client is not None:
            results = runner.run_dask(jobs, options, client, progress.done,
                                      idle=_import_matplotlib)
        else:
            results = runner.run_local(jobs, options, workers, progress.done,
                                       idle=_import_matplotlib)
        stopped = [r for r in results if r.status == INTERRUPTED]
        progress.status("writing campaign.csv, engagements.csv"
                        + ("" if stopped else ", campaign.png"))
        write_campaign_files(out, results, f"seca analyze: campaign of {len(results)} bags",
                             plot=not stopped)
    if stopped:      # Ctrl-C: the finished bags' rows are kept, nothing more is said
        print(f"seca: interrupted: {len(results) - len(stopped)} of {len(results)} bags "
              f"finished; wrote {out}/campaign.csv, engagements.csv", file=sys.stderr)
        return 130
    failed = [r for r in results if r.status != OK]
    for r in results:
        for w in r.warnings:
            print(f"seca: warning: {r.bag}: {w}", file=sys.stderr)
    for r in failed:
        print(f"seca: error: {r.bag}: {r.error}", file=sys.stderr)
    total = time.perf_counter() - t_start
    samples = sum(r.row.get("samples") or 0 for r in results)
    lines = [f"{len(results) - len(failed)} of {len(results)} bags analyzed on {where}; "
             f"{samples:,} samples in {total:.2f} s ({samples / total:,.0f} samples/s aggregate)",
             f"wrote {out}/campaign.csv, engagements.csv, campaign.png"
             + (f", bags/ ({len(results) - len(failed)} report folders)" if args.per_bag
                else "")]
    print_campaign(results, lines)
    return 2 if failed else 0


def _absolute(path: str | None) -> str | None:
    return None if path is None else os.path.abspath(path)


def _import_matplotlib() -> None:
    """campaign.png's modules, imported while the workers analyze the bags."""
    from matplotlib import figure  # noqa: F401
    from matplotlib.backends import backend_agg  # noqa: F401


class _CampaignProgress:
    """A rich progress bar on stderr when it is a terminal; else one plain line per bag."""

    def __init__(self, console, total: int, where: str) -> None:
        self.console, self.total, self.count = console, total, 0
        self.live = console.is_terminal
        self.progress = Progress(TextColumn("{task.description}"), BarColumn(),
                                 MofNCompleteColumn(), TimeElapsedColumn(),
                                 TimeRemainingColumn(), console=console, transient=True,
                                 disable=not self.live)
        self.task = self.progress.add_task(f"analyzing {total} bags on {where}", total=total)
        if not self.live:
            print(f"analyzing {total} bags on {where} ...", file=sys.stderr, flush=True)

    def __enter__(self) -> _CampaignProgress:
        self.progress.__enter__()
        return self

    def __exit__(self, *exc: object) -> None:
        self.progress.__exit__(*exc)

    def done(self, res: BagResult) -> None:
        self.count += 1
        what = (f"{res.row.get('samples'):,} samples" if res.status == OK
                else f"failed: {res.error}")
        if self.live:
            self.progress.update(self.task, advance=1,
                                 description=f"{Path(res.bag.rstrip('/')).name}: {what}")
        else:
            print(f"[{self.count}/{self.total}] {res.bag}: {what}", file=sys.stderr, flush=True)

    def status(self, what: str) -> None:
        if self.live:
            self.progress.update(self.task, description=what)
