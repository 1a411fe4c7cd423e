"""A seca bag as a motor-state source: a thin adapter over
:func:`seca_ros.io.session.read_run` (the bag's reading, ordering and alignment are
its concern), cut into :class:`~seca_ros.sources.base.MotorChunk` s whose ``extra``
columns are the topics aligned to the samples (truth, reference, recorded estimates)
under their ``estimates.csv`` names."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

from seca_ros import topics as T
from seca_ros.io.session import RunData, RunDataChunks, read_run
from seca_ros.sources.base import CHUNK_SAMPLES, MotorChunk, MotorStateSource


class BagSource(MotorStateSource):
    """The ``topic`` samples of the bag at ``path`` (a rosbag2 directory or ``.mcap``);
    :class:`~seca_ros.io.bag.BagError` with one line if it is not a seca bag."""

    def __init__(self, path: str | Path, topic: str = T.MOTOR_STATE) -> None:
        self.path = Path(path)
        self.topic = topic
        self._run: RunData | None = None

    def run_data(self) -> RunData:
        """The bag read once (what ``seca analyze`` estimates over)."""
        if self._run is None:
            self._run = read_run(self.path, self.topic)
        return self._run

    def chunks(self, size: int = CHUNK_SAMPLES) -> Iterator[MotorChunk]:
        if size < 1:
            raise ValueError(f"size: must be at least 1, got {size!r}")
        yield from RunDataChunks(self.run_data(), size)

    def close(self) -> None:
        self._run = None
