"""Column-wise decoding of the messages that are a ``std_msgs/Header`` then a fixed run
of float64 (``geometry_msgs/msg/WrenchStamped``: force, torque; ``PointStamped``: point),
many at a time with numpy, exactly as the one-message decoders of :mod:`seca_ros.io.cdr`
read them (XCDR1 little-endian: the Vector3/Point doubles align to 8 after the header's
frame_id string)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from seca_ros.io.cdr import CdrError, decode_point_stamped, decode_wrench_stamped

_NS = 1_000_000_000

# the number of doubles after the header, per message type
STAMPED_DOUBLES = {"geometry_msgs/msg/WrenchStamped": 6, "geometry_msgs/msg/PointStamped": 3}


def decode_stamped_doubles(data: bytes | bytearray | memoryview, count: int
                           ) -> tuple[int, tuple[float, ...]]:
    """(header stamp [ns], the ``count`` doubles after the header) of one message, by
    :func:`~seca_ros.io.cdr.decode_wrench_stamped` (count 6) or
    :func:`~seca_ros.io.cdr.decode_point_stamped` (count 3); raises :class:`CdrError`."""
    if count == 6:
        w = decode_wrench_stamped(data)
        return w.stamp_ns, (*w.force, *w.torque)
    p = decode_point_stamped(data)
    return p.stamp_ns, p.point


def decode_stamped_columns(
    matrix: np.ndarray, count: int, fields: Sequence[int]
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Decode equal-length header-then-doubles payloads, the rows of the uint8
    ``matrix`` (n, L) (a copy or a strided view into a decompressed chunk), without a
    Python object per message.

    Returns (header stamps [ns] int64, the doubles at ``fields`` (indexes into the
    ``count`` doubles) as an (n, len(fields)) float64 array, ok): ``ok`` is False
    exactly where :func:`decode_stamped_doubles` raises. Each row's own frame_id length
    places its doubles (payloads of one length may hold frame ids of up to 8 lengths);
    a frame_id with a non-ASCII byte takes the exact decoder (its UTF-8 check)."""
    n, length = matrix.shape
    stamp = np.zeros(n, np.int64)
    values = np.full((n, len(fields)), np.nan)
    ok = np.zeros(n, bool)
    if length < 16:  # encapsulation, stamp, frame_id length
        return stamp, values, ok
    flen = matrix[:, 12:16].view("<u4")[:, 0].astype(np.int64)
    ok = (matrix[:, 0] == 0) & (matrix[:, 1] == 1) & (16 + flen <= length)  # NUL unchecked
    vpos = 16 + flen + (-(12 + flen) % 8)  # the doubles align to 8 after the header
    ok &= vpos + 8 * count <= length
    exact = []
    first = int(flen[0])
    groups = [first] if (flen == first).all() else np.unique(flen[ok]).tolist()
    for flen_k in groups:
        if flen_k <= 1 or 16 + flen_k > length:
            continue  # "" (or a zero length): nothing to check; too long: not ok already
        rows_k = None if len(groups) == 1 else np.flatnonzero(ok & (flen == flen_k))
        text = matrix[:, 16 : 15 + flen_k] if rows_k is None else matrix[rows_k, 16 : 15 + flen_k]
        ascii_ = (text < 0x80).all(axis=1)
        if not ascii_.all():
            bad = np.flatnonzero(~ascii_) if rows_k is None else rows_k[~ascii_]
            bad = bad[ok[bad]]
            exact.append(bad)
            ok[bad] = False
    sec = matrix[:, 4:8].view("<i4")[:, 0].astype(np.int64)
    nsec = matrix[:, 8:12].view("<u4")[:, 0].astype(np.int64)
    stamp = np.where(ok, sec * _NS + nsec, 0)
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
