"""estimates.png rendered by a forked child while this process does the numerics.

Importing matplotlib and rendering the figure cost about as much as everything else of a
short ``seca simulate`` or ``seca analyze``, and all of it is single-threaded Python. A
child forked at the start of the command (before numba or any thread exists, so the fork
is cheap and safe) imports matplotlib on the second core and draws the empty figure's
axes while the parent imports numba, simulates and estimates, until the data is there; it
then receives the decimated lines (a few hundred kB) over a pipe and renders them into
that figure (the same PNG, byte for byte, as a fresh one). Where ``fork`` is not
available, or the child fails, the parent renders the figure itself, so the report never
depends on it.

``start(prefetch=fn)`` has the child first run ``fn()`` (``seca analyze``: read the bag)
and send its result back (its arrays through an unlinked temporary file), so that reading
overlaps with the parent's numba start-up; a prefetch that fails sends nothing, and the
parent simply does the work itself (and meets the error there, as it would have).
``abandon()`` stops the child when the command fails first.
"""

from __future__ import annotations

import contextlib
import os
import pickle
import select
import signal
import sys
import tempfile
import threading
from pathlib import Path

from seca_ros.report.report import empty_figure, render_plot, warm_up

_PIPE_BYTES = 1 << 20   # Linux's default limit for an unprivileged process (pipe-max-size)


class BackgroundFigure:
    """``start()`` early; ``render(path, data)`` once the data is there; ``wait()``."""

    def __init__(self) -> None:
        self.pid: int | None = None
        self._w: int | None = None
        self._back: int | None = None
        self._pending: tuple[Path, dict] | None = None
        self._sender: threading.Thread | None = None
        self._send_failed = False
        self._spool = None

    def start(self, prefetch=None) -> BackgroundFigure:
        # fork only from a single-threaded process: a lock held by another thread would
        # stay locked in the child forever
        if not hasattr(os, "fork") or threading.active_count() > 1:
            return self
        # with SIGCHLD ignored (inherited) the child is reaped by the kernel and its exit
        # status is lost: no child then, this process does everything itself
        if getattr(signal, "SIGCHLD", None) and signal.getsignal(signal.SIGCHLD) == signal.SIG_IGN:
            return self
        # the prefetched arrays go through an unlinked temporary file (a page-cache copy,
        # no pipe round trips, no unpickling copy); the pipe says where they are. No
        # usable temporary folder: the child only draws, this process reads.
        spool = None
        if prefetch is not None:
            try:
                spool = tempfile.TemporaryFile()
            except OSError:
                prefetch = None
        r, w = os.pipe()
        # The figure's lines (0.3-0.5 MB) then fit the pipe at once: with the default
        # 64 kB the sender thread blocked on every 64 kB and waited for the GIL each time
        # while this process wrote the CSV and the bag (0.05 s before the child had them).
        with contextlib.suppress(ImportError, AttributeError, OSError):   # Linux only
            import fcntl

            fcntl.fcntl(w, fcntl.F_SETPIPE_SZ, _PIPE_BYTES)
        back_r, back_w = os.pipe() if prefetch is not None else (None, None)
        sys.stdout.flush()
        sys.stderr.flush()
        pid = os.fork()
        if pid == 0:                                   # the child: never returns
            os.close(w)
            if back_r is not None:
                os.close(back_r)
            _child(r, prefetch, back_w, spool)
        os.close(r)
        if back_w is not None:
            os.close(back_w)
        self.pid, self._w, self._back, self._spool = pid, w, back_r, spool
        return self

    def prefetched(self):
        """(True, what ``prefetch`` returned) once the child sent it; (False, None) if it
        failed or there is no child: do the work yourself."""
        if self._back is None:
            return False, None
        back, self._back = self._back, None           # closed below, whatever happens
        spool, self._spool = self._spool, None
        try:
            with os.fdopen(back, "rb") as fh:
                header = fh.read()
            if not header:
                return False, None
            places = pickle.loads(header)              # (offset, size): pickle, buffers
            data = bytearray(places[-1][0] + places[-1][1])
            view = memoryview(data)
            done = 0
            while done < len(data):                    # one read returns at most 2 GiB
                n = os.preadv(spool.fileno(), [view[done:]], done)
                if n <= 0:
                    return False, None
                done += n
            parts = [view[at:at + n] for at, n in places]
            # numpy arrays come back as views of ``data``: writable, aligned, not copied
            return True, pickle.loads(parts[0], buffers=parts[1:])
        except Exception:  # noqa: BLE001 - a torn message: do the work here instead
            return False, None
        finally:
            spool.close()

    def render(self, path: Path, data: dict) -> bool:
        """Hand the figure to the child; False if there is none (render it yourself).

        The lines go down the pipe from a thread: the child may still be drawing its
        empty figure, and this process has the CSV and the bag to write meanwhile."""
        if self._w is None:
            return False
        payload = pickle.dumps((str(path), data), protocol=pickle.HIGHEST_PROTOCOL)
        fd, self._w = self._w, None
        self._pending = (Path(path), data)
        self._sender = threading.Thread(target=self._send, args=(fd, payload),
                                        name="seca-figure-pipe", daemon=True)
        self._sender.start()
        return True

    def _send(self, fd: int, payload: bytes) -> None:
        try:
            with os.fdopen(fd, "wb") as fh:
                fh.write(payload)
        except OSError:              # the child is gone: wait() renders it here
            self._send_failed = True

    def abandon(self) -> None:
        """The command failed: stop the child at once, unless it is drawing a figure it
        was given (a half-written PNG is worse than the wait); nothing is drawn here."""
        if self.pid is not None and self._pending is None:
            try:
                os.kill(self.pid, signal.SIGKILL)
                os.waitpid(self.pid, 0)
            except (ProcessLookupError, ChildProcessError):
                pass
            self.pid = None
        self._pending = None
        self.wait()                                    # closes what is left open

    def wait(self) -> None:
        """Wait for the child; if it failed, render the figure here after all."""
        if self._back is not None:                     # prefetch never collected
            os.close(self._back)
            self._back = None
        if self._spool is not None:
            self._spool.close()
            self._spool = None
        if self._w is not None:                        # never used: let the child go
            os.close(self._w)
            self._w = None
        if self._sender is not None:
            self._sender.join()
            self._sender = None
        if self.pid is None:
            return
        try:
            _pid, status = os.waitpid(self.pid, 0)
            failed = os.waitstatus_to_exitcode(status) != 0 or self._send_failed
        except ChildProcessError:                      # reaped elsewhere: status unknown
            failed = True
        self.pid = None
        pending, self._pending = self._pending, None
        if pending is not None and failed:
            render_plot(*pending)


