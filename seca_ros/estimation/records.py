"""Named estimator state and configuration: numpy record dtypes over plain byte buffers.

Each estimator's state and configuration is a record dtype whose fields carry the names
of SECA_MODEL.md (``state.d_hat``, ``fused.kiss``, ``config.gate_sigma``). The compiled
kernels take the plain byte buffer and view it as the record (``buf.view(DTYPE)[0]``):
numba types a byte array at C speed on every call, while a record argument costs its
type inference on every call (the bank's step from Python: 58 µs a call with records,
7 µs with their buffers; bench/bench_records.py), which the live node's per-sample call
cannot afford. Python reads and writes the same memory
through :func:`record`; a nested record's own buffer is a slice (:func:`field_buffer`),
so an estimator composed into a bigger one shares its memory.
"""

from __future__ import annotations

import numpy as np


def new_buffer(dtype: np.dtype) -> np.ndarray:
    """A zeroed byte buffer that holds one record of ``dtype``."""
    return np.zeros(dtype.itemsize, np.uint8)


def record(buf: np.ndarray, dtype: np.dtype) -> np.void:
    """The record of ``dtype`` in ``buf``: a view, writes go to the buffer."""
    return buf.view(dtype)[0]


def new_record(dtype: np.dtype) -> np.void:
    """A zeroed record of ``dtype`` (in its own buffer)."""
    return record(new_buffer(dtype), dtype)


def field_buffer(buf: np.ndarray, dtype: np.dtype, name: str) -> np.ndarray:
    """The bytes of field ``name`` (a nested record) of the record of ``dtype`` in ``buf``."""
    sub, offset = dtype.fields[name][:2]
    return buf[offset:offset + sub.itemsize]


def assign(dst: np.void, src: np.void) -> None:
    """Copy every field of ``src`` into ``dst`` (records of one dtype)."""
    for name in src.dtype.names:
        dst[name] = src[name]
