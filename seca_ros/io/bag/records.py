"""The MCAP record walk: every reader of MCAP bytes in seca_ros goes through it.

An MCAP file (after its 8-byte magic) and a decompressed chunk are both a run of
records, each an opcode (uint8), a body length (uint64) and the body. :func:`walk`
yields them one after another; :func:`message_records` the messages of a chunk;
:func:`parse` reads a body with ``mcap``'s own record classes (``mcap.records``), the
opcodes are ``mcap.opcode.Opcode``'s. The scanner (:mod:`~seca_ros.io.bag.scan`), the
reader's column path (:mod:`~seca_ros.io.bag.columns`) and the repair
(:mod:`~seca_ros.io.bag.repair`) are built on them.

Why not ``mcap``'s readers: ``StreamReader`` stops at the first bad byte and
``SeekingReader`` trusts the summary, and both build a Python object per message
(``Message.read``); a bag of millions of messages is walked here with one
``struct`` unpack a record, and damaged files are resynchronised by the scanner.
"""

from __future__ import annotations

import io
import struct
from collections.abc import Iterator
from typing import TypeVar

from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import Chunk, McapRecord

MCAP_MAGIC = b"\x89MCAP0\r\n"
OP_HEADER = int(Opcode.HEADER)
OP_FOOTER = int(Opcode.FOOTER)
OP_SCHEMA = int(Opcode.SCHEMA)
OP_CHANNEL = int(Opcode.CHANNEL)
OP_MESSAGE = int(Opcode.MESSAGE)
OP_CHUNK = int(Opcode.CHUNK)
OP_MESSAGE_INDEX = int(Opcode.MESSAGE_INDEX)
OP_STATISTICS = int(Opcode.STATISTICS)
OP_METADATA = int(Opcode.METADATA)
OP_DATA_END = int(Opcode.DATA_END)

REC = struct.Struct("<BQ")  # opcode, body length
REC_LEN = REC.size  # 9
MSG = struct.Struct("<HIQQ")  # channel id, sequence, log time, publish time
MSG_LEN = MSG.size  # 22: a message's body before its data
DATA_OFFSET = REC_LEN + MSG_LEN  # a message record's data, from the record's start
FOOTER_LEN = REC_LEN + 8 + 8 + 4  # summary start, summary offset start, summary CRC

#: What a malformed body raises when parsed (:func:`parse`) or unpacked.
PARSE_ERRORS = (ValueError, struct.error, UnicodeDecodeError, KeyError, IndexError, McapError)

R = TypeVar("R", bound=McapRecord)


def record_end(buf: bytes | memoryview, pos: int, end: int) -> int:
    """End of the record at ``pos`` if it lies whole before ``end``, else 0."""
    if pos + REC_LEN > end:
        return 0
    _op, ln = REC.unpack_from(buf, pos)
    stop = pos + REC_LEN + ln
    return stop if stop <= end else 0


def walk(buf: bytes | memoryview, start: int = 0, end: int | None = None
         ) -> Iterator[tuple[int, int, int]]:
    """(opcode, record start, record end) of each record from ``start``, one after
    another; stops before the first one that does not lie whole before ``end`` (the
    caller knows where from the last end it saw). The body is ``buf[start + 9 : end]``."""
    stop = len(buf) if end is None else end
    rec = REC.unpack_from
    pos = start
    while pos + REC_LEN <= stop:
        op, ln = rec(buf, pos)
        nxt = pos + REC_LEN + ln
        if nxt > stop:
            return
        yield op, pos, nxt
        pos = nxt


def message_records(buf: bytes) -> Iterator[tuple[int, int, int, int, bytes]]:
    """(log time, channel id, sequence, publish time, data) of every message record of a
    chunk's records, in order."""
    msg = MSG.unpack_from
    for op, pos, end in walk(buf):
        if op == OP_MESSAGE and end - pos >= DATA_OFFSET:
            cid, seq, log_t, pub_t = msg(buf, pos + REC_LEN)
            yield log_t, cid, seq, pub_t, buf[pos + DATA_OFFSET : end]


class _Exact(io.BytesIO):
    """A record body that raises where ``mcap``'s parser would read past it (a plain
    stream returns the short read, and a cut string would pass as a shorter one)."""

    def read(self, size: int | None = -1) -> bytes:
        data = super().read(size)
        if size is not None and size >= 0 and len(data) != size:
            raise ValueError("field runs past its record")
        return data


def parse(kind: type[R], body: bytes | memoryview, whole: bool = False) -> R:
    """``body`` parsed by ``mcap.records``' ``kind`` (Header, Schema, Channel,
    Statistics, Footer); :data:`PARSE_ERRORS` if it runs past the body, or with
    ``whole``, if it leaves bytes after its fields."""
    stream = ReadDataStream(_Exact(bytes(body)))
    record = kind.read(stream)
    if whole and stream.count != len(body):
        raise ValueError(f"{len(body) - stream.count} bytes after a {kind.__name__} record")
    return record


def parse_chunk(body: bytes | memoryview) -> Chunk:
    """A chunk record; its ``data`` may be shorter than announced (a chunk cut short:
    the caller decompresses what is there)."""
    return Chunk.read(ReadDataStream(io.BytesIO(bytes(body))))
