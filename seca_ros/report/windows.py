"""The bounded state behind :mod:`seca_ros.report.running`: per-window statistics
summed sample by sample in compiled loops, the runs of SECA_MODEL.md §7 (an open
engagement's rows held until its peak is known, spilled to an unlinked temporary file
beyond RUN_MEMORY_ROWS), the samples around a contact (settling time, ramp lag) and
the run's sample steps (their median)."""

from __future__ import annotations

import math
import tempfile
from dataclasses import dataclass, field

import numpy as np
from numba import njit

ENGAGED_FRACTION = 0.9          # SECA_MODEL.md §7: engaged where Tc >= 90 % of the run's peak
RUN_MEMORY_ROWS = 16_384        # an engagement's rows kept in memory (2 MB), the rest spilled
SETTLE_WINDOW_S = 0.5           # §6: settling is judged over [tc, tc + 0.5 s]
SETTLE_BAND = 0.02              # ±2 % of the final true τL
SETTLE_AVERAGE_S = 0.020        # of the 20 ms moving average
CAPTURE_BEFORE_S = 0.05         # kept before the contact: the moving average's history

# Rows of the per-chunk matrix X (one row per quantity, one column per sample).
X_T = 0
X_E = 1                          # 6 errors: (rise, pi, fused) x (load, clutch)
X_MU, X_MUT, X_SIG, X_TC, X_LEVEL, X_FN, X_GATE, X_KISS, X_KISST = range(7, 16)
NX = 16
E_FUSED_CLUTCH = X_E + 5
# Statistics of one window (a bucket): per error n, Σe², max|e|; then μ̂, σ, coverage, T̂c.
S_MUN, S_MU, S_MUTN, S_MUT = 18, 19, 20, 21
S_SGN, S_SG = 22, 23
S_OKN, S_COV, S_ABS = 24, 25, 26
S_TCN, S_TCSS = 27, 28
NS = 29
# Time-window buckets: samples before the first true contact, summed twice (as if it
# comes later, as if it never does: the scenario's tc), and those after it.
H_HIT, H_META, H_POST = 0, 1, 2
# Run buckets of one detector.
R_FREE_BEFORE, R_FREE_BETWEEN, R_SLIP, R_ENGAGED = range(4)


@njit(cache=True)
def _add(st: np.ndarray, x: np.ndarray, k: int) -> None:
    """Sample k of ``x`` into the statistics ``st`` (non-finite values skipped)."""
    for j in range(6):
        e = x[X_E + j, k]
        if np.isfinite(e):
            st[3 * j] += 1.0
            st[3 * j + 1] += e * e
            a = abs(e)
            if a > st[3 * j + 2]:
                st[3 * j + 2] = a
    mu = x[X_MU, k]
    if np.isfinite(mu):                       # μ̂ defined (gate open, F̂n large enough)
        st[S_MUN] += 1.0
        st[S_MU] += mu
        mt = x[X_MUT, k]
        if np.isfinite(mt):
            st[S_MUTN] += 1.0
            st[S_MUT] += mt
    sg = x[X_SIG, k]
    if np.isfinite(sg):
        st[S_SGN] += 1.0
        st[S_SG] += sg
        e = x[E_FUSED_CLUTCH, k]
        if np.isfinite(e):                    # SECA_MODEL.md §9: |T̂c − Tc| <= 2σ
            st[S_OKN] += 1.0
            st[S_ABS] += abs(e)
            if abs(e) <= 2.0 * sg:
                st[S_COV] += 1.0
    tc = x[X_TC, k]
    if np.isfinite(tc):
        st[S_TCN] += 1.0
        st[S_TCSS] += tc * tc


@njit(cache=True)
def _add_range(st: np.ndarray, x: np.ndarray, a: int, b: int) -> None:
    for k in range(a, b):
        _add(st, x, k)


@njit(cache=True)
def merge(dst: np.ndarray, src: np.ndarray) -> None:
    """Statistics of two sets of samples as one: sums add, maxima take the larger."""
    for i in range(NS):
        if i < 18 and i % 3 == 2:
            if src[i] > dst[i]:
                dst[i] = src[i]
        else:
            dst[i] += src[i]


@njit(cache=True)
def time_windows(b: np.ndarray, x: np.ndarray, a0: int, a1: int, tc: float, te: float,
                  contact_later: bool) -> None:
    """Samples a0..a1-1 into the free/slip/engaged buckets b[0..2] of the time windows
    free = t < tc, slip = tc <= t < te, engaged = t >= te (§6); ``contact_later``: tc is
    a true contact not yet seen, so every sample here is before it."""
    for k in range(a0, a1):
        t = x[X_T, k]
        if contact_later or t < tc:
            _add(b[0], x, k)
        elif t < te:
            _add(b[1], x, k)
        if t >= te:
            _add(b[2], x, k)


