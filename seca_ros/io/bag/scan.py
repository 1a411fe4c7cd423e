"""Record-level scan of one MCAP file that recovers every readable message.

``mcap``'s own readers stop at the first bad byte (``StreamReader``) or trust
the summary (``SeekingReader``); within a chunk they never use the message
index, they read the records one after another (``breakup_chunk``). This scan
does the same and goes further where a file is damaged, saying what it skipped
(:attr:`McapFile.warnings`, each naming the file, the offset and what was lost):

- a broken top-level record: resync at the next record that parses as a chunk
  header;
- a chunk cut short (a truncated copy, a crash inside a write) or whose
  compressed data is damaged: decompress the prefix that still decodes;
- a chunk that fails its CRC or decompresses to the wrong size: keep every
  record that parses as one (a message of a known channel, inside the chunk's
  time range), skip the bytes between them;
- a message index that contradicts the chunk (offsets out of range, not on a
  message of that channel, overlapping): ignored, the chunk is read record by
  record (:attr:`Chunk.index_ok` is then false);
- a channel that is not ROS 2 CDR (e.g. JSON ``foxglove.Log``): kept apart
  (:attr:`Channel.foreign` says why) for the reader to skip with a warning.
"""

from __future__ import annotations

import struct
import zlib
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import lz4.frame
import numpy as np
import zstandard
from mcap import records as mcap_records

from seca_ros import inputs
from seca_ros.io.bag.errors import BagError
from seca_ros.io.bag.records import (
    DATA_OFFSET,
    FOOTER_LEN,
    MCAP_MAGIC,
    MSG,
    MSG_LEN,
    OP_CHANNEL,
    OP_CHUNK,
    OP_DATA_END,
    OP_FOOTER,
    OP_HEADER,
    OP_MESSAGE,
    OP_MESSAGE_INDEX,
    OP_SCHEMA,
    OP_STATISTICS,
    PARSE_ERRORS,
    REC,
    REC_LEN,
    parse,
    parse_chunk,
    record_end,
    walk,
)
from seca_ros.io.msgdefs import MessageDefinitionError, normalize_type

ROS_SCHEMA_ENCODINGS = ("ros2msg", "ros2idl")
COMPRESSIONS = ("", "zstd", "lz4")
U16 = struct.Struct("<H")
U32 = struct.Struct("<I")
U64 = struct.Struct("<Q")
_CHUNK_HEAD = 8 + 8 + 8 + 4  # start, end, uncompressed size, CRC; then the compression
_PIECE = 1 << 16  # compressed bytes fed at a time when salvaging a damaged chunk


@dataclass
class Channel:
    """A channel record; ``foreign`` is why it is not a ROS 2 CDR channel ("" if it is)."""

    id: int
    topic: str
    msgtype: str
    qos: str
    schema_id: int
    metadata: dict[str, str]
    message_encoding: str = "cdr"
    foreign: str = ""


@dataclass
class Chunk:
    """One readable chunk: its decompressed records and, if present, message indexes."""

    start_ns: int
    end_ns: int
    records: bytes
    compression: str
    indexes: dict[int, bytes] = field(default_factory=dict)
    index_complete: bool = False  # the indexes list every message of the chunk
    index_ok: bool = False  # the indexes agree with the records (checked)
    damaged: bool = False  # salvaged: its records were rebuilt, its indexes do not apply


def decompress(kind: str, data: bytes | memoryview, size: int) -> bytes:
    """A whole chunk's records."""
    if kind == "":
        return bytes(data)
    if kind == "zstd":
        return zstandard.ZstdDecompressor().decompress(bytes(data), max_output_size=size)
    if kind == "lz4":
        return lz4.frame.decompress(bytes(data))
    raise ValueError(f"unknown chunk compression {kind!r}")


def decompress_prefix(kind: str, data: bytes | memoryview) -> bytes:
    """As much of a damaged or cut chunk as still decodes, fed piece by piece so
    that an error keeps what came before it."""
    if kind == "":
        return bytes(data)
    if kind == "zstd":
        dec = zstandard.ZstdDecompressor().decompressobj()
    elif kind == "lz4":
        dec = lz4.frame.LZ4FrameDecompressor()
    else:
        return b""
    out = []
    view = memoryview(data)
    try:
        for k in range(0, len(view), _PIECE):
            out.append(dec.decompress(bytes(view[k : k + _PIECE])))
    except Exception:  # noqa: BLE001 - any codec error: keep the prefix decoded so far
        pass
    return b"".join(out)


