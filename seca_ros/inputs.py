"""Opening user input (INTERFACES.md "Inputs"): bags, parameter and state files, CAN
logs, DBC files. The one place that decides whether a path may be opened and read.

- Only regular files (and bag directories) are input. The kind is checked with
  ``os.stat`` *before* anything is opened, and a file is opened ``O_NONBLOCK`` and
  checked again on its descriptor: a FIFO, a device or a socket is refused at once
  (a FIFO would block ``open`` until a writer comes, ``/dev/zero`` never ends).
  Links are followed: a link to the user's data is ordinary input.
- Size caps: parameter and state files :data:`PARAM_FILE_MAX` (1 MiB), DBC files
  :data:`DBC_FILE_MAX` (10 MiB); bags and CAN logs of any size (streamed by their
  readers).
- YAML limits (:func:`load_yaml`): nesting at most :data:`YAML_MAX_DEPTH` (64), at most
  :data:`YAML_MAX_ALIASES` (1,000) alias expansions counted as the document would
  unfold (so ten nested anchors of ten aliases are 10^10, not 100), plain numbers of at
  most :data:`YAML_MAX_NUMBER_CHARS` (100) characters. They are checked on PyYAML's
  event stream (``yaml.parse``), which holds aliases as names and nests without
  recursion, before anything is constructed: a billion-laughs file of a few hundred
  bytes, a 50,000-deep bracket or a 5,000-digit number is refused in milliseconds.
- Every refusal is the caller's error class (a :class:`~seca_ros.errors.SecaError`)
  with one line naming the file, at most :data:`MAX_LINE_BYTES` bytes
  (:func:`shown` shortens a long path in the middle).

Plain Python (no rclpy): the commands, the campaign workers and the nodes (their
``--params-file``, ``fusion.state_file``) all come through here.
"""

from __future__ import annotations

import mmap
import os
import re
import stat
from typing import Any

import yaml

from seca_ros.errors import SecaError, clip_line

PARAM_FILE_MAX = 1 << 20          # parameter and kiss-point state files [bytes]
STATE_FILE_MAX = PARAM_FILE_MAX
DBC_FILE_MAX = 10 << 20           # DBC files [bytes]
METADATA_FILE_MAX = 16 << 20      # a bag's metadata.yaml (a warning beyond: .mcap used)
YAML_MAX_DEPTH = 64
YAML_MAX_ALIASES = 1000
YAML_MAX_NUMBER_CHARS = 100
MAX_LINE_BYTES = 300              # one error line, prefix ("seca: error: ") included
_SHOWN_PATH_CHARS = 120

# A plain scalar made like a number (YAML 1.1 decimal, hex, octal, binary, sexagesimal
# ints and floats, ROS's 1e3): the length limit applies to these only (Python refuses
# to convert ints of more than 4,300 digits), a long text stays a text.
_NUMBERISH = re.compile(r"^[-+]?(?:0x[0-9a-fA-F_]+|0b[01_]+|0o[0-7_]+"
                        r"|[0-9_.:]*[0-9][0-9_.:]*(?:[eE][-+]?[0-9]+)?)$")


class InputError(SecaError):
    """A user input that is refused (not a regular file, too large, too deep ...)."""


def shown(path: str | os.PathLike[str]) -> str:
    """``path`` as an error line shows it: at most 120 characters, the middle elided
    (the end names the file, the start where it is)."""
    text = os.fspath(path)
    if len(text) <= _SHOWN_PATH_CHARS:
        return text
    keep = _SHOWN_PATH_CHARS - 3
    return f"{text[:keep // 3]}...{text[-(keep - keep // 3):]}"


def _kind(mode: int) -> str:
    for test, name in ((stat.S_ISFIFO, "a FIFO"), (stat.S_ISCHR, "a character device"),
                       (stat.S_ISBLK, "a block device"), (stat.S_ISSOCK, "a socket"),
                       (stat.S_ISDIR, "a directory")):
        if test(mode):
            return name
    return "not a regular file"


def named(what: str, path: str | os.PathLike[str]) -> str:
    """``<what> <path>`` (or the path alone), the start of every error line here."""
    return f"{what} {shown(path)}" if what else shown(path)


def _stat(path: str | os.PathLike[str], what: str, error: type[Exception]) -> os.stat_result:
    try:
        return os.stat(path)
    except FileNotFoundError:
        raise error(f"{named(what, path)}: cannot read it (no such file)") from None
    except OSError as exc:
        raise error(f"{named(what, path)}: cannot read it ({exc.strerror or exc})") from None


def check_file(path: str | os.PathLike[str], what: str,
               error: type[Exception] = InputError) -> os.stat_result:
    """``os.stat`` of ``path`` if it is a regular file (nothing is opened); else
    ``error`` with one line: missing, or what it is (a FIFO, a device, ...)."""
    st = _stat(path, what, error)
    if not stat.S_ISREG(st.st_mode):
        kind = _kind(st.st_mode)
        raise error(f"{named(what, path)}: {kind}" + ("" if kind.startswith("not") else
                                                       ", not a regular file"))
    return st