_ALIGN = 64          # each buffer at a multiple of this from the start: aligned arrays


def _spool_out(value, fd: int) -> bytes:
    """Write ``value`` to ``fd`` as a protocol-5 pickle followed by its buffers (the
    arrays' memory, not copied into the pickle), each at an aligned offset; returns the
    pickled list of (offset, size)."""
    buffers: list[pickle.PickleBuffer] = []
    head = pickle.dumps(value, protocol=5, buffer_callback=buffers.append)
    places = []
    at = 0
    for part in [memoryview(head), *(b.raw() for b in buffers)]:
        at = -(-at // _ALIGN) * _ALIGN
        done = 0
        while done < part.nbytes:
            done += os.pwrite(fd, part[done:], at + done)
        places.append((at, part.nbytes))
        at += part.nbytes
    return pickle.dumps(places)


def _child(r: int, prefetch=None, back: int | None = None, spool=None) -> None:
    code = 1
    try:
        # nothing of the child's may reach the user, nor hold their pipes open
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, 1)
        os.dup2(devnull, 2)
        if back is not None:
            try:
                header = _spool_out(prefetch(), spool.fileno())
            except Exception:  # noqa: BLE001 - the parent does it and meets the error
                header = b""
            spool.close()
            with os.fdopen(back, "wb") as fh:
                fh.write(header)
        # the child's whole point: matplotlib imported, and the empty figure's axes drawn
        # (ticks, fonts, mathtext: a third of a render), while the parent computes; the
        # data then only adds the lines. The head start stops when the data is there.
        empty = empty_figure(fused=True)
        warm_up(empty, stop=lambda: bool(select.select([r], [], [], 0)[0]))
        with os.fdopen(r, "rb") as fh:
            payload = fh.read()
        if payload:                                    # empty: the parent needs no figure
            path, data = pickle.loads(payload)
            render_plot(Path(path), data, empty)
        code = 0
    except BaseException:  # noqa: BLE001 - the parent renders it instead
        code = 1
    finally:
        os._exit(code)