IDX_DTYPE = np.dtype([("t", "<u8"), ("o", "<u8")])


def index_offsets(idx: bytes) -> np.ndarray | None:
    """Record offsets listed in a MessageIndex body (after the channel id)."""
    if len(idx) < 4:
        return None
    (n,) = U32.unpack_from(idx, 0)
    if n % 16 or 4 + n > len(idx):
        return None
    raw = np.frombuffer(idx, IDX_DTYPE, n // 16, 4)["o"]
    if raw.size and raw.max() > np.iinfo(np.int64).max:
        return None
    return raw.astype(np.int64)


def gather_u64(arr: np.ndarray, offs: np.ndarray) -> np.ndarray:
    """Little-endian uint64 at each byte offset of ``arr`` (unaligned gather)."""
    return rows(arr, offs, 8).view("<u8")[:, 0]


def rows(arr: np.ndarray, offs: np.ndarray, width: int) -> np.ndarray:
    """``arr[o : o + width]`` for every offset, as one (n, width) uint8 array.
    A sliding-window view indexed on its first axis copies whole rows; an
    (n, width) fancy index would first build n * width int64 indices."""
    windows = np.lib.stride_tricks.as_strided(
        arr, shape=(arr.size - width + 1, width), strides=(1, 1), writeable=False
    )
    return windows[offs]


class McapFile:
    """Record-level scan of one MCAP file that survives truncation and corruption.

    ``has_summary``: the writer closed the file (footer and summary present).
    ``warnings``/``lost_bytes``: what could not be read, filled while scanning.
    """

    def __init__(self, path: Path) -> None:
        self.path = path
        # regular files only; mapped, so memory holds the chunk being read, not the file
        self.data = inputs.map_bytes(path, "", BagError)
        self._released = 0
        if self.data[:len(MCAP_MAGIC)] != MCAP_MAGIC:
            what = "empty" if not self.data else "not an MCAP file"
            raise BagError(f"{path.name}: {what}; skipped")
        self.schemas: dict[int, tuple[str, str, bytes]] = {}  # id -> (name, encoding, text)
        self.channels: dict[int, Channel] = {}
        self.profile = ""
        self.library = ""
        self.warnings: list[str] = []
        self.lost_bytes = 0
        self.bad_indexes = 0  # chunks whose message index contradicts their records
        self.summary_counts: dict[int, int] | None = None
        self.has_summary = self._read_summary()

    # -- summary (present when the writer closed the file)
    def _read_summary(self) -> bool:
        d = self.data
        tail = FOOTER_LEN + len(MCAP_MAGIC)
        if len(d) < len(MCAP_MAGIC) + tail or d[len(d) - len(MCAP_MAGIC):] != MCAP_MAGIC:
            return False
        fpos = len(d) - tail
        if d[fpos] != OP_FOOTER:
            return False
        mv = memoryview(d)
        summary_start = parse(mcap_records.Footer, mv[fpos + REC_LEN : fpos + FOOTER_LEN]
                              ).summary_start
        if summary_start == 0:
            return True  # a complete file without summary section
        if not len(MCAP_MAGIC) <= summary_start <= fpos:
            return False
        try:
            pos = summary_start
            for op, start, end in walk(d, summary_start, fpos):
                body = mv[start + REC_LEN : end]
                if op == OP_SCHEMA:
                    self._schema(body)
                elif op == OP_CHANNEL:
                    self._channel(body)
                elif op == OP_STATISTICS:
                    stats = parse(mcap_records.Statistics, body)
                    self.summary_counts = dict(stats.channel_message_counts)
                pos = end
            if pos != fpos:
                raise ValueError("a summary record runs past its section")
        except PARSE_ERRORS:
            self.schemas.clear()
            self.channels.clear()
            self.summary_counts = None
            return False
        return True

    def _records(self, start: int, end: int) -> Iterator[tuple[int, memoryview, int]]:
        """Top-level records in [start, end) (:func:`~seca_ros.io.bag.records.walk`);
        on a broken record, warn and resync at the next plausible chunk. A chunk cut
        short comes as ``-OP_CHUNK`` with the bytes up to the next chunk (or the end)."""
        d = self.data
        mv = memoryview(d)
        pos = start
        while pos < end:
            for op, rstart, rend in walk(d, pos, end):
                if op == 0:
                    break
                yield op, mv[rstart + REC_LEN : rend], rstart
                if op == OP_DATA_END:
                    return
                pos = rend
            if pos >= end:
                return
            if pos + REC_LEN > end:
                self._lose(pos, end, "an incomplete record header")
                return
            nxt = self._next_chunk(pos + 1, end)
            if d[pos] == OP_CHUNK and nxt - pos > REC_LEN + _CHUNK_HEAD + 12:
                yield -OP_CHUNK, mv[pos + REC_LEN : nxt], pos  # salvaged by chunks()
            else:
                self._lose(pos, nxt, "a truncated or corrupt record")
            pos = nxt

    def _lose(self, start: int, end: int, what: str) -> None:
        if end > start:
            self.lost_bytes += end - start
            self.warnings.append(
                f"{self.path.name}: {end - start} bytes skipped at offset {start} ({what})"
            )

    def _next_chunk(self, pos: int, end: int) -> int:
        """Offset of the next record that parses as a chunk header, else ``end``."""
        d = self.data
        head = REC_LEN + _CHUNK_HEAD
        while True:
            pos = d.find(b"\x06", pos, end)
            if pos < 0 or pos + head + 12 > end:
                return end
            ln = U64.unpack_from(d, pos + 1)[0]
            if pos + REC_LEN + ln <= end and ln >= _CHUNK_HEAD + 12:
                (clen,) = U32.unpack_from(d, pos + head)
                if clen <= 4:
                    comp = d[pos + head + 4 : pos + head + 4 + clen]
                    if comp in (b"", b"zstd", b"lz4"):
                        rlen = U64.unpack_from(d, pos + head + 4 + clen)[0]
                        if rlen == ln - _CHUNK_HEAD - 12 - clen:
                            return pos
            pos += 1

    def _schema(self, body: memoryview) -> None:
        sc = parse(mcap_records.Schema, body)
        self.schemas[sc.id] = (sc.name, sc.encoding, bytes(sc.data))

    def _channel(self, body: memoryview) -> None:
        c = parse(mcap_records.Channel, body)
        schema = self.schemas.get(c.schema_id)
        msgtype, foreign = schema[0] if schema else "", ""
        if c.message_encoding != "cdr":
            foreign = f"message encoding {c.message_encoding!r}"
        elif schema is None:
            foreign = "no schema"
        elif schema[1] not in ROS_SCHEMA_ENCODINGS:
            foreign = f"schema encoding {schema[1]!r}"
        else:
            try:
                msgtype = normalize_type(schema[0])
            except MessageDefinitionError:
                foreign = f"type name {schema[0]!r}"
        self.channels[c.id] = Channel(
            c.id, c.topic, msgtype, c.metadata.get("offered_qos_profiles", ""), c.schema_id,
            c.metadata, c.message_encoding, foreign,
        )

    # -- data section
    def chunks(self) -> Iterator[Chunk]:
        """Every readable chunk in file order, its schemas and channels registered;
        messages outside chunks come as pseudo-chunks of up to 4096 records."""
        pending: Chunk | None = None
        loose: list[bytes] = []
        for op, body, pos in self._records(len(MCAP_MAGIC), len(self.data)):
            try:
                if op == OP_MESSAGE_INDEX and pending is not None:
                    if not pending.damaged:
                        (cid,) = U16.unpack_from(body, 0)
                        pending.indexes[cid] = bytes(body[2:])
                    continue
                if pending is not None:
                    self._chunk_meta(pending)
                    yield pending
                    pending = None
                    # the chunk was used: its pages go (bounded memory, any file size)
                    self._released = inputs.release_pages(self.data, self._released, pos)
                if op in (OP_CHUNK, -OP_CHUNK):
                    pending = self._chunk(body, pos, cut=op < 0)
                elif op == OP_HEADER:
                    header = parse(mcap_records.Header, body)
                    self.profile, self.library = header.profile, header.library
                elif op == OP_SCHEMA:
                    self._schema(body)
                elif op == OP_CHANNEL:
                    self._channel(body)
                elif op == OP_MESSAGE and len(body) >= MSG_LEN:
                    loose.append(REC.pack(op, len(body)) + bytes(body))
                    if len(loose) >= 4096:
                        yield self._loose_chunk(loose)
                        loose = []
            except PARSE_ERRORS as exc:
                self._lose(pos, pos + REC_LEN + len(body), f"an unreadable record: {exc}")
        if pending is not None:
            self._chunk_meta(pending)
            yield pending
        if loose:
            yield self._loose_chunk(loose)
        if self.bad_indexes:
            self.warnings.append(
                f"{self.path.name}: {self.bad_indexes} chunk(s) with a message index that "
                "contradicts the records; read record by record (nothing skipped)"
            )

    def _loose_chunk(self, records: list[bytes]) -> Chunk:
        times = [MSG.unpack_from(r, REC_LEN)[2] for r in records]
        return Chunk(min(times), max(times), b"".join(records), "")

    def _chunk(self, body: memoryview, pos: int, cut: bool = False) -> Chunk:
        c = parse_chunk(body)
        comp, raw, usize = c.compression, c.data, c.uncompressed_size
        start, end, crc = c.message_start_time, c.message_end_time, c.uncompressed_crc
        if comp not in COMPRESSIONS:
            raise ValueError(f"unknown chunk compression {comp!r}")
        problem = ""
        if cut:
            problem = f"cut short ({len(raw)} bytes of compressed records left)"
            records = decompress_prefix(comp, raw)
        else:
            try:
                records = decompress(comp, raw, usize)
            except Exception as exc:  # noqa: BLE001 - any codec error: salvage the prefix
                problem = f"does not decompress ({str(exc).splitlines()[0] if str(exc) else exc!r})"
                records = decompress_prefix(comp, raw)
        if not problem and len(records) != usize:
            problem = f"decompresses to {len(records)} bytes, not {usize}"
        if not problem and crc and zlib.crc32(records) != crc:
            problem = "fails its CRC (messages kept may be damaged)"
        chunk = Chunk(start, end, records, comp)
        if problem:
            chunk.records, kept, skipped = self._salvage(records, start, end)
            chunk.damaged = True
            missing = max(0, usize - len(records))
            self.lost_bytes += skipped + missing
            self.warnings.append(
                f"{self.path.name}: chunk at offset {pos} {problem}: {kept} messages recovered"
                f", {skipped + missing} of {usize} bytes skipped"
            )
        return chunk

    def _plausible(self, buf: bytes, pos: int, t0: int, t1: int) -> int:
        """End of the record at ``pos`` if it parses as a chunk record (a schema, a
        channel, or a message of a known channel within [t0, t1]), else 0."""
        end = record_end(buf, pos, len(buf))
        if not end:
            return 0
        op = buf[pos]
        if op == OP_MESSAGE:
            if end - pos < DATA_OFFSET:
                return 0
            cid, _seq, log_t, _pub = MSG.unpack_from(buf, pos + REC_LEN)
            if cid not in self.channels or (t0 <= t1 and not t0 <= log_t <= t1):
                return 0
            return end
        body = memoryview(buf)[pos + REC_LEN : end]
        try:
            if op == OP_SCHEMA:
                # a schema must be its record exactly (no trailing bytes)
                sc = parse(mcap_records.Schema, body, whole=True)
                ok = sc.id != 0 and sc.name
                ok = ok and (sc.id not in self.schemas or self.schemas[sc.id][0] == sc.name)
                return end if ok else 0
            if op == OP_CHANNEL:
                # a channel must not redefine a known id differently (garbage that parses
                # as a channel would otherwise relabel every later message of that id)
                c = parse(mcap_records.Channel, body, whole=True)
                known = self.channels.get(c.id)
                ok = c.topic.startswith("/") and (c.schema_id == 0 or c.schema_id in self.schemas)
                ok = ok and (known is None or (known.topic, known.schema_id) == (c.topic,
                                                                                 c.schema_id))
                return end if ok else 0
        except PARSE_ERRORS:
            return 0
        return 0

    def _salvage(self, buf: bytes, t0: int, t1: int) -> tuple[bytes, int, int]:
        """(the records of ``buf`` that parse, messages kept, bytes skipped)."""
        out: list[bytes] = []
        kept = skipped = 0
        pos, n = 0, len(buf)
        while pos + REC_LEN <= n:
            end = self._plausible(buf, pos, t0, t1)
            # a message is kept only if another record (or the chunk's end) follows it:
            # garbage that starts inside a payload is then caught with that payload;
            # schemas and channels are checked strictly enough on their own
            if end and (
                buf[pos] != OP_MESSAGE or end == n or self._plausible(buf, end, t0, t1)
            ):
                op = buf[pos]
                if op in (OP_SCHEMA, OP_CHANNEL):  # register only what is kept
                    (self._schema if op == OP_SCHEMA else self._channel)(
                        memoryview(buf)[pos + REC_LEN : end]
                    )
                out.append(buf[pos:end])
                kept += buf[pos] == OP_MESSAGE
                pos = end
                continue
            nxt = pos + 1
            while True:  # resync: the next byte that starts a plausible record
                found = [i for i in (buf.find(b"\x05", nxt), buf.find(b"\x04", nxt)) if i >= 0]
                if not found:
                    nxt = n
                    break
                nxt = min(found)
                if self._plausible(buf, nxt, t0, t1):
                    break
                nxt += 1
            skipped += nxt - pos
            pos = nxt
        skipped += n - pos
        return b"".join(out), kept, skipped

    def _chunk_meta(self, chunk: Chunk) -> None:
        """Register the schema and channel records of a chunk (they may sit anywhere
        in it: a topic added mid-chunk) and check its message indexes. With sound
        indexes the non-message records are found as the gaps between indexed
        messages, with numpy, so only those few are parsed in Python."""
        buf = chunk.records
        regions: list[tuple[int, int]] | None = None
        if chunk.indexes:
            regions = self._index_regions(chunk)
            if regions is None:
                self.bad_indexes += 1
                chunk.indexes.clear()
        chunk.index_ok = regions is not None
        if regions is None:
            regions = [(0, len(buf))]
        mv = memoryview(buf)
        unindexed = 0
        for start, stop in regions:
            for op, pos, end in walk(buf, start, stop):
                try:
                    if op == OP_SCHEMA:
                        self._schema(mv[pos + REC_LEN : end])
                    elif op == OP_CHANNEL:
                        self._channel(mv[pos + REC_LEN : end])
                except PARSE_ERRORS as exc:
                    self.warnings.append(f"{self.path.name}: an unreadable chunk record: {exc}")
                if op == OP_MESSAGE:
                    unindexed += 1
        # a file cut inside the index records after a chunk leaves some channels unindexed
        chunk.index_complete = chunk.index_ok and unindexed == 0

    @staticmethod
    def _index_regions(chunk: Chunk) -> list[tuple[int, int]] | None:
        """The gaps between indexed messages, or ``None`` when an index contradicts
        the records (then it is not used at all)."""
        buf = chunk.records
        arr = np.frombuffer(buf, np.uint8)
        parts = []
        for cid, idx in chunk.indexes.items():
            offs = index_offsets(idx)
            if offs is None:
                return None
            if offs.size:
                if offs.min() < 0 or offs.max() + DATA_OFFSET > len(buf):
                    return None
                same = rows(arr, offs + REC_LEN, 2).view("<u2")[:, 0]  # the channel id
                if not ((arr[offs] == OP_MESSAGE) & (same == cid)).all():
                    return None
            parts.append(offs)
        allo = np.sort(np.concatenate(parts)) if parts else np.zeros(0, np.int64)
        if not allo.size:
            return [(0, len(buf))]
        lens = gather_u64(arr, allo + 1)
        if (lens > len(buf)).any():
            return None
        ends = allo + REC_LEN + lens.astype(np.int64)
        if ends[-1] > len(buf) or (ends[:-1] > allo[1:]).any():
            return None  # overlapping or repeated entries
        starts = np.concatenate(([0], ends))
        stops = np.concatenate((allo, [len(buf)]))
        gap = np.flatnonzero(starts < stops)
        return list(zip(starts[gap].tolist(), stops[gap].tolist(), strict=True))
