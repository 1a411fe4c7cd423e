"""Which source reads a path: the suffix decides, as python-can's ``LogReader`` picks
its reader from ``MESSAGE_READERS``. A CAN log (``.log``, ``.asc``, ``.blf``) is
decoded as ``seca can-decode`` would; anything else (a ``.mcap``, a bag directory) is
a bag. ``seca analyze`` reads every path through :func:`read_run`."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING

from seca_ros import topics as T
from seca_ros.io.can_log_report import LOG_SUFFIXES
from seca_ros.io.session import RunData
from seca_ros.params import SensorParams
from seca_ros.sources.bag import BagSource
from seca_ros.sources.base import MotorStateSource

if TYPE_CHECKING:
    from seca_ros.sources.can import CanLogSource

#: A reader: (path, motor topic, sensor parameters, DBC file) -> an open source.
Reader = Callable[[Path, str, SensorParams | None, str | Path | None], MotorStateSource]


def _can_log(path: Path, _topic: str, sensor: SensorParams | None,
             dbc: str | Path | None) -> CanLogSource:
    # python-can and cantools cost 0.3-0.6 s of import (python -X importtime): paid by
    # the commands that read a CAN log, not by every `seca analyze` of a bag
    from seca_ros.sources.can import CanLogSource

    return CanLogSource(path, sensor=sensor, dbc=dbc)


def check_dbc(path: str | Path) -> None:
    """A DBC file ``seca`` can decode the motor frames with; else
    :class:`~seca_ros.errors.CanConfigError` with one line (cantools imported here only:
    the cost named above)."""
    from seca_ros.io.can_codec import MotorCodec

    MotorCodec(path)


def _bag(path: Path, topic: str, _sensor: SensorParams | None,
         _dbc: str | Path | None) -> MotorStateSource:
    return BagSource(path, topic)


#: file suffix (lower case) -> its reader; a suffix not listed is a bag
SOURCE_READERS: dict[str, Reader] = {suffix: _can_log for suffix in LOG_SUFFIXES}


def is_can_log(path: str | Path) -> bool:
    return Path(path).suffix.lower() in LOG_SUFFIXES


def open_source(path: str | Path, topic: str = T.MOTOR_STATE, *,
                sensor: SensorParams | None = None,
                dbc: str | Path | None = None) -> MotorStateSource:
    """The motor-state source of ``path``: a CAN log by its suffix (decoded with
    ``dbc`` and ``sensor``'s encoder counts and sample period), else a bag (``topic``)."""
    p = Path(path)
    return SOURCE_READERS.get(p.suffix.lower(), _bag)(p, topic, sensor, dbc)


def read_run(path: str | Path, topic: str = T.MOTOR_STATE, *,
             sensor: SensorParams | None = None, dbc: str | Path | None = None) -> RunData:
    """The whole run of ``path`` as :class:`~seca_ros.io.session.RunData`: a bag's
    :func:`~seca_ros.io.session.read_run`, or a CAN log decoded to exactly what that
    would read from the bag ``seca can-decode`` writes of it."""
    p = Path(path)
    if is_can_log(p):
        return _can_log(p, topic, sensor, dbc).run_data()
    return BagSource(p, topic).run_data()