def check_bag_path(path: str | os.PathLike[str], what: str = "bag",
                   error: type[Exception] = InputError) -> os.stat_result:
    """``os.stat`` of a bag path: a regular file or a directory; else ``error``."""
    st = _stat(path, what, error)
    if not (stat.S_ISREG(st.st_mode) or stat.S_ISDIR(st.st_mode)):
        raise error(f"{named(what, path)}: {_kind(st.st_mode)}, not a bag file or folder")
    return st


def read_bytes(path: str | os.PathLike[str], what: str, max_bytes: int | None,
               error: type[Exception] = InputError) -> bytes:
    """The bytes of the regular file ``path``, at most ``max_bytes`` (None: any size);
    ``error`` with one line otherwise. Opened ``O_NONBLOCK`` and checked again on the
    descriptor, so a FIFO swapped in after the check cannot block either."""
    st = check_file(path, what, error)
    if max_bytes is not None and st.st_size > max_bytes:
        raise error(f"{named(what, path)}: {st.st_size:,} bytes, more than the "
                    f"{_size(max_bytes)} allowed")
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    except OSError as exc:
        raise error(f"{named(what, path)}: cannot read it ({exc.strerror or exc})") from None
    try:
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            raise error(f"{named(what, path)}: not a regular file")
        with os.fdopen(fd, "rb", closefd=False) as fh:
            data = fh.read() if max_bytes is None else fh.read(max_bytes + 1)
    except OSError as exc:
        raise error(f"{named(what, path)}: cannot read it ({exc.strerror or exc})") from None
    finally:
        os.close(fd)
    if max_bytes is not None and len(data) > max_bytes:     # grew after the stat
        raise error(f"{named(what, path)}: more than the {_size(max_bytes)} allowed")
    return data


def map_bytes(path: str | os.PathLike[str], what: str,
              error: type[Exception] = InputError) -> mmap.mmap | bytes:
    """The regular file ``path`` mapped read-only (bytes-like; an empty file is ``b""``),
    checked as :func:`read_bytes` checks it: a bag of any size is read page by page, and
    :func:`release_pages` gives back what was read."""
    check_file(path, what, error)
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    except OSError as exc:
        raise error(f"{named(what, path)}: cannot read it ({exc.strerror or exc})") from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise error(f"{named(what, path)}: not a regular file")
        if st.st_size == 0:
            return b""
        return mmap.mmap(fd, 0, access=mmap.ACCESS_READ)
    except OSError as exc:
        raise error(f"{named(what, path)}: cannot read it ({exc.strerror or exc})") from None
    finally:
        os.close(fd)


