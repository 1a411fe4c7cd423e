"""Run :func:`~seca_ros.campaign.task.analyze_bag` over many bags: on local worker
processes (``--workers N``, default all cores) or on a Dask distributed cluster
(``--scheduler tcp://HOST:PORT``). Either way the task function and its inputs are the
same, so the results are identical; only where it runs differs.

Local workers come from a ``forkserver`` that has already imported the analysis
modules (:data:`WORKER_PRELOAD`): a worker starts without re-importing them, and never
imports rclpy (the server is a fresh interpreter, not a fork of this process). Each
worker loads the compiled kernels from numba's cache at its first bag.
"""

from __future__ import annotations

import os
import socket
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from seca_ros.campaign.task import FAILED, BagOptions, BagResult, analyze_bag, failed_row
from seca_ros.errors import SecaError

DASK_CONNECT_TIMEOUT_S = 20.0
#: modules the local workers' forkserver imports before it forks any worker
WORKER_PRELOAD = ["seca_ros.campaign.task", "seca_ros.estimation.bank", "seca_ros.io.session",
                  "seca_ros.params", "seca_ros.report.metrics", "seca_ros.report.csv_format"]


class SchedulerError(SecaError, OSError):
    """The Dask scheduler cannot be reached (one line, exit status 2)."""


@dataclass(frozen=True)
class Job:
    """One bag of a campaign: ``label`` as the user named it, ``path`` absolute (what
    a worker on another machine opens on the shared file system)."""

    index: int
    label: str
    path: str
    report_dir: str | None
    title: str


def make_jobs(bags: list[str], out: Path, per_bag: bool) -> list[Job]:
    from seca_ros.campaign.task import report_dir_name
    from seca_ros.report.outdir import PER_BAG_DIR

    jobs = []
    for i, bag in enumerate(bags):
        rdir = (str((out / PER_BAG_DIR / report_dir_name(i, len(bags), bag)).absolute())
                if per_bag else None)
        jobs.append(Job(i, bag, os.path.abspath(bag), rdir,
                        f"seca analyze {Path(bag.rstrip('/')).name}"))
    return jobs


def run_job(job: Job, options: BagOptions) -> BagResult:
    """What a worker runs: the task function, with the worker's host noted."""
    result = analyze_bag(job.path, options, job.report_dir, job.title, job.label)
    result.worker["host"] = socket.gethostname()
    return result


def _lost(job: Job, exc: BaseException) -> BagResult:
    """A bag whose worker died or could not run it: still a row."""
    msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
    error = f"worker failed ({type(exc).__name__}): {msg}"
    return BagResult(job.label, FAILED, error=error, row=failed_row(job.label, error))


def run_local(jobs: list[Job], options: BagOptions, workers: int,
              done: Callable[[BagResult], None],
              idle: Callable[[], None] | None = None) -> list[BagResult]:
    """``workers`` local processes (1: in this process); ``done`` is called per bag as
    it finishes; ``idle`` once the bags are submitted (work of this process that can
    overlap with theirs). Results come back in job order."""
    results: list[BagResult | None] = [None] * len(jobs)
    if workers <= 1 or len(jobs) == 1:
        for job in jobs:
            results[job.index] = run_job(job, options)
            done(results[job.index])
        return results
    import multiprocessing
    from concurrent.futures import ProcessPoolExecutor, as_completed

    ctx = multiprocessing.get_context("forkserver")
    ctx.set_forkserver_preload(WORKER_PRELOAD)
    with ProcessPoolExecutor(max_workers=min(workers, len(jobs)), mp_context=ctx) as pool:
        futures = {pool.submit(run_job, job, options): job for job in jobs}
        if idle is not None:
            idle()
        for fut in as_completed(futures):
            job = futures[fut]
            try:
                res = fut.result()
            except Exception as exc:  # noqa: BLE001 - a dead worker: the bag's row says so
                res = _lost(job, exc)
            results[job.index] = res
            done(res)
    return results


def run_dask(jobs: list[Job], options: BagOptions, scheduler: str,
             done: Callable[[BagResult], None],
             idle: Callable[[], None] | None = None) -> list[BagResult]:
    """The same jobs on a Dask distributed cluster; workers need seca_ros installed and
    the bags (and, with ``--per-bag``, the output folder) on a shared file system."""
    try:
        from distributed import Client, as_completed
    except ImportError:
        raise SchedulerError("--scheduler needs dask[distributed] "
                             "(pip install -c constraints.txt 'dask[distributed]')") from None
    try:
        client = Client(scheduler, timeout=DASK_CONNECT_TIMEOUT_S, set_as_default=False)
    except (OSError, TimeoutError, ValueError) as exc:
        msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise SchedulerError(f"cannot reach the Dask scheduler at {scheduler}: {msg}") from None
    results: list[BagResult | None] = [None] * len(jobs)
    try:
        futures = {}
        for job in jobs:
            fut = client.submit(run_job, job, options, pure=False,
                                key=f"seca-analyze-{job.index}-{os.getpid()}-{id(jobs)}")
            futures[fut] = job
        if idle is not None:
            idle()
        for fut in as_completed(list(futures), loop=client.loop):
            job = futures[fut]
            try:
                res = fut.result()
            except Exception as exc:  # noqa: BLE001 - a lost worker: the bag's row says so
                res = _lost(job, exc)
            results[job.index] = res
            done(res)
    finally:
        client.close()
    return results
