"""The learned kiss point on disk (``fusion.state_file``): what the observer node keeps
across restarts and ``seca analyze --kiss-state FILE`` starts from.

A small YAML mapping (JSON is valid YAML)::

    kiss_point_m: 0.0015123     # x̂kiss [m of plate travel]
    engagements: 12             # contact-gate openings seen when it was written
    stamp_ns: 1765731234000000000   # the sample at which it was learned

Read as any user input (:mod:`seca_ros.inputs`: a regular file of at most 1 MiB, the
YAML limits), so a FIFO or a YAML bomb there is one line at start. Written whole or not
at all: a unique temporary name in the same folder (``mkstemp``: exclusive create, so a
link planted at any temporary name cannot redirect the write), fsync, ``os.replace``
(:func:`seca_ros.outdir.write_file_atomically`); a node killed while writing
leaves the previous state.

One writer per state file: :class:`KissStateFile` holds an advisory lock
(``fcntl.flock``) on ``.<name>.lock`` beside it while the node runs (a separate file:
the state file itself is replaced on every write, and a lock on a replaced inode would
not exclude anyone). A second observer on the same file does not get the lock; it
starts from the stored kiss point, says so in one warning and runs without
persistence, so the two never tear each other's file. The lock file stays (empty);
removing it would let a third process lock a new inode while the first still holds
the old one.
"""

from __future__ import annotations

import fcntl
import math
import os
from pathlib import Path

import yaml

from seca_ros import inputs
from seca_ros.outdir import write_file_atomically
from seca_ros.params import ParamError

# A kiss point outside this is not one of a clutch [m]: it is a corrupt file.
KISS_RANGE = (0.0, 0.1)


class KissStateError(ParamError):
    """A kiss-point state file that cannot be read or holds no valid kiss point."""


def load_kiss_state(path: str | Path, what: str = "fusion.state_file") -> float:
    """The kiss point [m] stored in ``path``; KissStateError (one line starting with
    ``what`` and the path) if it is not a regular file, cannot be read or holds no
    valid kiss point."""
    p = Path(path)
    doc = inputs.read_yaml(p, what, inputs.STATE_FILE_MAX, KissStateError,
                           invalid="not YAML/JSON")
    where = inputs.named(what, p)
    if not isinstance(doc, dict):
        raise KissStateError(f"{where}: expected a mapping with kiss_point_m (the "
                             f"observer's fusion.state_file), got {type(doc).__name__}")
    if "kiss_point_m" not in doc:
        raise KissStateError(f"{where}: no kiss_point_m")
    value = doc["kiss_point_m"]
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(
            value) or not KISS_RANGE[0] < value < KISS_RANGE[1]:
        raise KissStateError(f"{where}: kiss_point_m must be a number in "
                             f"({KISS_RANGE[0]}, {KISS_RANGE[1]}) m, got "
                             f"{inputs.clip_line(repr(value), 40)}")
    return float(value)


def save_kiss_state(path: str | Path, kiss_point_m: float, engagements: int,
                    stamp_ns: int) -> None:
    """Write the state whole or not at all (an OSError if the folder is not writable)."""
    text = yaml.safe_dump({"kiss_point_m": float(kiss_point_m), "engagements": int(engagements),
                           "stamp_ns": int(stamp_ns)}, sort_keys=False)
    write_file_atomically(path, text, overwrite=True, fsync=True)


def check_state_path(path: str | Path, what: str = "fusion.state_file") -> None:
    """A state path that exists must be a regular file (checked without opening it: a
    FIFO would block); :class:`KissStateError` with one line otherwise. A path that does
    not exist yet is fine (the first kiss point learned creates it)."""
    if os.path.lexists(path):
        inputs.check_file(path, what, KissStateError)


def lock_path(path: str | Path) -> Path:
    """``.<name>.lock`` beside the state file: what :class:`KissStateFile` locks."""
    p = Path(path)
    return p.with_name(f".{p.name}.lock")


class KissStateFile:
    """The observer's state file for one run: :meth:`load` at start, :meth:`save` on
    every new kiss point, :meth:`close` at the end. ``persistent`` is False when another
    process holds the lock (``reason`` says why): :meth:`save` then writes nothing."""

    def __init__(self, path: str | Path, what: str = "fusion.state_file") -> None:
        self.path = Path(path)
        self.what = what
        if os.path.islink(self.path):   # replaced on every write: never through a link
            raise KissStateError(f"{inputs.named(what, self.path)}: a symbolic link; give "
                                 f"the real path (the file is replaced on every write)")
        check_state_path(self.path, what)
        self._lock_fd: int | None = None
        self.persistent, self.reason = self._lock()

    def _lock(self) -> tuple[bool, str]:
        lock = lock_path(self.path)
        flags = (os.O_RDWR | os.O_CREAT | os.O_NONBLOCK | getattr(os, "O_NOFOLLOW", 0)
                 | getattr(os, "O_CLOEXEC", 0))
        try:
            fd = os.open(lock, flags, 0o644)
        except OSError as exc:
            return False, f"cannot create its lock file {lock} ({exc.strerror or exc})"
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            os.close(fd)
            return False, "another process (a second observer?) holds its lock"
        except OSError as exc:
            os.close(fd)
            return False, f"cannot lock {lock} ({exc.strerror or exc})"
        self._lock_fd = fd
        return True, ""

    def load(self) -> float | None:
        """The stored kiss point, or None if there is no file yet."""
        if not os.path.lexists(self.path):
            return None
        return load_kiss_state(self.path, self.what)

    def save(self, kiss_point_m: float, engagements: int, stamp_ns: int) -> bool:
        """Write the state if this process holds the lock; False if it does not."""
        if not self.persistent:
            return False
        save_kiss_state(self.path, kiss_point_m, engagements, stamp_ns)
        return True

    def close(self) -> None:
        fd, self._lock_fd = self._lock_fd, None
        if fd is not None:
            os.close(fd)                # releases the flock
