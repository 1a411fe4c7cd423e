"""BLF salvage: the whole, readable objects of a possibly damaged ``.blf`` re-framed
as a clean BLF stream that python-can's public :class:`can.BLFReader` parses, damage
counted in a :class:`~seca_ros.io.can_log_report.LogReport`."""

from __future__ import annotations

import io
import struct
import zlib
from collections.abc import Iterator
from pathlib import Path
from typing import Any, BinaryIO

import can

from seca_ros.errors import CanLogError, one_line
from seca_ros.io.can_log_report import LogReport

# The BLF object framing (Vector's Binary Logging Format, as python-can's BLFWriter
# writes it and its BLFReader reads it): a file header ("LOGG", its size, ..., the file
# size at byte 16), then objects, each "LOBJ", header size, header version, object size,
# object type; log containers (type 10) hold the frame objects, zlib-compressed or not.
_FILE_HEADER = struct.Struct("<4sL8xQ")        # signature, header size, file size
_FILE_HEADER_MIN = 72                          # the fixed part python-can unpacks
_OBJ_HEADER = struct.Struct("<4sHHLL")
_CONTAINER = struct.Struct("<H6xL4x")          # compression method, uncompressed size
_LOG_CONTAINER = 10
_NO_COMPRESSION, _ZLIB_DEFLATE = 0, 2
_OBJ_SIGNATURE = b"LOBJ"


