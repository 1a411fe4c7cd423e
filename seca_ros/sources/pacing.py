"""Replay pacing as its own iterator (python-can's ``MessageSync``, with a rate): the
items of a recording handed out at their recorded times,

    target(k) = start + (time(k) - time(first)) / rate      [s, time.monotonic()]

``replay`` paces a bag's messages with it; :func:`paced_samples` paces a
motor-state source. Waiting is ``time.sleep`` to :data:`SPIN_S` before the target,
then a busy-wait: a plain sleep overshoots by 0.1-1 ms on these machines, the whole
budget of a 1 kHz stream. The source is not this module's concern, nor what is done
with an item: a source yields as fast as it can, pacing wraps it.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Iterable, Iterator
from itertools import islice
from typing import Generic, TypeVar

from seca_ros.sources.base import MotorSample, MotorStateSource

Item = TypeVar("Item")

SPIN_S = 0.0005      # busy-wait this close to a target: a sleep overshoots ~0.07 ms (p90)
START_MARGIN_S = 0.05  # the first target lies this far ahead of the start (allocations)


def wait_until(target: float) -> None:
    """Sleep, then spin, until ``time.monotonic() >= target``."""
    while True:
        left = target - time.monotonic()
        if left <= 0:
            return
        if left > SPIN_S:
            time.sleep(left - SPIN_S)


class Paced(Generic[Item]):
    """Iterate ``items`` at their recorded times: ``next()`` waits for the next item's
    target and returns ``(target, item)``; :meth:`time_left` tells how long that wait
    would be without waiting, so a caller can do other work in the gap (the replay node
    spins its executor there). ``time_ns(item)``: its recorded time [ns]; ``rate``:
    playback speed (2.0 = twice as fast). The clock starts at the first :meth:`time_left`
    or ``next()`` (:data:`START_MARGIN_S` ahead), again at each :meth:`restart`."""

    def __init__(self, items: Iterable[Item], time_ns: Callable[[Item], int],
                 rate: float = 1.0) -> None:
        if not rate > 0.0:
            raise ValueError(f"rate: must be positive, got {rate!r}")
        self._items = items
        self._time_ns = time_ns
        self.rate = float(rate)
        self._it: Iterator[Item] = iter(items)
        self._next: list[Item] = []          # one item looked ahead
        self._started = False
        self._start = 0.0
        self._first_ns = 0

    def __iter__(self) -> Paced[Item]:
        return self

    def _peek(self) -> Item | None:
        if not self._next:
            self._next.extend(islice(self._it, 1))
            if not self._next:
                return None
        item = self._next[0]
        if not self._started:
            self._started = True
            self._start = time.monotonic() + START_MARGIN_S
            self._first_ns = self._time_ns(item)
        return item

    def target(self, item: Item) -> float:
        """The ``time.monotonic()`` at which ``item`` is due."""
        return self._start + (self._time_ns(item) - self._first_ns) / 1e9 / self.rate

    def time_left(self) -> float | None:
        """Seconds until the next item is due (negative: late), None at the end."""
        item = self._peek()
        return None if item is None else self.target(item) - time.monotonic()

    def __next__(self) -> tuple[float, Item]:
        item = self._peek()
        if item is None:
            raise StopIteration
        self._next.clear()
        target = self.target(item)
        wait_until(target)
        return target, item

    def restart(self) -> None:
        """From the first item again, on a new clock (``items`` must be re-iterable)."""
        self._it = iter(self._items)
        self._next.clear()
        self._started = False


def paced_samples(source: MotorStateSource | Iterable[MotorSample],
                  rate: float = 1.0) -> Iterator[MotorSample]:
    """The samples of ``source`` at their header stamps' pace (``rate`` as above)."""
    for _target, sample in Paced(source, lambda s: s.stamp_ns, rate):
        yield sample
