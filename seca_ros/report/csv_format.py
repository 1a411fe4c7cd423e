"""Fast CSV of float columns: a compiled formatter writing ASCII into one buffer.

Python's float formatting costs about 1 µs a value here, so a 10-minute bag
(600,000 rows × 10 columns) took 10 s to write. This writes each finite value
with 15 significant digits, positional where that is short (``0.00123``,
``199.5``), scientific otherwise (``-1.23456789012345e-7``),
enough to keep 1e-12 comparisons meaningful; NaN becomes an empty field (no
truth); ``±inf`` is written as ``inf``/``-inf``; exact zeros as ``0``. The kernel
releases the GIL, so the report renders its figure while the CSV is formatted.
"""

from __future__ import annotations

import numpy as np
from numba import njit

_DIGITS = 15                       # significant digits
_WIDTH = _DIGITS + 26              # sign, up to 20 leading zeros or 'e-308', ','
# Correctly rounded powers of ten (a table: pow() per value would cost as much as the rest).
_POW10 = np.array([float(f"1e{k}") for k in range(309)])


@njit(cache=True, nogil=True)
def _emit(buf: np.ndarray, pos: int, x: float, digits: np.ndarray, pow10: np.ndarray) -> int:
    if np.isnan(x):
        return pos
    if x < 0.0:
        buf[pos] = 45                                   # '-'
        pos += 1
        x = -x
    if np.isinf(x):
        buf[pos], buf[pos + 1], buf[pos + 2] = 105, 110, 102   # 'inf'
        return pos + 3
    if x == 0.0:
        buf[pos] = 48
        return pos + 1
    e = int(np.floor(np.log10(x)))
    scale = _DIGITS - 1 - e
    # x * 10**scale, in two steps so neither factor overflows for tiny/huge x
    if scale >= 0:
        m = x * pow10[min(scale, 300)]
        if scale > 300:
            m *= pow10[scale - 300]
    else:
        m = x / pow10[-scale]
    mi = np.int64(np.rint(m))
    top = np.int64(10) ** _DIGITS
    if mi >= top:                                       # rounding carried: 9.99.. -> 10.0
        mi = mi // 10
        e += 1
    elif mi < top // 10:                                # log10 rounded up
        mi = np.int64(np.rint(m * 10.0))
        e -= 1
    for i in range(_DIGITS - 1, -1, -1):
        digits[i] = 48 + mi % 10
        mi //= 10
    last = _DIGITS - 1
    while last > 0 and digits[last] == 48:              # trailing zeros off
        last -= 1
    if -5 <= e < _DIGITS:                               # positional: 0.00123, 199.5
        if e < 0:
            buf[pos] = 48
            buf[pos + 1] = 46
            pos += 2
            for _ in range(-e - 1):
                buf[pos] = 48
                pos += 1
            for i in range(last + 1):
                buf[pos] = digits[i]
                pos += 1
        else:
            for i in range(e + 1):
                buf[pos] = digits[i]
                pos += 1
            if last > e:
                buf[pos] = 46
                pos += 1
                for i in range(e + 1, last + 1):
                    buf[pos] = digits[i]
                    pos += 1
        return pos
    buf[pos] = digits[0]                                # scientific: 1.5e-07
    pos += 1
    if last > 0:
        buf[pos] = 46                                   # '.'
        pos += 1
        for i in range(1, last + 1):
            buf[pos] = digits[i]
            pos += 1
    buf[pos] = 101                                      # 'e'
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
    return pos


@njit(cache=True, nogil=True)
def _format(data: np.ndarray, buf: np.ndarray, pow10: np.ndarray) -> int:
    digits = np.empty(_DIGITS, np.uint8)
    pos = 0
    n, m = data.shape
    for r in range(n):
        for c in range(m):
            if c:
                buf[pos] = 44                           # ','
                pos += 1
            pos = _emit(buf, pos, data[r, c], digits, pow10)
        buf[pos] = 10                                   # '\n'
        pos += 1
    return pos


def format_rows(data: np.ndarray) -> bytes:
    """CSV body (no header) of a 2-D float array."""
    data = np.ascontiguousarray(data, dtype=np.float64)
    buf = np.empty(data.size * _WIDTH + data.shape[0] + 16, np.uint8)
    end = _format(data, buf, _POW10)
    return buf[:end].tobytes()
