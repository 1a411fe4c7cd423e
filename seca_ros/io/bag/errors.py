"""The bag package's errors: one base class, so callers tell bad input from a bug."""

from __future__ import annotations

from seca_ros.errors import SecaError


class BagError(SecaError):
    """Unusable bag or bad use of the API; ``str()`` is one line. Bad input
    (:class:`seca_ros.errors.SecaError`): one line and exit 2 in the CLI and the nodes."""


class BagWriteError(BagError):
    """Writing failed; the chunks written before the failure stay readable."""


class DiskFullError(BagWriteError):
    """The file system is full (ENOSPC)."""
