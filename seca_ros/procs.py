"""Child processes of the demo, the tests and the benchmarks (no rclpy here)."""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
from pathlib import Path

_CLK_TCK = os.sysconf("SC_CLK_TCK")


def stop_process(p: subprocess.Popen, interrupt_wait_s: float = 10.0,
                 term_wait_s: float = 5.0, kill_wait_s: float = 5.0) -> int | None:
    """SIGINT (a ROS node closes cleanly), then SIGTERM, then SIGKILL, each with a
    bounded wait; returns the exit status (None only if even SIGKILL did not end it)."""
    for sig, wait in ((signal.SIGINT, interrupt_wait_s), (signal.SIGTERM, term_wait_s),
                      (signal.SIGKILL, kill_wait_s)):
        if p.poll() is not None:
            break
        p.send_signal(sig)
        with contextlib.suppress(subprocess.TimeoutExpired):
            p.wait(wait)
    return p.poll()


def cpu_seconds(pid: int) -> float:
    """User + system CPU time of a live process [s], from /proc."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / _CLK_TCK
