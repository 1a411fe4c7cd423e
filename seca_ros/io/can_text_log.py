"""Text CAN logs (candump ``.log``, Vector ``.asc``) read by python-can's public
readers, line by line, so that one damaged line is skipped, counted and warned in a
:class:`~seca_ros.io.can_log_report.LogReport` instead of ending the read."""

from __future__ import annotations

import re
from collections.abc import Iterator
from pathlib import Path
from typing import BinaryIO

import can

from seca_ros.io.can_log_report import LogReport

#: What python-can's text readers raise on a line they cannot parse: ``split``
#: unpacking, ``int``/``float`` of garbage, a too-short field (IndexError).
TEXT_PARSE_ERRORS: tuple[type[Exception], ...] = (ValueError, IndexError)


class _Lines:
    """The lines of a text log, numbered, bytes decoded leniently (a garbage byte
    makes its line a bad line, not the file unreadable). python-can's text readers
    iterate it like a file; after a bad line a new reader continues on the same
    ``_Lines`` right after it. The lines before the first frame (the header) are kept
    in ``head`` until :meth:`stop_recording`: a new ASC reader reads them again."""

    def __init__(self, f: BinaryIO, report: LogReport, watch_frames: bool = False) -> None:
        self._f = f
        self._report = report
        self._watch = watch_frames
        self.lineno = 0
        self.text = ""
        self.head: list[str] = []
        self._recording = True
        #: lines that look like frames (ASC: a Rx/Tx direction) not yet seen to yield one
        self.frame_like: dict[int, str] = {}

    def __iter__(self) -> _Lines:
        return self

    def __next__(self) -> str:
        while True:
            raw = self._f.readline()
            if not raw:
                raise StopIteration
            self.lineno += 1
            try:
                self.text = raw.decode("utf-8")
            except UnicodeDecodeError as exc:
                # binary garbage: damage, even where python-can would skip the line
                # silently as "an event it does not know" (ASC)
                self._report.bad_line(self.lineno, exc, raw.decode("utf-8", "replace"))
                continue
            if self._watch and _ASC_DIRECTION.search(self.text):
                self.frame_like[self.lineno] = self.text
            if self._recording:
                self.head.append(self.text)
            return self.text

    def stop_recording(self) -> None:
        """The first frame or bad line was just read: the lines before it are the head."""
        if self._recording:
            self._recording = False
            del self.head[-1:]

    def resumed(self) -> _Lines | _Replay:
        """The head once more, then the lines after the last one read (while the
        head is still being read: just the lines)."""
        return self if self._recording else _Replay(self.head, self)

    def close(self) -> None:  # python-can's reader closes "its file" at the end
        pass


class _Replay:
    """``head`` lines, then ``rest``: a file-like line source for a python-can reader."""

    def __init__(self, head: list[str], rest: _Lines) -> None:
        self._head = iter(head)
        self._rest = rest

    def __iter__(self) -> _Replay:
        return self

    def __next__(self) -> str:
        line = next(self._head, None)
        return line if line is not None else next(self._rest)

    def close(self) -> None:
        pass


# An ASC frame line is "<time> <channel> <id> Rx|Tx ..."; python-can skips, without a
# word, every line its message pattern does not match (comments, statistics, other
# events), so a frame line with a mangled time or channel would vanish silently.
_ASC_DIRECTION = re.compile(r"^\s*\S+\s+\S+\s+[0-9A-Fa-f]+x?\s+(?:Rx|Tx)\s", re.IGNORECASE)


def _text_reader(suffix: str, lines: _Lines) -> Iterator[can.Message]:
    """A python-can reader over ``lines``; after a bad line an ASC reader reads the
    header lines again (base, timestamps, trigger block), then goes on after the bad line."""
    if suffix == ".log":
        return iter(can.CanutilsLogReader(lines))
    return iter(can.ASCReader(lines.resumed()))


def text_messages(path: Path, report: LogReport) -> Iterator[can.Message]:
    """Messages of a candump or ASC log; a line python-can cannot parse is counted
    and warned with its number, and reading goes on with the next line."""
    suffix = path.suffix.lower()

    def passed_over(before: int) -> None:
        # frame lines before ``before`` that python-can read and dropped silently
        if not lines.frame_like:
            return
        for number in sorted(n for n in lines.frame_like if n < before):
            report.bad_line(number, "a frame line python-can does not recognize",
                            lines.frame_like.pop(number))
        lines.frame_like.pop(before, None)

    with path.open("rb") as f:
        lines = _Lines(f, report, watch_frames=suffix == ".asc")
        it = _text_reader(suffix, lines)
        while True:
            try:
                msg = next(it)
            except StopIteration:
                passed_over(lines.lineno + 1)
                return
            except TEXT_PARSE_ERRORS as exc:
                lines.stop_recording()
                passed_over(lines.lineno)
                report.bad_line(lines.lineno, exc, lines.text)
                it = _text_reader(suffix, lines)
                continue
            lines.stop_recording()
            passed_over(lines.lineno)  # this line made ``msg``
            yield msg