@njit(cache=True)
def _close_block(rows: np.ndarray, level: int, peak: float, slip: np.ndarray,
                 eng: np.ndarray, state: np.ndarray) -> None:
    """An engagement's rows (one per sample, NX columns) into its slip and engaged
    statistics, with the peak of its ``level`` row known; ``state``: first engaged t,
    last t, last finite x̂kiss and true kiss point, first t with the gate open (NaN:
    none yet)."""
    x = rows.T
    for k in range(rows.shape[0]):
        lvl = x[level, k]
        if not np.isfinite(lvl):
            lvl = 0.0
        t = x[X_T, k]
        if peak > 0.0 and lvl >= ENGAGED_FRACTION * peak:
            _add(eng, x, k)
            if np.isnan(state[0]):
                state[0] = t
        else:
            _add(slip, x, k)
        state[1] = t
        if np.isfinite(x[X_KISS, k]):
            state[2] = x[X_KISS, k]
        if np.isfinite(x[X_KISST, k]):
            state[3] = x[X_KISST, k]
        g = x[X_GATE, k]
        if np.isnan(state[4]) and np.isfinite(g) and g > 0.0:
            state[4] = t


@njit(cache=True)
def _max_finite(v: np.ndarray, a: int, b: int, cur: float) -> float:
    for k in range(a, b):
        if np.isfinite(v[k]) and (np.isnan(cur) or v[k] > cur):
            cur = v[k]
    return cur


@njit(cache=True)
def _level_max(v: np.ndarray, a: int, b: int, cur: float) -> float:
    """max(cur, nan_to_num(v[a:b])) of a run's level."""
    for k in range(a, b):
        x = v[k] if np.isfinite(v[k]) else 0.0
        if x > cur:
            cur = x
    return cur


class RunRows:
    """One engagement's rows, kept until its peak is known: in memory up to
    RUN_MEMORY_ROWS, then appended to an unlinked temporary file (bounded memory for a
    hold of any length)."""

    def __init__(self) -> None:
        self.blocks: list[np.ndarray] = []
        self.held = 0
        self.spill = None
        self.spilled = 0

    def append(self, x: np.ndarray, a: int, b: int) -> None:
        self.blocks.append(np.ascontiguousarray(x[:, a:b].T))
        self.held += b - a
        if self.held > RUN_MEMORY_ROWS:
            if self.spill is None:
                self.spill = tempfile.TemporaryFile()
            for blk in self.blocks:
                blk.tofile(self.spill)
                self.spilled += len(blk)
            self.blocks, self.held = [], 0

    def blocks_in_order(self):
        if self.spill is not None:
            self.spill.flush()
            self.spill.seek(0)
            left = self.spilled
            while left:
                m = min(left, RUN_MEMORY_ROWS)
                blk = np.fromfile(self.spill, np.float64, m * NX).reshape(m, NX)
                left -= m
                yield blk
            self.spill.close()
            self.spill = None
        yield from self.blocks
        self.blocks = []


@dataclass
class Engagement:
    """One closed engagement (a run of SECA_MODEL.md §7)."""

    t_contact: float
    t_engaged: float
    peak: float | None               # true Tc peak [N m] (None: runs of the gate)
    slip: np.ndarray
    engaged: np.ndarray
    kiss: float
    kiss_true: float
    gate_t: float                    # first sample with the gate open (NaN: none)
    tc_peak: float = math.nan        # fused T̂c peak from its contact to the next one's


@dataclass
class Detector:
    """Runs of one on/off signal (true Fn > 0, or the fused estimator's gate)."""

    level_row: int                   # X row whose 90 % of peak is "engaged"
    from_truth: bool
    buckets: np.ndarray = field(default_factory=lambda: np.zeros((4, NS)))
    runs: list[Engagement] = field(default_factory=list)
    on: bool = False
    rows: RunRows | None = None
    t_contact: float = math.nan
    peak: float = 0.0
    started: bool = False
    tc_max: float = math.nan

    def feed(self, x: np.ndarray, on: np.ndarray) -> None:
        n = x.shape[1]
        edges = np.flatnonzero(on[1:] != on[:-1]) + 1
        bounds = [0, *edges.tolist(), n]
        for a, b in zip(bounds[:-1], bounds[1:], strict=True):
            if on[a]:
                if not self.on:
                    self._start(x, a)
                self.rows.append(x, a, b)
                self.peak = _level_max(x[self.level_row], a, b, self.peak)
            else:
                if self.on:
                    self._close()
                _add_range(self.buckets[R_FREE_BETWEEN if self.started else R_FREE_BEFORE],
                           x, a, b)
            if self.started:
                self.tc_max = _max_finite(x[X_TC], a, b, self.tc_max)

    def _start(self, x: np.ndarray, a: int) -> None:
        if self.runs:
            self.runs[-1].tc_peak = self.tc_max
        self.on, self.started, self.rows = True, True, RunRows()
        self.t_contact, self.peak, self.tc_max = float(x[X_T, a]), 0.0, math.nan

    def _close(self) -> None:
        slip, eng = np.zeros(NS), np.zeros(NS)
        state = np.full(5, np.nan)
        for blk in self.rows.blocks_in_order():
            _close_block(blk, self.level_row, self.peak, slip, eng, state)
        te = state[0] if np.isfinite(state[0]) else state[1]
        self.runs.append(Engagement(self.t_contact, float(te),
                                    self.peak if self.from_truth else None, slip, eng,
                                    float(state[2]), float(state[3]), float(state[4])))
        merge(self.buckets[R_SLIP], slip)
        merge(self.buckets[R_ENGAGED], eng)
        self.on, self.rows = False, None

    def finish(self) -> None:
        if self.on:
            self._close()
        if self.runs:
            self.runs[-1].tc_peak = self.tc_max


