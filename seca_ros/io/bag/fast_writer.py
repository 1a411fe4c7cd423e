"""A faster ``mcap.Writer`` for the recorder's per-message path (same bytes)."""

from __future__ import annotations

import io
import itertools
import struct
from typing import Any

from mcap.records import MessageIndex
from mcap.writer import CompressionType, Writer

from seca_ros.io.bag.scan import OP_MESSAGE, OP_MESSAGE_INDEX

_MSG_RECORD = struct.Struct("<BQHIQQ")  # a whole Message record header: opcode .. publish time


class FastMessageIndex(MessageIndex):
    """A MessageIndex written with one ``struct.pack`` (mcap's: two calls per message)."""

    def write(self, stream: Any) -> None:
        n = len(self.records)
        stream.start_record(OP_MESSAGE_INDEX)
        stream.write(struct.pack(f"<HI{2 * n}Q", self.channel_id, 16 * n,
                                 *itertools.chain.from_iterable(self.records)))  # fmt: skip
        stream.finish_record()


class FastWriter(Writer):
    """``mcap.Writer`` whose :meth:`add_message` appends a message to the open chunk
    as one packed header plus the payload.

    Why: ``mcap``'s own path builds a ``Message`` object and writes it with eight
    small writes and a seek back to patch the length: :meth:`BagWriter.write` took
    about 10 µs a message with it, 3-4 µs with this one (the recorder process: about
    25 -> 19 µs of CPU a message at 30-40k msgs/s, bench/bench_recorder.py). Same
    bytes, same message index, same statistics (a test compares the files byte for
    byte). It reaches into the writer's private state (mcap 1.x);
    :data:`WRITER_CLASS` falls back to the plain writer when that is not there.
    """

    def add_message(
        self, channel_id: int, log_time: int, data: bytes, publish_time: int, sequence: int = 0
    ) -> None:
        st = self._Writer__statistics
        cb = self._Writer__chunk_builder
        if st.message_count == 0 or log_time < st.message_start_time:
            st.message_start_time = log_time
        if log_time > st.message_end_time:
            st.message_end_time = log_time
        st.channel_message_counts[channel_id] += 1
        st.message_count += 1
        if cb.num_messages == 0 or log_time < cb.message_start_time:
            cb.message_start_time = log_time
        if log_time > cb.message_end_time:
            cb.message_end_time = log_time
        index = cb.message_indices.get(channel_id)
        if index is None:
            index = cb.message_indices[channel_id] = FastMessageIndex(channel_id, [])
        buf = cb.record_writer._buffer
        offset = buf.tell()
        index.records.append((log_time, offset))
        cb.num_messages += 1
        buf.write(
            _MSG_RECORD.pack(
                OP_MESSAGE, 22 + len(data), channel_id, sequence, log_time, publish_time
            )
        )
        buf.write(data)
        if offset + 31 + len(data) > self._Writer__chunk_size:
            self._Writer__maybe_finalize_chunk()


def _fast_writer_works() -> bool:
    """Whether this ``mcap`` has the private state :class:`FastWriter` relies on."""
    try:
        w = FastWriter(io.BytesIO(), chunk_size=1 << 20, compression=CompressionType.NONE)
        cb = w._Writer__chunk_builder
        w._Writer__statistics.channel_message_counts  # noqa: B018 - attribute probes
        w._Writer__maybe_finalize_chunk  # noqa: B018
        return (
            w._Writer__chunk_size == 1 << 20
            and hasattr(cb.record_writer._buffer, "tell")
            and isinstance(cb.message_indices, dict)
            and cb.num_messages == 0
        )
    except (AttributeError, TypeError):
        return False



WRITER_CLASS: type[Writer] = FastWriter if _fast_writer_works() else Writer
