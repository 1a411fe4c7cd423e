"""Column-wise decoding of JointState messages straight from chunk bytes (numpy).

The fast path of offline analysis: per chunk, message offsets come from the
chunk's message index when :mod:`seca_ros.io.bag.scan` found it sound (else one
pass over its records), payloads are gathered into a uint8 matrix and decoded
by :func:`seca_ros.io.cdr.decode_matrix_into`; no Python object per message.
"""

from __future__ import annotations

import numpy as np

from seca_ros.io import cdr
from seca_ros.io.bag.scan import OP_MESSAGE, REC, U16, Chunk, gather_u64, index_offsets, rows

BATCH_FIELDS = ("stamp_ns", "position", "velocity", "effort", "valid")


def chunk_offsets(chunk: Chunk, cid: int) -> np.ndarray:
    """Record offsets of channel ``cid``'s messages in the chunk."""
    buf = chunk.records
    idx = chunk.indexes.get(cid) if chunk.index_ok else None
    if idx is not None:
        offs = index_offsets(idx)
        if offs is not None:
            return offs
    elif chunk.index_ok and chunk.index_complete:
        return np.zeros(0, np.int64)  # indexed chunk without this channel: none here
    out = []
    pos = 0
    n = len(buf)
    rec = REC.unpack_from
    while pos + 9 <= n:
        op, ln = rec(buf, pos)
        if pos + 9 + ln > n:
            break
        if op == OP_MESSAGE and ln >= 22 and U16.unpack_from(buf, pos + 9)[0] == cid:
            out.append(pos)
        pos += 9 + ln
    return np.asarray(out, np.int64)


def chunk_joint_states(
    chunk: Chunk, cid: int, joint: int | str
) -> tuple[np.ndarray, cdr.JointStateBatch] | None:
    """(log times [ns], decoded columns) of channel ``cid``'s messages in ``chunk``."""
    offs = chunk_offsets(chunk, cid)
    if offs.size == 0:
        return None
    arr = np.frombuffer(chunk.records, np.uint8)
    lens = gather_u64(arr, offs + 1).astype(np.int64)
    ends = offs + 9 + lens
    keep = (ends <= arr.size) & (lens >= 22)
    offs, lens = offs[keep], lens[keep]
    if offs.size == 0:
        return None
    log_t = gather_u64(arr, offs + 15)
    dlen = lens - 22
    n = offs.size
    out = cdr.JointStateBatch(
        np.zeros(n, np.int64), np.full(n, np.nan), np.full(n, np.nan), np.full(n, np.nan),
        np.zeros(n, bool),
    )  # fmt: skip
    groups = [int(dlen[0])] if (dlen == dlen[0]).all() else [int(x) for x in np.unique(dlen)]
    for width in groups:
        sel = np.arange(n) if len(groups) == 1 else np.flatnonzero(dlen == width)
        if width < 4:
            continue  # too short for a CDR header: stays invalid
        matrix = rows(arr, offs[sel] + 31, width)
        cdr.decode_matrix_into(matrix, width, sel, joint, out)
    return log_t, out


def concatenate(parts: list[tuple[np.ndarray, cdr.JointStateBatch]], joint: int | str
                ) -> tuple[cdr.JointStateBatch, np.ndarray]:
    """Join per-chunk columns and sort them by log time (stable)."""
    if not parts:
        return cdr.decode_joint_states_batch([], joint), np.zeros(0, np.int64)
    log_t = np.concatenate([p[0] for p in parts])
    batch = cdr.JointStateBatch(
        *(np.concatenate([getattr(p[1], k) for p in parts]) for k in BATCH_FIELDS)
    )
    if log_t.size > 1 and (np.diff(log_t.astype(np.int64)) < 0).any():
        order = np.argsort(log_t, kind="stable")
        log_t = log_t[order]
        batch = cdr.JointStateBatch(*(getattr(batch, k)[order] for k in BATCH_FIELDS))
    return batch, log_t.astype(np.int64)