def release_pages(data: mmap.mmap | bytes, start: int, end: int) -> int:
    """Drop the resident pages of ``data[start:end]`` (a :func:`map_bytes` mapping;
    page-aligned inward) from this process: read again they come back from the file, so
    a sequential reader's memory stays at what it is reading. Returns the new start."""
    if not isinstance(data, mmap.mmap):
        return start
    lo = -(-start // mmap.PAGESIZE) * mmap.PAGESIZE
    hi = (end // mmap.PAGESIZE) * mmap.PAGESIZE
    if hi > lo:
        data.madvise(mmap.MADV_DONTNEED, lo, hi - lo)
        return hi
    return start


def read_text(path: str | os.PathLike[str], what: str, max_bytes: int | None,
              error: type[Exception] = InputError) -> str:
    """:func:`read_bytes` as UTF-8 text; a binary file (not UTF-8, a NUL byte) is
    ``error`` naming the offset."""
    data = read_bytes(path, what, max_bytes, error)
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise error(f"{named(what, path)}: not a text file (byte {exc.start} is not "
                    f"UTF-8)") from None
    if "\x00" in text:
        raise error(f"{named(what, path)}: not a text file (NUL byte at offset "
                    f"{text.index(chr(0))})")
    return text


def _size(n: int) -> str:
    return f"{n >> 20} MiB" if n >= 1 << 20 and n % (1 << 20) == 0 else f"{n:,} bytes"


def check_yaml_limits(text: str, where: str, error: type[Exception] = InputError) -> None:
    """``error`` (one line, ``where`` first) if ``text`` nests deeper than
    :data:`YAML_MAX_DEPTH`, unfolds more than :data:`YAML_MAX_ALIASES` aliases or holds
    a plain number longer than :data:`YAML_MAX_NUMBER_CHARS` characters; a YAML syntax
    error is left to the loader.

    An anchor's weight is the aliases its node unfolds to; an alias adds 1 plus the
    weight of its anchor, so the count is that of the document as constructed and
    walked, computed in one pass over the events without unfolding anything.

    The events come from libyaml where PyYAML has it (``yaml.CSafeLoader``: 50,000
    nested brackets are refused in 7 ms, against 1.4 s for the pure-Python scanner,
    whose simple-key bookkeeping is quadratic there); what libyaml cannot parse is
    walked again with the pure-Python parser, which the loader uses."""
    if yaml.__with_libyaml__:
        try:
            _walk_events(text, where, error, yaml.CSafeLoader)
            return
        except yaml.YAMLError as exc:
            # libyaml's scanner stops at 1,000 flow levels before the events get here
            if "maximum nesting depth" in str(exc):
                raise error(f"{where}: YAML nested deeper than {YAML_MAX_DEPTH} levels "
                            f"(more than 1000)") from None
            # anything else: PyYAML's own parser decides, below
    try:
        _walk_events(text, where, error, yaml.SafeLoader)
    except yaml.YAMLError:
        return                      # the loader reports it, with its own message


def _walk_events(text: str, where: str, error: type[Exception], loader: type) -> None:
    """:func:`check_yaml_limits` over the events of ``loader``'s parser (a
    ``yaml.YAMLError`` propagates)."""
    weight: dict[str, int] = {}        # anchor -> aliases inside its node
    height: dict[str, int] = {}        # anchor -> depth of its node
    # open collections: [anchor, aliases so far, deepest level below]
    stack: list[list[Any]] = []
    total = 0
    for event in yaml.parse(text, Loader=loader):
        if isinstance(event, (yaml.MappingStartEvent, yaml.SequenceStartEvent)):
            stack.append([event.anchor, 0, 0])
            if len(stack) > YAML_MAX_DEPTH:
                raise error(f"{where}: YAML nested deeper than {YAML_MAX_DEPTH} levels "
                            f"(line {event.start_mark.line + 1})")
        elif isinstance(event, (yaml.MappingEndEvent, yaml.SequenceEndEvent)):
            anchor, n, below = stack.pop()
            if anchor is not None:
                weight[anchor], height[anchor] = n, below + 1
            if stack:
                stack[-1][1] += n
                stack[-1][2] = max(stack[-1][2], below + 1)
        elif isinstance(event, yaml.AliasEvent):
            n = 1 + weight.get(event.anchor, 0)
            total += n
            if total > YAML_MAX_ALIASES:
                raise error(f"{where}: YAML unfolds more than {YAML_MAX_ALIASES} alias "
                            f"expansions (line {event.start_mark.line + 1})")
            if len(stack) + height.get(event.anchor, 0) > YAML_MAX_DEPTH:
                raise error(f"{where}: YAML nested deeper than {YAML_MAX_DEPTH} levels "
                            f"through alias *{event.anchor} "
                            f"(line {event.start_mark.line + 1})")
            if stack:
                stack[-1][1] += n
                stack[-1][2] = max(stack[-1][2], height.get(event.anchor, 0))
        elif isinstance(event, yaml.ScalarEvent):
            if event.anchor is not None:
                weight[event.anchor], height[event.anchor] = 0, 0
            value = event.value
            if (not event.style and len(value) > YAML_MAX_NUMBER_CHARS   # plain: None or ""
                    and _NUMBERISH.match(value)):
                raise error(f"{where}: a number of {len(value):,} characters at line "
                            f"{event.start_mark.line + 1} (at most "
                            f"{YAML_MAX_NUMBER_CHARS})")


def load_yaml(text: str, where: str, error: type[Exception] = InputError,
              loader: type = yaml.SafeLoader, invalid: str = "not valid YAML") -> Any:
    """``text`` loaded with ``loader`` (a SafeLoader) after :func:`check_yaml_limits`;
    a syntax error is ``error``: ``<where>: <invalid> (<problem> at line N)``."""
    check_yaml_limits(text, where, error)
    try:
        return yaml.load(text, Loader=loader)  # noqa: S506 - a SafeLoader (the caller's)
    except yaml.YAMLError as exc:
        problem = getattr(exc, "problem", None) or "syntax error"
        mark = getattr(exc, "problem_mark", None)
        at = f" at line {mark.line + 1}" if mark is not None else ""
        raise error(clip_line(f"{where}: {invalid} ({problem}{at})")) from None


def read_yaml(path: str | os.PathLike[str], what: str, max_bytes: int | None = PARAM_FILE_MAX,
              error: type[Exception] = InputError, loader: type = yaml.SafeLoader,
              invalid: str = "not valid YAML") -> Any:
    """A YAML file read under every rule of this module (regular, capped, UTF-8, YAML
    limits); ``error`` with one line naming it otherwise."""
    text = read_text(path, what, max_bytes, error)
    return load_yaml(text, named(what, path), error, loader, invalid)
