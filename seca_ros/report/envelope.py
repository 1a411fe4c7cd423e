"""Min/max decimation of the figure's lines, fed chunk by chunk in bounded memory.

A line of n samples is cut into buckets of b consecutive samples (b = ceil(n / (points
/ 2)) for the n the run announces, doubled whenever more come: two neighbouring
buckets then become one, their extremes the extremes of both); each bucket keeps its
lowest and highest sample (NaN ignored) with their times, drawn in time order, so no
spike is lost. The buckets depend only on the samples, never on where the chunks were
cut: many chunks draw the same figure as one.
"""

from __future__ import annotations

import numpy as np
from numba import njit

# Per bucket and line: index, value and time of its minimum and maximum.
_LO_I, _LO_Y, _LO_T, _HI_I, _HI_Y, _HI_T = range(6)
_W = 6


@njit(cache=True)
def _fold(t: np.ndarray, y: np.ndarray, k0: int, size: int, cur: np.ndarray,
          cur_edges: np.ndarray, filled: int, done: np.ndarray, edges: np.ndarray,
          ndone: int) -> tuple[int, int]:
    """Samples y[:, j] at t[j] (global index k0 + j) into the open bucket ``cur``
    (``filled`` samples so far; ``cur_edges``: its first and last time); each bucket of
    ``size`` samples is moved to ``done``/``edges``. Returns the new (filled, ndone).
    NaN counts as +inf for the minimum, -inf for the maximum, so an all-NaN bucket keeps
    its first sample, as argmin/argmax would."""
    lines, n = y.shape
    for j in range(n):
        k = k0 + j
        tj = t[j]
        if filled == 0:
            cur_edges[0] = tj
        cur_edges[1] = tj
        for i in range(lines):
            v = y[i, j]
            if filled == 0:
                cur[i, _LO_I], cur[i, _LO_Y], cur[i, _LO_T] = k, v, tj
                cur[i, _HI_I], cur[i, _HI_Y], cur[i, _HI_T] = k, v, tj
                continue
            lo = np.inf if np.isnan(v) else v
            hi = -np.inf if np.isnan(v) else v
            c = cur[i, _LO_Y]
            if lo < (np.inf if np.isnan(c) else c):
                cur[i, _LO_I], cur[i, _LO_Y], cur[i, _LO_T] = k, v, tj
            c = cur[i, _HI_Y]
            if hi > (-np.inf if np.isnan(c) else c):
                cur[i, _HI_I], cur[i, _HI_Y], cur[i, _HI_T] = k, v, tj
        filled += 1
        if filled == size:
            done[ndone] = cur
            edges[ndone] = cur_edges
            ndone += 1
            filled = 0
    return filled, ndone


@njit(cache=True)
def _halve(done: np.ndarray, edges: np.ndarray, ndone: int) -> int:
    """Neighbouring buckets 2m and 2m+1 merged into bucket m (ties: the earlier)."""
    m = ndone // 2
    for b in range(m):
        a, c = done[2 * b].copy(), done[2 * b + 1].copy()
        for i in range(a.shape[0]):
            lo_a = np.inf if np.isnan(a[i, _LO_Y]) else a[i, _LO_Y]
            lo_c = np.inf if np.isnan(c[i, _LO_Y]) else c[i, _LO_Y]
            hi_a = -np.inf if np.isnan(a[i, _HI_Y]) else a[i, _HI_Y]
            hi_c = -np.inf if np.isnan(c[i, _HI_Y]) else c[i, _HI_Y]
            lo = a if lo_a <= lo_c else c
            hi = a if hi_a >= hi_c else c
            for f in (_LO_I, _LO_Y, _LO_T):
                done[b, i, f] = lo[i, f]
            for f in (_HI_I, _HI_Y, _HI_T):
                done[b, i, f] = hi[i, f]
        edges[b, 0] = edges[2 * b, 0]
        edges[b, 1] = edges[2 * b + 1, 1]
    return m


class Envelope:
    """``lines`` lines over one time axis, at most about ``points`` points each.

    ``expected``: the samples the run announces (the bucket length follows from it;
    more samples double it as needed). :meth:`feed` the next samples, ``y[i]`` the
    values of line i at ``t``; :meth:`line` / :meth:`band` once fed."""

    def __init__(self, lines: int, points: int, expected: int) -> None:
        self.cap = max(2, (points // 2) // 2 * 2)           # buckets kept: even
        self.size = max(1, -(-int(expected) // self.cap))
        self.cur = np.zeros((lines, _W))
        self.cur_edges = np.zeros(2)
        self.done = np.zeros((self.cap, lines, _W))
        self.edges = np.zeros((self.cap, 2))
        self.filled = self.ndone = 0
        self.n = 0

    def feed(self, t: np.ndarray, y: np.ndarray) -> None:
        y = np.ascontiguousarray(y, dtype=np.float64)
        t = np.ascontiguousarray(t, dtype=np.float64)
        j = 0
        n = y.shape[1]
        while j < n:
            if self.ndone == self.cap:       # the kept buckets are full: halve, go on
                self.ndone = _halve(self.done, self.edges, self.ndone)
                self.size *= 2
            room = (self.cap - self.ndone) * self.size - self.filled
            m = min(n - j, room)
            self.filled, self.ndone = _fold(t[j:j + m], y[:, j:j + m], self.n, self.size,
                                            self.cur, self.cur_edges, self.filled,
                                            self.done, self.edges, self.ndone)
            self.n += m
            j += m

    def _buckets(self) -> tuple[np.ndarray, np.ndarray]:
        b, e = self.done[:self.ndone], self.edges[:self.ndone]
        if self.filled:
            b = np.concatenate([b, self.cur[None]])
            e = np.concatenate([e, self.cur_edges[None]])
        return b, e

    def line(self, i: int) -> tuple[np.ndarray, np.ndarray]:
        """(t, y) of line i: per bucket its minimum and maximum in time order (one point
        where they are the same sample)."""
        b, _e = self._buckets()
        lo_first = b[:, i, _LO_I] <= b[:, i, _HI_I]
        t1 = np.where(lo_first, b[:, i, _LO_T], b[:, i, _HI_T])
        t2 = np.where(lo_first, b[:, i, _HI_T], b[:, i, _LO_T])
        y1 = np.where(lo_first, b[:, i, _LO_Y], b[:, i, _HI_Y])
        y2 = np.where(lo_first, b[:, i, _HI_Y], b[:, i, _LO_Y])
        keep = np.ones((len(b), 2), bool)
        keep[:, 1] = b[:, i, _LO_I] != b[:, i, _HI_I]
        keep = keep.ravel()
        return (np.column_stack([t1, t2]).ravel()[keep],
                np.column_stack([y1, y2]).ravel()[keep])

    def band(self, lo: int, hi: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """A band from line ``lo``'s minima and line ``hi``'s maxima: per bucket at its
        first and last time (the band only widens; NaN where the bucket has none)."""
        b, e = self._buckets()
        return e.ravel(), np.repeat(b[:, lo, _LO_Y], 2), np.repeat(b[:, hi, _HI_Y], 2)
