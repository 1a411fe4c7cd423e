"""The bag package's errors: one base class, so callers tell bad input from a bug."""

from __future__ import annotations


class BagError(Exception):
    """Unusable bag or bad use of the API; ``str()`` is one line."""


class BagWriteError(BagError):
    """Writing failed; the chunks written before the failure stay readable."""


class DiskFullError(BagWriteError):
    """The file system is full (ENOSPC)."""