class _BLFSalvage:
    """The whole, readable objects of a possibly damaged ``.blf``, re-framed as a clean
    BLF stream that python-can's public :class:`can.BLFReader` parses.

    Damage is confined to where it is: a zlib stream damaged in the middle gives the
    objects decompressed before the damage; an object inside a container whose framing
    is broken is skipped up to the next object signature; an outer object without its
    ``LOBJ`` signature (garbage bytes) is skipped up to the next signature; a file
    shorter than its header says (a logger that died) is reported. Each goes to
    ``report``. Objects straddle containers: a container's unfinished last object is
    completed by the next one's first bytes, except after damage, where the next
    container is read from its first signature."""

    def __init__(self, f: BinaryIO, path: Path, report: LogReport) -> None:
        self.f = f
        self.report = report
        head = f.read(_FILE_HEADER_MIN)
        if len(head) < _FILE_HEADER_MIN or head[:4] != b"LOGG":
            raise CanLogError(f"{path}: not a readable BLF file (no BLF file header)")
        _sig, header_size, self.file_size = _FILE_HEADER.unpack_from(head)
        rest = f.read(max(0, header_size - _FILE_HEADER_MIN))
        # a header cut short is padded: python-can then reads it whole, and no object
        self.header = (head + rest).ljust(max(header_size, _FILE_HEADER_MIN), b"\0")
        self._tail = b""
        self._after_damage = False

    def stream(self) -> BinaryIO:
        """The clean BLF: the file header, then one uncompressed container per
        container of the file, holding its whole objects."""
        return io.BufferedReader(_ChunkStream(self._chunks()))

    def _chunks(self) -> Iterator[bytes]:
        yield self.header
        for objects in self._containers():
            if objects:
                size = _OBJ_HEADER.size + _CONTAINER.size + len(objects)
                yield b"".join((_OBJ_HEADER.pack(_OBJ_SIGNATURE, _OBJ_HEADER.size, 1, size,
                                                 _LOG_CONTAINER),
                                _CONTAINER.pack(_NO_COMPRESSION, len(objects)), objects,
                                bytes(size % 4)))

    def _containers(self) -> Iterator[bytes]:
        f, report = self.f, self.report
        while True:
            offset = f.tell()
            data = f.read(_OBJ_HEADER.size)
            if not data:
                return
            if len(data) < _OBJ_HEADER.size:
                report.bad_block(offset, f"truncated object header ({len(data)} bytes)")
                return
            signature, _, _, obj_size, obj_type = _OBJ_HEADER.unpack(data)
            if signature != _OBJ_SIGNATURE:
                self._after_damage = True
                skipped = self._resync(offset + 1)
                report.bad_block(offset, f"no object signature; {skipped} bytes skipped")
                continue
            want = max(0, obj_size - _OBJ_HEADER.size)
            body = f.read(want)
            f.read(obj_size % 4)  # padding
            if obj_type != _LOG_CONTAINER:
                continue
            damaged = len(body) < want
            if damaged:
                report.bad_block(offset, f"truncated container ({len(body)} of {want} "
                                 f"bytes): its readable frames kept")
            if len(body) < _CONTAINER.size:
                continue
            method, _ = _CONTAINER.unpack_from(body)
            payload = body[_CONTAINER.size:]
            if method == _NO_COMPRESSION:
                inner = payload
            elif method == _ZLIB_DEFLATE:
                inner, salvaged = self._inflate(payload, offset)
                damaged = damaged or salvaged
            else:
                report.bad_block(offset, f"unknown compression method {method}; "
                                 f"container skipped")
                continue
            yield self._whole_objects(inner, offset)
            # what follows a damaged container may start inside an object it lost
            self._after_damage = self._after_damage or damaged

    def _whole_objects(self, inner: bytes, offset: int) -> bytes:
        """The whole objects of a container's data (with the unfinished object of the
        container before); the unfinished last one is kept for the next container."""
        if self._after_damage:
            self._after_damage = False
            self._tail = b""
            start = inner.find(_OBJ_SIGNATURE)
            inner = inner[start:] if start >= 0 else b""
        data, self._tail = self._tail + inner, b""
        out, pos, end = [], 0, len(data)
        while True:
            # an object starts within 8 bytes (its padding), as python-can looks for it
            at = data.find(_OBJ_SIGNATURE, pos, pos + 8)
            if at < 0:
                if pos + 8 > end:
                    break                     # the rest continues in the next container
                nxt = data.find(_OBJ_SIGNATURE, pos + 1)
                self.report.bad_block(offset, "damaged object in container (no object "
                                      "signature): skipped to the next object")
                if nxt < 0:
                    pos = end
                    break
                pos = nxt
                continue
            if at + _OBJ_HEADER.size > end:
                pos = at
                break
            obj_size = _OBJ_HEADER.unpack_from(data, at)[3]
            if obj_size < _OBJ_HEADER.size:
                self.report.bad_block(offset, f"damaged object in container (size "
                                      f"{obj_size}): skipped to the next object")
                pos = at + 1
                continue
            if at + obj_size > end:
                pos = at
                break
            out.append(data[at:at + obj_size])
            pos = at + obj_size
        self._tail = data[pos:]
        return b"".join(out)

    def _inflate(self, payload: bytes, offset: int) -> tuple[bytes, bool]:
        """The inflated container and whether it was damaged."""
        try:
            return zlib.decompressobj().decompress(payload), False
        except zlib.error as exc:
            # salvage: what inflates before the damaged byte, in small steps
            z, out, step = zlib.decompressobj(), [], 256
            try:
                for i in range(0, len(payload), step):
                    out.append(z.decompress(payload[i:i + step]))
            except zlib.error:
                pass                          # the damaged byte: what came before is kept
            self.report.bad_block(offset, f"damaged compressed container ({one_line(exc)}):"
                                  f" {sum(map(len, out))} bytes inflated before the damage")
            return b"".join(out), True

    def _resync(self, start: int) -> int:
        """Seek to the next ``LOBJ`` signature at or after ``start``; bytes skipped."""
        f = self.f
        f.seek(start)
        pos, carry = start, b""
        while True:
            chunk = f.read(1 << 16)
            if not chunk:
                return pos - start + len(carry)
            buf = carry + chunk
            i = buf.find(_OBJ_SIGNATURE)
            if i >= 0:
                f.seek(pos - len(carry) + i)
                return pos - len(carry) + i - start + 1
            carry = buf[-3:]
            pos += len(chunk)


class _ChunkStream(io.RawIOBase):
    """A readable binary stream over an iterator of byte strings."""

    def __init__(self, chunks: Iterator[bytes]) -> None:
        self._chunks = chunks
        self._view = memoryview(b"")

    def readable(self) -> bool:
        return True

    def readinto(self, buffer: Any) -> int:
        while not self._view:
            chunk = next(self._chunks, None)
            if chunk is None:
                return 0
            self._view = memoryview(chunk)
        n = min(len(buffer), len(self._view))
        buffer[:n] = self._view[:n]
        self._view = self._view[n:]
        return n


def blf_messages(path: Path, report: LogReport) -> Iterator[can.Message]:
    with path.open("rb") as f:
        salvage = _BLFSalvage(f, path, report)
        size = path.stat().st_size
        if salvage.file_size and size < salvage.file_size:
            report.bad_block(size, f"file truncated: {salvage.file_size - size} of "
                             f"{salvage.file_size} bytes missing")
        yield from can.BLFReader(salvage.stream())
