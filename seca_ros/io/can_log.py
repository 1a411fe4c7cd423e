"""CAN log files (candump ``.log``, Vector ``.asc``, ``.blf``) decoded into motor
samples: the format chosen from the suffix (:data:`MESSAGE_READERS`, as python-can's
``LogReader`` does), the frames through the one
:class:`~seca_ros.io.can_decoder.MotorFrameDecoder`."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from pathlib import Path

import can

from seca_ros import inputs
from seca_ros.errors import CanLogError
from seca_ros.io.can_blf import blf_messages
from seca_ros.io.can_decoder import CanSample, MotorFrameDecoder
from seca_ros.io.can_log_report import LOG_SUFFIXES, LogReport
from seca_ros.io.can_text_log import text_messages

#: suffix (one of LOG_SUFFIXES) -> the reader of its frames (each confines damage to
#: where it is)
MESSAGE_READERS: dict[str, Callable[[Path, LogReport], Iterator[can.Message]]] = {
    ".log": text_messages, ".asc": text_messages, ".blf": blf_messages,
}


def read_log(path: str | Path, decoder: MotorFrameDecoder,
             report: LogReport | None = None) -> Iterator[CanSample]:
    """Decode a CAN log (candump ``.log``, Vector ``.asc``, ``.blf``) into samples.

    The format is chosen from the suffix and parsed by python-can's readers; receive
    times are the log's timestamps. Damage is confined to where it is: a text line
    that cannot be parsed, a damaged ``.blf`` block, is skipped, counted and warned
    in ``report`` (see :class:`LogReport`), and decoding goes on. The decoder is
    flushed at the end, so its counts are final once the iterator is exhausted.
    """
    path = Path(path)
    if not path.exists():
        raise CanLogError(f"no such CAN log: {path}")
    inputs.check_file(path, "CAN log", CanLogError)    # a FIFO or a device: refused unopened
    suffix = path.suffix.lower()
    if suffix not in LOG_SUFFIXES:
        raise CanLogError(f"{path}: unknown CAN log format {path.suffix!r} "
                          f"(expected one of {', '.join(LOG_SUFFIXES)})")
    report = report if report is not None else LogReport(path)
    messages = MESSAGE_READERS[suffix](path, report)
    for msg in messages:
        yield from decoder.feed_message(msg)
    yield from decoder.flush()
