"""Making a damaged bag whole again (:func:`reindex`, ``seca reindex BAG``).

A recorder killed with SIGKILL (or a power cut, or a truncated copy) leaves
``.mcap`` files without their summary, a split file ``metadata.yaml`` does not
list yet, or no ``metadata.yaml`` at all; a disk error can leave a corrupt chunk
or a broken message index. :func:`reindex` finds every ``.mcap`` of the bag,
rewrites each file that lacks a summary or has damage from every message the
scan recovers (:mod:`seca_ros.io.bag.scan`, foreign channels included), and
writes ``metadata.yaml`` afresh from the files (whatever the old one held).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import BinaryIO

from mcap.writer import Writer

from seca_ros.io.bag import metadata
from seca_ros.io.bag.errors import BagError
from seca_ros.io.bag.layout import bag_files
from seca_ros.io.bag.metadata import Connection, FileStats
from seca_ros.io.bag.reader import foreign_warnings, new_connection
from seca_ros.io.bag.records import message_records
from seca_ros.io.bag.scan import McapFile
from seca_ros.io.bag.writer import COMPRESSION, LIBRARY, PROFILE
from seca_ros.outdir import atomic_file


@dataclass
class ReindexResult:
    """What :func:`reindex` did: files of the bag, those rewritten, messages kept
    (ROS 2 channels), bytes lost, and one warning line per problem found."""

    files: list[str]
    rewritten: list[str]
    messages: int
    lost_bytes: int
    warnings: list[str] = field(default_factory=list)
    metadata_path: Path | None = None  # the metadata.yaml written (a directory bag)


def _scan(f: McapFile) -> tuple[FileStats, dict[int, int]]:
    """Messages per channel and the ROS 2 messages' log-time range of ``f``."""
    stats = FileStats(f.path.name)
    counts: dict[int, int] = {}
    for chunk in f.chunks():
        for log_t, cid, _s, _p, _d in message_records(chunk.records):
            counts[cid] = counts.get(cid, 0) + 1
            ch = f.channels.get(cid)
            if ch is not None and not ch.foreign:
                stats.add(log_t)
    return stats, counts


def _rewrite_file(src: McapFile, out: BinaryIO) -> None:
    """Copy every readable message of ``src`` (every channel) into a complete MCAP
    written to ``out``, with the ``rosbag2`` metadata record of that file."""
    chunks = list(src.chunks())
    compression = next((c.compression for c in chunks if c.compression), "")
    topics: dict[str, Connection] = {}
    stats = FileStats(src.path.name)
    w = Writer(out, compression=COMPRESSION[compression])
    w.start(src.profile or PROFILE, src.library or LIBRARY)
    schema_ids: dict[int, int] = {}
    chan_ids: dict[int, int] = {}

    def channel(cid: int) -> int | None:
        if cid in chan_ids:
            return chan_ids[cid]
        ch = src.channels.get(cid)
        if ch is None:
            return None
        if ch.schema_id not in schema_ids and ch.schema_id in src.schemas:
            name, enc, text = src.schemas[ch.schema_id]
            schema_ids[ch.schema_id] = w.register_schema(name, enc, text)
        chan_ids[cid] = w.register_channel(
            ch.topic, ch.message_encoding, schema_ids.get(ch.schema_id, 0), ch.metadata
        )
        return chan_ids[cid]

    for cid in sorted(src.channels):
        channel(cid)
    unknown = 0
    for chunk in chunks:
        for log_t, cid, seq, pub_t, data in message_records(chunk.records):
            new = channel(cid)
            if new is None:
                unknown += 1
                continue
            w.add_message(new, log_t, bytes(data), pub_t, seq)
            ch = src.channels[cid]
            if not ch.foreign:
                topics.setdefault(ch.topic, new_connection(ch)).count += 1
                stats.add(log_t)
    if unknown:
        src.warnings.append(
            f"{src.path.name}: {unknown} messages of channels never defined skipped"
        )
    info = metadata.metadata_dict(topics.values(), [stats])
    w.add_metadata("rosbag2", {"serialized_metadata": metadata.dump(info)})
    w.finish()


def reindex(path: str | os.PathLike[str]) -> ReindexResult:
    """Rewrite every file of the bag at ``path`` that lacks a summary or has damage,
    and write its ``metadata.yaml`` from the files (a directory bag). Raises
    :class:`BagError` (one line) when no file is readable."""
    found = bag_files(path)
    path = found.path  # the bag itself (a directory holding one bag names it)
    topics: dict[str, Connection] = {}
    all_stats: list[FileStats] = []
    rewritten: list[str] = []
    warnings = list(found.warnings)
    lost = 0
    damaged: list[McapFile] = []
    for p in found.files:  # scan everything first: nothing is rewritten for a hopeless bag
        try:
            f = McapFile(p)
        except BagError as exc:
            warnings.append(str(exc))
            continue
        stats, counts = _scan(f)
        if not f.has_summary or f.warnings:
            damaged.append(f)
        lost += f.lost_bytes
        warnings.extend(w for w in f.warnings if w not in warnings)
        warnings.extend(foreign_warnings(f, counts))
        all_stats.append(stats)
        for cid, ch in f.channels.items():
            if not ch.foreign:
                topics.setdefault(ch.topic, new_connection(ch)).count += counts.get(cid, 0)
    if not all_stats:
        raise BagError(f"bag {path} has no readable file: {'; '.join(warnings)}")
    total = sum(st.count for st in all_stats)
    if total == 0 and (damaged or len(all_stats) < len(found.files)):
        raise BagError(f"bag {path} has no readable messages: {warnings[0] if warnings else ''}")
    for f in damaged:
        try:
            # a unique temporary name beside it, renamed over it when complete
            with atomic_file(f.path) as out:
                _rewrite_file(McapFile(f.path), out)
        except OSError as exc:
            raise BagError(f"cannot rewrite {f.path}: {exc.strerror or exc}") from exc
        rewritten.append(f.path.name)
    metadata_path = None
    if path.is_dir():
        metadata_path = path / metadata.METADATA_FILE
        old = found.metadata or {}
        custom = old.get("custom_data") if isinstance(old.get("custom_data"), dict) else None
        info = metadata.metadata_dict(topics.values(), all_stats, custom)
        try:
            metadata.write_metadata_yaml(path, info)
        except OSError as exc:
            target = path / metadata.METADATA_FILE
            raise BagError(f"cannot write {target}: {exc.strerror or exc}") from exc
    return ReindexResult(
        [s.path for s in all_stats], rewritten, sum(s.count for s in all_stats), lost, warnings,
        metadata_path,
    )
