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

import asyncio
import gc
import math
import multiprocessing
import os
import re
import signal
import socket
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from pathlib import Path

from seca_ros.campaign.task import (
    FAILED,
    INTERRUPTED,
    OK,
    BagOptions,
    BagResult,
    analyze_bag,
    failed_row,
    interrupted_row,
    report_dir_name,
)
from seca_ros.errors import SecaError, one_line
from seca_ros.outdir import PER_BAG_DIR, publish_dir, remove_tree, staged_name

DASK_CONNECT_TIMEOUT_S = 20.0          # --scheduler-timeout's default
# INTERFACES.md's synopsis: tcp://HOST:PORT only (a name, an IPv4 or a bracketed IPv6).
_SCHEDULER_ADDRESS = re.compile(r"tcp://(\[[0-9A-Fa-f:.]+\]|[A-Za-z0-9._-]+):([0-9]{1,5})")
#: modules the local workers' forkserver imports before it forks any worker
WORKER_PRELOAD = ["seca_ros.campaign.task", "seca_ros.estimation.bank", "seca_ros.io.session",
                  "seca_ros.params", "seca_ros.report.metrics", "seca_ros.report.csv_format"]


class SchedulerError(SecaError, OSError):
    """The Dask scheduler cannot be reached (one line, exit status 2)."""


def check_scheduler(address: str, timeout_s: float) -> None:
    """Refuse, before anything is touched, an address that is not ``tcp://HOST:PORT``
    (``tls://``, ``http://``, ``inproc://``, no port, ...) and a timeout that is not a
    positive number of seconds."""
    m = _SCHEDULER_ADDRESS.fullmatch(address)
    if m is None or not 0 < int(m.group(2)) < 65536:
        shown = address if len(address) <= 80 else address[:77] + "..."
        raise SchedulerError(f"--scheduler {shown!r}: not tcp://HOST:PORT (the only form "
                             f"seca supports)")
    if not (math.isfinite(timeout_s) and timeout_s > 0):
        raise SchedulerError(f"--scheduler-timeout {timeout_s}: must be a positive number "
                             f"of seconds")


async def _identity(address: str, timeout_s: float) -> dict:
    from distributed.comm import connect

    # connect's own timeout (its TCP retries, not its handshake) inside the whole one, so
    # a refused or unroutable address says so rather than "did not answer"
    comm = await connect(address, timeout=max(round(0.8 * timeout_s, 1), 0.1))
    try:
        await comm.write({"op": "identity"})
        return await comm.read()
    finally:
        comm.abort()


def probe_scheduler(address: str, timeout_s: float) -> None:
    """Ask ``address`` who it is, all of it (TCP connect, Dask's handshake, the
    ``identity`` reply) within ``timeout_s``: distributed's own connect timeout does not
    cover the handshake's read, so a server that accepts and never answers would hold
    ``Client()`` for minutes. :class:`SchedulerError` (one line) unless a Dask
    scheduler answered."""
    try:
        reply = asyncio.run(asyncio.wait_for(_identity(address, timeout_s), timeout_s))
    except TimeoutError:
        raise SchedulerError(f"the Dask scheduler at {address} did not answer within "
                             f"{timeout_s:g} s (--scheduler-timeout)") from None
    except Exception as exc:  # noqa: BLE001 - whatever a peer's bytes make the decoder raise
        why = one_line(exc)
        root = exc
        while root.__cause__ is not None:    # connect's timeout: the refusal it retried
            root = root.__cause__
        why += f" ({type(root).__name__}: {one_line(root)})" if root is not exc else ""
        why = f"{type(exc).__name__}: {why}"
        raise SchedulerError(f"cannot reach the Dask scheduler at {address}: "
                             f"{why[:200]}") from None
    if not isinstance(reply, dict) or reply.get("type") != "Scheduler":
        raise SchedulerError(f"{address} answered, but not as a Dask scheduler")


