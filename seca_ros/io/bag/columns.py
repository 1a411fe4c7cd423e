"""Column-wise decoding of JointState, WrenchStamped and PointStamped messages
straight from chunk bytes (numpy).

The fast path of offline analysis: per chunk, message offsets come from the
chunk's message index when :mod:`seca_ros.io.bag.scan` found it sound (else one
pass over its records, for all channels at once); the payloads of one length form a
uint8 matrix (a strided view of the chunk where they recur evenly, else a gathered
copy) decoded by :func:`seca_ros.io.cdr.decode_matrix_into` (JointState) or
:func:`seca_ros.io.cdr.decode_stamped_columns` (WrenchStamped, PointStamped: a header
then doubles); no Python object per message.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence

import numpy as np

from seca_ros.io import cdr
from seca_ros.io.bag.records import DATA_OFFSET, OP_MESSAGE, REC_LEN, walk
from seca_ros.io.bag.scan import U16, Chunk, index_offsets, rows

BATCH_FIELDS = ("stamp_ns", "position", "velocity", "effort", "valid")


def channel_offsets(chunk: Chunk, cids: Iterable[int]) -> dict[int, np.ndarray]:
    """Record offsets of each channel's messages in the chunk: from the message index
    where it is sound, else from one walk over the records for all of them."""
    out: dict[int, np.ndarray] = {}
    pending: dict[int, list[int]] = {}  # channels found by walking the records
    for cid in cids:
        idx = chunk.indexes.get(cid) if chunk.index_ok else None
        offs = index_offsets(idx) if idx is not None else None
        if offs is not None:
            # an index may list its messages by log time: records in file order, as
            # message_records() yields them (ties in log time keep that order)
            out[cid] = offs if (offs[1:] > offs[:-1]).all() else np.sort(offs)
        elif idx is None and chunk.index_ok and chunk.index_complete:
            out[cid] = np.zeros(0, np.int64)  # indexed chunk without this channel: none here
        else:
            pending[cid] = []
    if pending:
        buf = chunk.records
        u16 = U16.unpack_from
        for op, pos, end in walk(buf):
            if op == OP_MESSAGE and end - pos >= DATA_OFFSET:
                got = pending.get(u16(buf, pos + REC_LEN)[0])
                if got is not None:
                    got.append(pos)
        out.update((cid, np.asarray(offs, np.int64)) for cid, offs in pending.items())
    return out


def records(arr: np.ndarray, offs: np.ndarray, width: int) -> np.ndarray:
    """``arr[o : o + width]`` for every offset as an (n, width) uint8 array: a strided
    view when the offsets are evenly spaced (a recorder writes the topics of a sample
    in the same order, so one topic's records recur at a fixed distance), else a copy
    (:func:`~seca_ros.io.bag.scan.rows`)."""
    if offs.size > 1:
        step = offs[1] - offs[0]
        if step > 0 and (np.diff(offs) == step).all():
            return np.lib.stride_tricks.as_strided(
                arr[offs[0]:], shape=(offs.size, width), strides=(int(step), 1),
                writeable=False)
    return rows(arr, offs, width)


def _payloads(arr: np.ndarray, offs: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(which of the message records at ``offs`` lie whole in the chunk, as
    :func:`~seca_ros.io.bag.records.message_records` yields them; their payload lengths and
    log times)."""
    head = records(arr, offs, DATA_OFFSET) if offs.size else np.zeros((0, DATA_OFFSET),
                                                                        np.uint8)
    lens = head[:, 1:9].view("<u8")[:, 0].astype(np.int64)
    keep = (offs + REC_LEN + lens <= arr.size) & (lens >= DATA_OFFSET - REC_LEN)
    log_t = head[:, REC_LEN + 6 : DATA_OFFSET - 8].view("<u8")[:, 0]  # after id, sequence
    return keep, lens[keep] - (DATA_OFFSET - REC_LEN), log_t[keep]


def chunk_stamped(
    chunk: Chunk, offsets: Sequence[np.ndarray], count: int, fields: Sequence[int]
) -> list[tuple[np.ndarray, np.ndarray, np.ndarray] | None]:
    """For each array of record offsets in ``offsets`` (the topics of one header-then-
    ``count``-doubles type: WrenchStamped 6, PointStamped 3), the (log times [ns],
    header stamps [ns], doubles at ``fields``) of its messages that decode, or ``None``
    if none does. Payloads are grouped by length, as the JointState path does."""
    arr = np.frombuffer(chunk.records, np.uint8)
    out: list[tuple[np.ndarray, np.ndarray, np.ndarray] | None] = []
    for offs in offsets:
        if offs.size == 0:
            out.append(None)
            continue
        keep, dlen, log_t = _payloads(arr, offs)
        offs = offs[keep]
        n = offs.size
        if n == 0:
            out.append(None)
            continue
        if (dlen == dlen[0]).all():
            stamp, values, ok = cdr.decode_stamped_columns(
                records(arr, offs + DATA_OFFSET, int(dlen[0])), count, fields)
        else:
            stamp, values = np.zeros(n, np.int64), np.full((n, len(fields)), np.nan)
            ok = np.zeros(n, bool)
            for width in np.unique(dlen).tolist():
                sel = np.flatnonzero(dlen == width)
                stamp[sel], values[sel], ok[sel] = cdr.decode_stamped_columns(
                    records(arr, offs[sel] + DATA_OFFSET, width), count, fields)
        if not ok.all():
            log_t, stamp, values = log_t[ok], stamp[ok], values[ok]
        out.append((log_t, stamp, values) if stamp.size else None)
    return out


def concatenate_stamped(
    parts: list[tuple[np.ndarray, np.ndarray, np.ndarray]], width: int
) -> tuple[np.ndarray, np.ndarray]:
    """Join per-chunk stamped columns in log-time order (stable: ties keep file order,
    as :meth:`~seca_ros.io.bag.BagReader.messages` yields them): (stamps, values)."""
    if not parts:
        return np.zeros(0, np.int64), np.zeros((0, width))
    log_t = np.concatenate([p[0] for p in parts])
    stamp = np.concatenate([p[1] for p in parts])
    values = np.concatenate([p[2] for p in parts])
    if log_t.size > 1 and (log_t[1:] < log_t[:-1]).any():
        order = np.argsort(log_t, kind="stable")
        stamp, values = stamp[order], values[order]
    return stamp, values


def chunk_joint_states(
    chunk: Chunk, offs: np.ndarray, joint: int | str
) -> tuple[np.ndarray, cdr.JointStateBatch] | None:
    """(log times [ns], decoded columns) of the JointState messages at record offsets
    ``offs`` of ``chunk`` (:func:`channel_offsets`)."""
    if offs.size == 0:
        return None
    arr = np.frombuffer(chunk.records, np.uint8)
    keep, dlen, log_t = _payloads(arr, offs)
    offs = offs[keep]
    if offs.size == 0:
        return None
    n = offs.size
    out = cdr.JointStateBatch.empty(n)
    groups = [int(dlen[0])] if (dlen == dlen[0]).all() else [int(x) for x in np.unique(dlen)]
    for width in groups:
        sel = np.arange(n) if len(groups) == 1 else np.flatnonzero(dlen == width)
        if width < 4:
            continue  # too short for a CDR header: stays invalid
        matrix = records(arr, offs[sel] + DATA_OFFSET, width)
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


def payloads(chunk: Chunk, offs: np.ndarray) -> list[tuple[int, bytes]]:
    """(log time [ns], payload) of the message records at ``offs`` that lie whole in the
    chunk, as :func:`~seca_ros.io.bag.records.message_records` yields them."""
    arr = np.frombuffer(chunk.records, np.uint8)
    keep, dlen, log_t = _payloads(arr, offs)
    return [(t, bytes(chunk.records[o + 31:o + 31 + n])) for o, n, t in
            zip(offs[keep].tolist(), dlen.tolist(), log_t.tolist(), strict=True)]
