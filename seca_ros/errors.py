"""The error tree of seca_ros: every *bad input* is a :class:`SecaError`.

The ``seca`` command and the nodes decide by this class alone (as python-can does
with ``can.exceptions.CanError``): a :class:`SecaError` is the user's input being
wrong (a parameter, a file, a bag, a CAN log, an output folder) and ends with one
line naming the key, file or line, exit status 2; any other exception is a bug of
ours and ends with its full traceback, exit status 1. ``str()`` of every error
here is one line.

::

    SecaError
    ├── ParamError         a parameter value, key or parameter file (ValueError too)
    │   ├── ScenarioError  an unknown scenario name
    │   └── KissStateError a kiss-point state file that cannot be used (estimation.kiss_state)
    ├── BagError           an unusable bag or a bag that cannot be written (io.bag.errors)
    │   ├── BagWriteError ── DiskFullError
    │   └── RunDataError   a readable bag without the data a run needs (io.session)
    │       └── NothingUsableError   no motor-state sample the estimator accepts
    ├── CdrError           a malformed or unsupported CDR payload (io.cdr; ValueError too)
    ├── MessageDefinitionError  a .msg definition not found or unparsable (io.msgdefs;
    │                      LookupError too)
    ├── CanLogError        a CAN log that cannot be read (ValueError too)
    ├── CanConfigError     a DBC file or CAN interface that cannot be used (ValueError too)
    ├── InputError         user input that is not a regular file, too large or a YAML bomb
    │                      (inputs; the caller's own class where it has one)
    ├── OutputDirError     an ``--out`` folder that is refused (exists, not writable, ...)
    │   ├── OutputExistsError   (outdir)
    │   ├── OutputLinkError     a symbolic link where seca would write or remove
    │   ├── OutputWriteError    a write that failed: a full disk, no permission (OSError too)
    │   └── WriteAbandoned      a file written chunk by chunk, discarded (outdir.abandon; never
    │                           raised out: the run's own error is)
    ├── ReportFormatError  an unknown report format (report.report)
    ├── SchedulerError     a Dask scheduler that cannot be reached (campaign.runner; OSError too)
    ├── DemoError          ``seca demo``'s processes failed (commands.demo: it exits 1)
    └── CommandError       any other bad command-line input
        ├── CampaignArgumentError   (commands.analyze)
        └── CalibrationError        no reference, too little travel (commands.calibrate)

Not an error: ``StartInterrupted`` (nodes.runtime) is SIGINT/SIGTERM while a node starts,
a ``BaseException`` like ``KeyboardInterrupt`` so that no ``except Exception`` swallows it.

Code catches these classes, never a built-in exception standing for one of them.
Classes that replace a former ``ValueError`` keep ``ValueError`` as a second
base, so code that caught ``ValueError`` still works.
"""

from __future__ import annotations


class SecaError(Exception):
    """Bad input: printed as one line (``<prog>: error: <message>``), exit status 2."""


class ParamError(SecaError, ValueError):
    """A bad parameter value, an unknown key or an unusable parameter file; the message
    starts with the key (``observer.gamma0: ...``) or names the file."""


class ScenarioError(ParamError):
    """An unknown scenario name."""


class CanLogError(SecaError, ValueError):
    """A CAN log that cannot be read at all; the message names the file (and line)."""


class CanConfigError(SecaError, ValueError):
    """A DBC file or CAN interface that cannot be used; the message names it."""


class OutputDirError(SecaError):
    """An output folder that is refused; the message names the folder and why."""


class CommandError(SecaError):
    """Any other bad command-line input."""


# An error line is at most 300 bytes with its "<prog>: error: " prefix (INTERFACES.md
# "Inputs"); the longest prefix (can_bridge) is 19 bytes.
MESSAGE_MAX_BYTES = 280


def one_line(exc: BaseException, max_bytes: int = MESSAGE_MAX_BYTES) -> str:
    """The first line of an exception's message (or its type name if it has none), cut
    to ``max_bytes`` bytes of UTF-8."""
    return clip_line(str(exc), max_bytes) or type(exc).__name__


def clip_line(text: str, max_bytes: int = MESSAGE_MAX_BYTES) -> str:
    """The first line of ``text``, cut to ``max_bytes`` bytes of UTF-8 (``...`` marks
    a cut)."""
    stripped = text.strip()
    first = stripped.splitlines()[0] if stripped else ""
    raw = first.encode("utf-8")
    if len(raw) <= max_bytes:
        return first
    return raw[:max_bytes - 3].decode("utf-8", "ignore") + "..."