@dataclass(frozen=True)
class Job:
    """One bag of a campaign: ``label`` as the user named it, ``path`` absolute (what
    a worker on another machine opens on the shared file system); with ``--per-bag`` the
    report is written in ``partial_dir`` and renamed to ``report_dir`` once whole."""

    index: int
    label: str
    path: str
    report_dir: str | None
    title: str
    partial_dir: str | None = None


def make_jobs(bags: list[str], out: Path, per_bag: bool) -> list[Job]:
    jobs = []
    for i, bag in enumerate(bags):
        rdir = partial = None
        if per_bag:
            name = report_dir_name(i, len(bags), bag)
            rdir = str((out / PER_BAG_DIR / name).absolute())
            partial = str(staged_name(out / PER_BAG_DIR / name).absolute())
        jobs.append(Job(i, bag, os.path.abspath(bag), rdir,
                        f"seca analyze {Path(bag.rstrip('/')).name}", partial))
    return jobs


def run_job(job: Job, options: BagOptions) -> BagResult:
    """What a worker runs: the task function, with the worker's host noted; a per-bag
    report goes to the job's staged folder (renamed into place by the campaign's process,
    outdir.publish_dir, so it appears whole or not at all)."""
    result = analyze_bag(job.path, options, job.partial_dir, job.title, job.label)
    if result.status != OK and job.partial_dir is not None:
        remove_tree(Path(job.partial_dir), ignore_errors=True)
    result.worker["host"] = socket.gethostname()
    return result


def _lost(job: Job, exc: BaseException) -> BagResult:
    """A bag whose worker died or could not run it: still a row."""
    msg = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
    error = f"worker failed ({type(exc).__name__}): {msg}"
    return BagResult(job.label, FAILED, error=error, row=failed_row(job.label, error))


class _Collect:
    """The results in job order, each bag's per-bag folder published as it arrives; on
    Ctrl-C the bags without a result become ``interrupted`` rows and their partial
    folders are removed."""

    def __init__(self, jobs: list[Job], done: Callable[[BagResult], None]) -> None:
        self.jobs, self.done = jobs, done
        self.results: list[BagResult | None] = [None] * len(jobs)

    def __call__(self, job: Job, res: BagResult) -> None:
        if self.results[job.index] is not None:
            return
        if job.partial_dir is not None:
            if res.status == OK:
                publish_dir(Path(job.partial_dir), Path(job.report_dir))
                res.report_dir = job.report_dir
            else:                          # its worker died while writing it
                remove_tree(Path(job.partial_dir), ignore_errors=True)
        self.results[job.index] = res
        self.done(res)

    def interrupted(self) -> list[BagResult]:
        for job in self.jobs:
            if self.results[job.index] is None:
                if job.partial_dir is not None:
                    remove_tree(Path(job.partial_dir), ignore_errors=True)
                self.results[job.index] = BagResult(job.label, INTERRUPTED,
                                                    row=interrupted_row(job.label))
        return self.results


def run_local(jobs: list[Job], options: BagOptions, workers: int,
              done: Callable[[BagResult], None],
              idle: Callable[[], None] | None = None) -> list[BagResult]:
    """``workers`` local processes (1: in this process); ``done`` is called per bag as
    it finishes; ``idle`` once the bags are submitted (work of this process that can
    overlap with theirs). Results come back in job order. Ctrl-C stops the workers at
    once; the bags not finished by then are ``interrupted`` results."""
    collect = _Collect(jobs, done)
    try:
        if workers <= 1 or len(jobs) == 1:
            for job in jobs:
                collect(job, run_job(job, options))
        elif _run_pool(jobs, options, workers, collect, idle):
            # The broken pool's queues sit in reference cycles (the futures' exceptions);
            # collected now, their named semaphores are released, not reported leaked.
            gc.collect()
            return collect.interrupted()
    except KeyboardInterrupt:
        return collect.interrupted()
    return collect.results


