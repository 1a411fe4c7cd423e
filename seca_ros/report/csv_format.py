"""Fast CSV of float columns: a compiled formatter writing ASCII into one buffer.

Python's float formatting costs about 1 µs a value here, so a 10-minute bag
(600,000 rows × 10 columns) took 10 s to write. This writes each finite value
with 15 significant digits, positional where that is short (``0.00123``,
``199.5``), scientific otherwise (``-1.23456789012345e-7``),
enough to keep 1e-12 comparisons meaningful; NaN becomes an empty field (no
truth); ``±inf`` is written as ``inf``/``-inf``; exact zeros as ``0``. The kernel
releases the GIL: :func:`write_columns` formats blocks of rows on a few threads while
the report renders its figure, and writes them in order.
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import numpy as np
from numba import njit

from seca_ros.outdir import abandon, atomic_file

_DIGITS = 15                       # significant digits
_WIDTH = _DIGITS + 26              # sign, up to 20 leading zeros or 'e-308', ','
# Correctly rounded powers of ten (a table: pow() per value would cost as much as the rest).
_POW10 = np.array([float(f"1e{k}") for k in range(309)])
# "00".."99": two digits per division (half the divisions of one digit at a time).
_PAIRS = np.frombuffer("".join(f"{i:02d}" for i in range(100)).encode(), np.uint8).copy()
BLOCK_ROWS = 8_192                 # rows per formatting task (its scratch fits a cache)
# 10**k for k in [-_P10_OFF, 310): the exponent test of a normal double
_P10_OFF = 330
_P10 = np.array([float(f"1e{k}") for k in range(-_P10_OFF, 310)])
# unsigned constants: numba turns uint64 (op) int64 into float64
_U1, _U2, _U10, _U100 = np.uint64(1), np.uint64(2), np.uint64(10), np.uint64(100)
_U52, _U7FF = np.uint64(52), np.uint64(0x7FF)
_E8 = np.uint64(100_000_000)
_TOP = np.uint64(10 ** _DIGITS)
_TOP_10 = np.uint64(10 ** (_DIGITS - 1))



_NAN, _ZERO, _INF = 10_000, 10_001, 10_002          # exponent codes of the special values


@njit(cache=True, nogil=True)
def _digits(cols: np.ndarray, r0: int, r1: int, exp10: np.ndarray, digits: np.ndarray,
            last: np.ndarray, pow10: np.ndarray, pairs: np.ndarray) -> None:
    """Pass 1, column by column: each value's decimal exponent, its 15 significant
    digits and the index of its last non-zero digit. Values are independent here (no
    output position to wait for), which keeps the core's pipeline full: this pass and
    the emission below together cost a third of doing both value by value."""
    bits = cols.view(np.uint64)
    for c in range(cols.shape[0]):
        for r in range(r0, r1):
            k = r - r0
            x = cols[c, r]
            if np.isnan(x):
                exp10[c, k] = _NAN
                continue
            x = abs(x)
            if x == 0.0:
                exp10[c, k] = _ZERO
                continue
            if np.isinf(x):
                exp10[c, k] = _INF
                continue
            # decimal exponent from the binary one (a table lookup, not log10)
            e2 = np.int64((bits[c, r] >> _U52) & _U7FF)
            if e2 == 0:                                 # subnormal
                e = int(np.floor(np.log10(x)))
            else:
                e = ((e2 - 1023) * 78913) >> 18         # floor((e2 - 1023) log10 2)
                if x >= _P10[e + 1 + _P10_OFF]:
                    e += 1
            scale = _DIGITS - 1 - e
            # x * 10**scale, in two steps so neither factor overflows for tiny/huge x
            if scale >= 0:
                m = x * pow10[min(scale, 300)]
                if scale > 300:
                    m *= pow10[scale - 300]
            else:
                m = x / pow10[-scale]
            mi = np.uint64(np.rint(m))
            if mi >= _TOP:                              # rounding carried: 9.99.. -> 10.0
                mi = mi // _U10
                e += 1
            elif mi < _TOP_10:                          # exponent one too high
                mi = np.uint64(np.rint(m * 10.0))
                e -= 1
            exp10[c, k] = e
            # 15 digits = 7 + 8, two at a time; unsigned: signed // and % cost 2-4x more
            hi = mi // _E8
            lo = mi - hi * _E8
            for j in range(4):
                q = lo // _U100
                t = (lo - q * _U100) * _U2
                digits[c, k, 13 - 2 * j] = pairs[t]
                digits[c, k, 14 - 2 * j] = pairs[t + _U1]
                lo = q
            for j in range(3):
                q = hi // _U100
                t = (hi - q * _U100) * _U2
                digits[c, k, 5 - 2 * j] = pairs[t]
                digits[c, k, 6 - 2 * j] = pairs[t + _U1]
                hi = q
            digits[c, k, 0] = pairs[hi * _U2 + _U1]     # "0d": its second character
            n = _DIGITS - 1
            while n > 0 and digits[c, k, n] == 48:      # trailing zeros off
                n -= 1
            last[c, k] = n


@njit(cache=True, nogil=True)
def _format_block(cols: np.ndarray, r0: int, r1: int, buf: np.ndarray, pow10: np.ndarray,
                  pairs: np.ndarray) -> int:
    """Rows r0..r1-1 of ``cols`` (one row per *column*: cols[c, r]) as CSV lines."""
    m = cols.shape[0]
    rows = r1 - r0
    exp10 = np.empty((m, rows), np.int64)
    digits = np.empty((m, rows, 16), np.uint8)
    last = np.empty((m, rows), np.int64)
    _digits(cols, r0, r1, exp10, digits, last, pow10, pairs)
    pos = 0
    for k in range(rows):
        for c in range(m):
            if c:
                buf[pos] = 44                           # ','
                pos += 1
            e = exp10[c, k]
            if e == _NAN:
                continue
            if cols[c, r0 + k] < 0.0:
                buf[pos] = 45                           # '-'
                pos += 1
            if e == _ZERO:
                buf[pos] = 48
                pos += 1
                continue
            if e == _INF:
                buf[pos], buf[pos + 1], buf[pos + 2] = 105, 110, 102   # 'inf'
                pos += 3
                continue
            n = last[c, k]
            if -5 <= e < _DIGITS:                       # positional: 0.00123, 199.5
                if e < 0:
                    buf[pos] = 48
                    buf[pos + 1] = 46
                    pos += 2
                    for _ in range(-e - 1):
                        buf[pos] = 48
                        pos += 1
                    for i in range(n + 1):
                        buf[pos] = digits[c, k, i]
                        pos += 1
                else:
                    for i in range(e + 1):
                        buf[pos] = digits[c, k, i]
                        pos += 1
                    if n > e:
                        buf[pos] = 46
                        pos += 1
                        for i in range(e + 1, n + 1):
                            buf[pos] = digits[c, k, i]
                            pos += 1
                continue
            buf[pos] = digits[c, k, 0]                  # scientific: 1.5e-07
            pos += 1
            if n > 0:
                buf[pos] = 46                           # '.'
                pos += 1
                for i in range(1, n + 1):
                    buf[pos] = digits[c, k, i]
                    pos += 1
            buf[pos] = 101                              # 'e'
            pos += 1
            if e < 0:
                buf[pos] = 45
                pos += 1
                e = -e
            if e >= 100:
                buf[pos] = 48 + e // 100
                pos += 1
            if e >= 10:
                buf[pos] = 48 + (e // 10) % 10
                pos += 1
            buf[pos] = 48 + e % 10
            pos += 1
        buf[pos] = 10                                   # '\n'
        pos += 1
    return pos


def _block(cols: np.ndarray, r0: int, r1: int) -> memoryview:
    buf = np.empty((r1 - r0) * (cols.shape[0] * _WIDTH + 1) + 16, np.uint8)
    end = _format_block(cols, r0, r1, buf, _POW10, _PAIRS)
    return memoryview(buf[:end])


def format_rows(data: np.ndarray) -> bytes:
    """CSV body (no header) of a 2-D float array (one row per line)."""
    cols = np.ascontiguousarray(np.asarray(data, dtype=np.float64).T)
    return bytes(_block(cols, 0, cols.shape[1])) if cols.shape[1] else b""


class ColumnsWriter:
    r"""``estimates.csv`` written as it goes: ``header`` at once, then the CSV lines of
    each :meth:`append`\ ed block of columns (cols[c, r]: one array per column), in
    order; the file appears under ``path`` only when :meth:`close` succeeds (whole or
    not at all: a full disk, Ctrl-C, an error of the run). Blocks of BLOCK_ROWS rows are
    formatted on ``threads`` threads (default: the cores, at most 4), a few ahead of the
    writer: bounded memory, the cores kept busy. The bytes do not depend on how the
    rows were cut into appends."""

    def __init__(self, path: str | Path, header: str, threads: int | None = None) -> None:
        self.threads = threads or min(4, os.cpu_count() or 1)
        self._ctx = atomic_file(path)
        self._fh = self._ctx.__enter__()
        self._pool = ThreadPoolExecutor(max_workers=self.threads) if self.threads > 1 else None
        self._pending: list = []
        self.written = self._fh.write(header.encode())

    def append(self, cols: np.ndarray) -> None:
        try:
            self._append(cols)
        except OSError as exc:
            self._fail(exc)

    def _fail(self, exc: OSError) -> None:
        """A write failed (a full disk): the temporary file goes, and atomic_file says
        so in one line (OutputWriteError)."""
        self._pending.clear()
        self._shutdown()
        self._ctx.__exit__(type(exc), exc, exc.__traceback__)
        raise exc

    def _append(self, cols: np.ndarray) -> None:
        cols = np.ascontiguousarray(cols, dtype=np.float64)
        n = cols.shape[1]
        for r0 in range(0, n, BLOCK_ROWS):
            r1 = min(n, r0 + BLOCK_ROWS)
            if self._pool is None:
                self.written += self._fh.write(_block(cols, r0, r1))
                continue
            self._pending.append(self._pool.submit(_block, cols, r0, r1))
            while len(self._pending) > 2 * self.threads:
                self.written += self._fh.write(self._pending.pop(0).result())

    def close(self) -> int:
        """Write what is left and put the file in place; returns the bytes written."""
        try:
            while self._pending:
                self.written += self._fh.write(self._pending.pop(0).result())
        except OSError as exc:
            self._fail(exc)
        except BaseException:
            self.abort()
            raise
        self._shutdown()
        self._ctx.__exit__(None, None, None)
        return self.written

    def abort(self) -> None:
        """Leave no file (the run failed)."""
        self._pending.clear()
        self._shutdown()
        abandon(self._ctx)

    def _shutdown(self) -> None:
        if self._pool is not None:
            self._pool.shutdown(wait=True, cancel_futures=True)
            self._pool = None


def write_columns(path: str | Path, header: str, cols: np.ndarray,
                  threads: int | None = None) -> int:
    """Write ``header`` and the CSV lines of ``cols`` (cols[c, r]: one array per column)
    to ``path`` (:class:`ColumnsWriter` with one block); returns the bytes written."""
    w = ColumnsWriter(path, header, threads)
    try:
        w.append(cols)
    except BaseException:
        w.abort()
        raise
    return w.close()