class Capture:
    """The samples around one contact time (t, and the load error of each estimator):
    CAPTURE_BEFORE_S before it, then up to tc + SETTLE_WINDOW_S."""

    def __init__(self, start: float | None = None) -> None:
        self.start = start
        self.tail = np.zeros((0, 4))
        self.window: list[np.ndarray] = []
        self.done = False

    def feed(self, rows: np.ndarray) -> None:
        if self.done or len(rows) == 0:
            return
        t = rows[:, 0]
        if self.start is None:
            before = np.ones(len(t), bool)
        else:
            before = t < self.start
            inside = ~before & (t <= self.start + SETTLE_WINDOW_S)
            if inside.any():
                self.window.append(rows[inside])
            if (t > self.start + SETTLE_WINDOW_S).any():
                self.done = True
        if before.any():
            tail = np.concatenate([self.tail, rows[before]])
            self.tail = tail[tail[:, 0] >= tail[-1, 0] - CAPTURE_BEFORE_S]

    def rows(self) -> np.ndarray:
        return np.concatenate([self.tail, *self.window])


def moving_average(x: np.ndarray, n: int) -> np.ndarray:
    """Trailing mean over n samples (fewer at the start)."""
    c = np.cumsum(np.insert(np.nan_to_num(x), 0, 0.0))
    idx = np.arange(1, len(x) + 1)
    lo = np.maximum(idx - n, 0)
    return (c[idx] - c[lo]) / (idx - lo)


def settling_time(t: np.ndarray, err: np.ndarray, final_truth: float | None, tc: float,
                  dt: float | None) -> float | None:
    """§6 settling time [s after contact] of the samples around the contact; None if
    still outside the band at tc + 0.5 s. ``final_truth``: the run's last finite true τL;
    ``dt``: its median sample step [s]."""
    if final_truth is None or dt is None:
        return None
    ma = moving_average(err, max(1, int(round(SETTLE_AVERAGE_S / dt))))
    tol = SETTLE_BAND * abs(final_truth)
    idx = np.flatnonzero((t >= tc) & (t <= tc + SETTLE_WINDOW_S))
    if idx.size == 0:
        return None
    bad = idx[~(np.abs(ma[idx]) <= tol)]
    if bad.size == 0:
        return 0.0
    if bad[-1] == idx[-1]:
        return None
    return float(t[bad[-1] + 1] - tc)


class Steps:
    """The run's sample steps as counts per step [ns]: their exact median."""

    def __init__(self) -> None:
        self.counts: dict[int, int] = {}
        self.last: float | None = None

    def feed(self, t: np.ndarray) -> None:
        if len(t) == 0:
            return
        tt = t if self.last is None else np.concatenate([[self.last], t])
        self.last = float(t[-1])
        steps = np.diff(tt)
        steps = steps[np.isfinite(steps) & (steps > 0.0)]
        values, counts = np.unique(np.rint(steps * 1e9).astype(np.int64), return_counts=True)
        for v, c in zip(values.tolist(), counts.tolist(), strict=True):
            self.counts[v] = self.counts.get(v, 0) + c

    def median(self) -> float | None:
        """Median step [s]; None without an increasing step."""
        total = sum(self.counts.values())
        if total == 0:
            return None
        keys = sorted(self.counts)
        want = ((total - 1) // 2, total // 2)
        found, seen = [], 0
        for k in keys:
            c = self.counts[k]
            while len(found) < 2 and seen <= want[len(found)] < seen + c:
                found.append(k)
            seen += c
        return (found[0] + found[1]) * 0.5e-9


