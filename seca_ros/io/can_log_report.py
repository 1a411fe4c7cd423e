"""What reading a CAN log had to skip: :class:`LogReport`, filled by the text-log and
BLF readers (:mod:`seca_ros.io.can_text_log`, :mod:`seca_ros.io.can_blf`) and
reported by ``seca can-decode``, ``seca analyze`` and the CAN-log source."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

from seca_ros.errors import one_line

#: The CAN log formats read (candump, Vector ASC, Vector BLF), by file suffix. Here, in
#: a module without python-can, so that choosing a reader by suffix costs no import.
LOG_SUFFIXES = (".log", ".asc", ".blf")
MAX_WARNINGS = 20  # per log; the rest are counted, not printed


@dataclass
class LogReport:
    """What :func:`read_log` had to skip in a log: ``bad_lines`` of a text log
    (``.log``, ``.asc``) that python-can could not parse, ``bad_blocks`` of a ``.blf``
    (damaged or truncated objects: the frames before the damage are kept), and one
    warning per item, ``LOG:LINE: reason`` (the first :data:`MAX_WARNINGS`)."""

    path: Path
    bad_lines: int = 0
    bad_blocks: int = 0
    warnings: list[str] = field(default_factory=list)

    def _warn(self, where: str, reason: str) -> None:
        if len(self.warnings) < MAX_WARNINGS:
            self.warnings.append(f"{self.path}:{where}: {reason}")
        elif len(self.warnings) == MAX_WARNINGS:
            self.warnings.append(f"{self.path}: further damage not listed (see the counts)")

    def bad_line(self, lineno: int, reason: Exception | str, text: str) -> None:
        self.bad_lines += 1
        shown = text.strip()
        shown = shown if len(shown) <= 60 else shown[:57] + "..."
        why = reason if isinstance(reason, str) else one_line(reason)
        self._warn(str(lineno), f"bad line skipped ({why}): {shown!r}")

    def bad_block(self, offset: int, reason: str) -> None:
        self.bad_blocks += 1
        self._warn(f"byte {offset}", reason)

    @property
    def damaged(self) -> int:
        return self.bad_lines + self.bad_blocks
