"""The motor-state source contract: what the estimators are fed, whatever produced it.

One sample is :class:`MotorSample` (the header stamp and the three measurements of
INTERFACES.md's ``/seca/motor_state``); a block of samples is :class:`MotorChunk`
(the same, as columns, plus the columns a source may carry beside them, such as the
truth of a simulation or a bag). A :class:`MotorStateSource` is an iterator of samples
and a context manager (python-can's ``BusABC``/``LogReader`` shape); sources that read
in blocks implement :meth:`MotorStateSource.chunks` and get sample iteration from it.
Pacing (replaying at the recorded rate) is not a source's concern: it wraps one.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Iterator
from types import TracebackType

from seca_ros.io.samples import MotorChunk, MotorSample

CHUNK_SAMPLES = 65_536      # default block: 64 k samples, ~2 MB of columns


class MotorStateSource(ABC):
    """A source of motor-state samples: ``for sample in source``, ``source.chunks()``,
    ``with source: ...`` (closed on exit)."""

    @abstractmethod
    def chunks(self, size: int = CHUNK_SAMPLES) -> Iterator[MotorChunk]:
        """The samples in blocks of at most ``size``, in order, until the source ends."""

    def __iter__(self) -> Iterator[MotorSample]:
        for chunk in self.chunks():
            yield from chunk.samples()

    def close(self) -> None:
        """Release what the source holds (files, buses); closing twice is harmless.
        A source that holds nothing keeps this default."""
        return None

    def __enter__(self) -> MotorStateSource:
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self.close()
