"""Column-wise CDR decoding of many payloads at once with numpy: JointState
(:func:`decode_matrix_into`) and the header-then-doubles types WrenchStamped and
PointStamped (:func:`decode_stamped_columns`), no Python object per message.

Both read equal-length payloads stacked as the rows of a uint8 matrix at the offsets
the layout of :mod:`.layout` gives: JointState's from a :class:`~.decode.Reader` walk
of the first row (every row whose length/count fields match shares it); the stamped
types' from each row's own frame_id length (:func:`~.layout.align`). A row that does
not fit takes the one-message decoder (:mod:`.decode`), so each column equals it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from seca_ros.io.cdr.decode import Reader, decode_joint_state, decode_stamped_doubles
from seca_ros.io.cdr.layout import HEADER_LEN, JOINT_STATE, NS, CdrError, align

_STAMP_END = HEADER_LEN + 8  # the header's stamp, then its frame_id length


@dataclass(frozen=True, slots=True)
class JointStateBatch:
    """Many JointState messages as columns (one joint each).

    ``stamp_ns`` int64 [ns]; ``position`` [rad], ``velocity`` [rad/s], ``effort``
    (the actuator's effort input, V for seca) float64, NaN where a message lacks
    the joint; ``valid`` is True where the payload decoded and the joint has a
    (non-NaN) value in all three arrays.
    """

    stamp_ns: np.ndarray
    position: np.ndarray
    velocity: np.ndarray
    effort: np.ndarray
    valid: np.ndarray

    def __len__(self) -> int:
        return int(self.stamp_ns.shape[0])

    @classmethod
    def empty(cls, n: int) -> JointStateBatch:
        """``n`` rows, none valid yet."""
        return cls(np.zeros(n, np.int64), np.full(n, np.nan), np.full(n, np.nan),
                   np.full(n, np.nan), np.zeros(n, bool))


@dataclass(frozen=True, slots=True)
class _Layout:
    """Where one JointState payload keeps its fields; identical for every payload
    of the same length whose length/count fields hold the same values."""

    checks: tuple[tuple[int, int], ...]  # (offset, expected uint32) of every length/count
    names_span: tuple[int, int]  # byte range of the name sequence (count .. last name)
    position: int  # offset of the selected joint's double, -1 if absent
    velocity: int
    effort: int


def _joint_index(names: Sequence[str], joint: int | str) -> int:
    if isinstance(joint, str):
        return names.index(joint) if joint in names else -1
    return joint


def _layout(data: bytes, joint: int | str) -> _Layout:
    counts: list[tuple[int, int]] = []
    spans: list[tuple[int, int]] = []
    _stamp, _frame, names, *arrays = Reader(data, counts).fields(JOINT_STATE, spans)
    idx = _joint_index(names, joint)
    offsets = [spans[3 + k][1] - 8 * len(a) + 8 * idx if 0 <= idx < len(a) else -1
               for k, a in enumerate(arrays)]
    names_span = (counts[1][0], spans[2][1])  # from the names' count (after its padding)
    return _Layout(tuple(counts), names_span, *offsets)


def _stamps(matrix: np.ndarray) -> np.ndarray:
    sec = matrix[:, HEADER_LEN : HEADER_LEN + 4].view("<i4")[:, 0].astype(np.int64)
    nsec = matrix[:, HEADER_LEN + 4 : _STAMP_END].view("<u4")[:, 0].astype(np.int64)
    return sec * NS + nsec


def _column(matrix: np.ndarray, offset: int) -> np.ndarray:
    if offset < 0:
        return np.full(matrix.shape[0], np.nan)
    return matrix[:, offset : offset + 8].view("<f8")[:, 0]


def _decode_rows_exact(
    payloads: Sequence[bytes], rows: np.ndarray, joint: int | str, out: JointStateBatch
) -> None:
    """The one-message decoder: ``payloads[k]`` goes to row ``rows[k]`` of ``out``."""
    nan = float("nan")
    for data, i in zip(payloads, rows.tolist(), strict=True):
        try:
            js = decode_joint_state(data)
        except CdrError:
            out.valid[i] = False
            continue
        idx = _joint_index(js.names, joint)
        p, v, e = (a[idx] if 0 <= idx < len(a) else nan
                   for a in (js.position, js.velocity, js.effort))
        out.stamp_ns[i] = js.stamp_ns
        out.position[i], out.velocity[i], out.effort[i] = p, v, e
        out.valid[i] = not (p != p or v != v or e != e)  # NaN marks a missing value


def decode_joint_states_batch(payloads: Sequence[bytes], joint: int | str = 0) -> JointStateBatch:
    """Decode many serialized JointState messages into columns for one joint.

    ``joint`` is an index into the arrays or a joint name. Payloads are grouped
    by length; each group is stacked into one uint8 matrix and decoded by
    :func:`decode_matrix_into`; malformed ones come back with ``valid`` False.
    """
    n = len(payloads)
    out = JointStateBatch.empty(n)
    if n == 0:
        return out
    lengths = np.fromiter(map(len, payloads), np.int64, n)
    if (lengths == lengths[0]).all():
        groups = [(int(lengths[0]), np.arange(n))]
    else:
        groups = [(int(L), np.flatnonzero(lengths == L)) for L in np.unique(lengths)]
    for L, rows in groups:
        members = payloads if rows.size == n else [payloads[i] for i in rows.tolist()]
        decode_matrix_into(members, L, rows, joint, out)
    return out


def decode_matrix_into(
    members: Sequence[bytes] | np.ndarray,
    length: int,
    rows: np.ndarray,
    joint: int | str,
    out: JointStateBatch,
) -> None:
    """Decode equal-length JointState payloads into ``out`` at ``rows``.

    ``members`` is either the payloads or an already stacked uint8 matrix of
    shape (len(rows), length): the bag reader gathers one straight from a
    decompressed chunk without creating a bytes object per message. Its fields
    are read at the offsets of the first row's layout, in every row whose
    length/count fields (and, for a joint given by name, names) equal the first
    row's; the others take the one-message decoder."""
    if isinstance(members, np.ndarray):
        matrix = members
    else:
        matrix = np.frombuffer(b"".join(members), np.uint8).reshape(len(members), length)
    first = matrix[0].tobytes()
    try:
        lay = _layout(first, joint)
    except CdrError:  # the first payload is malformed: every row takes the exact path
        ok = np.zeros(matrix.shape[0], bool)
    else:
        ok = (matrix[:, 0] == 0) & (matrix[:, 1] == 1)
        for off, val in lay.checks:
            ok &= matrix[:, off : off + 4].view("<u4")[:, 0] == val
        if isinstance(joint, str):
            a, b = lay.names_span
            ok &= (matrix[:, a:b] == np.frombuffer(first, np.uint8, b - a, a)).all(axis=1)
        pos, vel, eff = (_column(matrix, o)[ok] for o in (lay.position, lay.velocity,
                                                           lay.effort))
        sel = rows[ok]
        out.stamp_ns[sel] = _stamps(matrix)[ok]
        out.position[sel], out.velocity[sel], out.effort[sel] = pos, vel, eff
        out.valid[sel] = ~(np.isnan(pos) | np.isnan(vel) | np.isnan(eff))
    bad = np.flatnonzero(~ok)
    if bad.size:
        _decode_rows_exact([matrix[i].tobytes() for i in bad.tolist()], rows[bad], joint, out)


def decode_stamped_columns(
    matrix: np.ndarray, count: int, fields: Sequence[int]
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Decode equal-length header-then-doubles payloads (WrenchStamped: ``count`` 6,
    PointStamped: 3), the rows of the uint8 ``matrix`` (n, L) (a copy or a strided
    view into a decompressed chunk), without a Python object per message.

    Returns (header stamps [ns] int64, the doubles at ``fields`` (indexes into the
    ``count`` doubles) as an (n, len(fields)) float64 array, ok): ``ok`` is False
    exactly where :func:`~.decode.decode_stamped_doubles` raises. Each row's own
    frame_id length places its doubles (payloads of one length may hold frame ids of
    up to 8 lengths); a frame_id with a non-ASCII byte takes the one-message decoder
    (its UTF-8 check)."""
    n, length = matrix.shape
    stamp = np.zeros(n, np.int64)
    values = np.full((n, len(fields)), np.nan)
    ok = np.zeros(n, bool)
    text0 = _STAMP_END + 4  # the frame_id's first byte
    if length < text0:
        return stamp, values, ok
    flen = matrix[:, _STAMP_END:text0].view("<u4")[:, 0].astype(np.int64)
    ok = (matrix[:, 0] == 0) & (matrix[:, 1] == 1) & (text0 + flen <= length)  # NUL unchecked
    vpos = align(text0 + flen, 8)  # the doubles after the header
    ok &= vpos + 8 * count <= length
    exact = []
    first = int(flen[0])
    groups = [first] if (flen == first).all() else np.unique(flen[ok]).tolist()
    for flen_k in groups:
        if flen_k <= 1 or text0 + flen_k > length:
            continue  # "" (or a zero length): nothing to check; too long: not ok already
        rows_k = None if len(groups) == 1 else np.flatnonzero(ok & (flen == flen_k))
        cols = slice(text0, text0 + flen_k - 1)
        text = matrix[:, cols] if rows_k is None else matrix[rows_k, cols]
        ascii_ = (text < 0x80).all(axis=1)
        if not ascii_.all():
            bad = np.flatnonzero(~ascii_) if rows_k is None else rows_k[~ascii_]
            bad = bad[ok[bad]]
            exact.append(bad)
            ok[bad] = False
    stamp = np.where(ok, _stamps(matrix), 0)
    span = 8 * (max(fields) + 1)
    every = ok.all()
    starts = [int(vpos[0])] if every and (vpos == vpos[0]).all() else np.unique(vpos[ok]).tolist()
    for start in starts:
        block = matrix[:, start : start + span].view("<f8")
        if every and len(starts) == 1:
            values = block[:, list(fields)]
        else:
            rows_v = np.flatnonzero(ok & (vpos == start))
            values[rows_v] = block[rows_v][:, list(fields)]
    for i in np.concatenate(exact).tolist() if exact else ():
        try:
            stamp[i], vals = decode_stamped_doubles(matrix[i].tobytes(), count)
        except CdrError:
            continue
        values[i] = [vals[f] for f in fields]
        ok[i] = True
    return stamp, values, ok