def _worker_start(pids) -> None:
    """A pool worker's start: Ctrl-C at a terminal reaches the whole process group, and
    the campaign's process decides (it stops the workers itself); it learns our pid."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    pids.put(os.getpid())


def _run_pool(jobs: list[Job], options: BagOptions, workers: int, collect: _Collect,
              idle: Callable[[], None] | None) -> bool:
    """The jobs on a pool of ``workers``; True if Ctrl-C stopped it."""
    ctx = multiprocessing.get_context("forkserver")
    ctx.set_forkserver_preload(WORKER_PRELOAD)
    pids = ctx.SimpleQueue()
    pool = ProcessPoolExecutor(max_workers=min(workers, len(jobs)), mp_context=ctx,
                               initializer=_worker_start, initargs=(pids,))
    futures = {}
    try:
        futures = {pool.submit(run_job, job, options): job for job in jobs}
        if idle is not None:
            idle()
        for fut in as_completed(futures):
            job = futures[fut]
            try:
                res = fut.result()
            except Exception as exc:  # noqa: BLE001 - a dead worker: the bag's row says so
                res = _lost(job, exc)
            collect(job, res)
    except KeyboardInterrupt:
        # No new bag starts, the running ones are stopped now (a bag is one compiled loop
        # that cannot be asked to stop), and what finished meanwhile is kept.
        pool.shutdown(wait=False, cancel_futures=True)
        while not pids.empty():
            try:
                os.kill(pids.get(), signal.SIGTERM)
            except ProcessLookupError:
                pass                   # it had ended already
        pool.shutdown(wait=True)
        for fut, job in futures.items():
            if fut.done() and not fut.cancelled() and fut.exception() is None:
                collect(job, fut.result())
        # returned, not raised: a traceback would keep the pool's queues (their named
        # semaphores) alive to the process's end
        return True
    finally:
        pool.shutdown(wait=True)
        pids.close()          # its semaphore, else reported leaked at exit after a kill
    return False


def connect_dask(scheduler: str, timeout_s: float = DASK_CONNECT_TIMEOUT_S):
    """A ``distributed.Client`` of the scheduler at ``scheduler``, which answered as one
    within ``timeout_s``; :class:`SchedulerError` (one line) otherwise."""
    check_scheduler(scheduler, timeout_s)
    try:
        from distributed import Client
    except ImportError:
        raise SchedulerError("--scheduler needs dask[distributed] "
                             "(pip install -c constraints.txt 'dask[distributed]')") from None
    t0 = time.monotonic()
    probe_scheduler(scheduler, timeout_s)
    left = max(timeout_s - (time.monotonic() - t0), 1.0)
    try:
        return Client(scheduler, timeout=left, set_as_default=False)
    except (OSError, TimeoutError, ValueError) as exc:
        raise SchedulerError(f"cannot reach the Dask scheduler at {scheduler}: "
                             f"{one_line(exc)[:160]}") from None


def run_dask(jobs: list[Job], options: BagOptions, scheduler,
             done: Callable[[BagResult], None],
             idle: Callable[[], None] | None = None) -> list[BagResult]:
    """The same jobs on a Dask distributed cluster (``scheduler``: a client of
    :func:`connect_dask`, closed here, or its address); workers need seca_ros installed
    and the bags (and, with ``--per-bag``, the output folder) on a shared file system."""
    import distributed  # an optional dependency, present once connect_dask has run

    client = connect_dask(scheduler) if isinstance(scheduler, str) else scheduler
    collect = _Collect(jobs, done)
    futures = {}
    try:
        for job in jobs:
            fut = client.submit(run_job, job, options, pure=False,
                                key=f"seca-analyze-{job.index}-{os.getpid()}-{id(jobs)}")
            futures[fut] = job
        if idle is not None:
            idle()
        for fut in distributed.as_completed(list(futures), loop=client.loop):
            job = futures[fut]
            try:
                res = fut.result()
            except Exception as exc:  # noqa: BLE001 - a lost worker: the bag's row says so
                res = _lost(job, exc)
            collect(job, res)
    except KeyboardInterrupt:
        # Dask cancels the bags not started; one already running on a worker thread
        # runs to its end there, and its result is dropped.
        client.cancel([f for f in futures if not f.done()], force=True)
        for fut, job in futures.items():
            if fut.status == "finished":
                collect(job, fut.result())
        return collect.interrupted()
    finally:
        client.close()
    return collect.results
