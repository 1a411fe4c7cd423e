"""Ctrl-C to a running campaign, as a user at a terminal gives it: the one procedure the
local-worker and the Dask tests share."""

from __future__ import annotations

import signal
import subprocess
import time
from dataclasses import dataclass


@dataclass
class Interrupted:
    returncode: int | None    # None: the first bag never finished
    seconds: float            # from SIGINT to the process's end
    seen: str                 # stderr up to the first finished bag
    rest: str                 # stderr after it


def interrupt_after_first_bag(cmd: list[str], timeout: float = 60.0) -> Interrupted:
    """Run ``cmd`` (a ``seca analyze`` campaign), send SIGINT as soon as its progress
    line of the first finished bag (``[1/``) appears, and wait for its end."""
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    seen, t_sig = [], None
    try:
        for line in p.stderr:                       # one plain line per finished bag
            seen.append(line)
            if line.startswith("[1/"):
                t_sig = time.monotonic()
                p.send_signal(signal.SIGINT)
                break
        rest = p.stderr.read()
        rc = p.wait(timeout=timeout)
        t_exit = time.monotonic()
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    if t_sig is None:
        return Interrupted(None, 0.0, "".join(seen), rest)
    return Interrupted(rc, t_exit - t_sig, "".join(seen), rest)
