"""An MCAP writer whose ``add_message`` costs one ``struct.pack`` instead of a dozen calls.

The ``mcap`` package's writer is pure Python: each message builds a ``Message`` record object
and writes its fields one ``struct.pack`` at a time, about 10 µs — a quarter of the recorder's
work at 26 messages per tick.  :class:`MessageWriter` keeps the package's writer for everything
else (schemas, channels, chunks, indexes, summary) and writes message records itself, with the
same bookkeeping, so the file is byte for byte what ``mcap.writer.Writer`` writes (tested).  It
relies on that writer's private attributes; when they are not there (another ``mcap`` version),
it falls back to the package's own ``add_message``.
"""

from __future__ import annotations

import struct
from typing import Any

from mcap.records import MessageIndex
from mcap.writer import Writer

__all__ = ["MessageWriter"]

_MESSAGE_OPCODE = 0x05
# opcode, record length, channel id, sequence, log time, publish time (then the data)
_MESSAGE_HEAD = struct.Struct("<BQHIQQ")
_MESSAGE_FIELDS = _MESSAGE_HEAD.size - 9  # the record length counts what follows it


class MessageWriter(Writer):
    """:class:`mcap.writer.Writer` with a fast :meth:`add_message` (same arguments, same bytes)."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        names = ("_Writer__statistics", "_Writer__chunk_builder", "_Writer__chunk_size")
        builder = getattr(self, "_Writer__chunk_builder", None)
        buffer = getattr(getattr(builder, "record_writer", None), "_buffer", None)
        #: Whether message records are written here (else by the package's writer).
        self.fast = (
            all(hasattr(self, name) for name in names)
            and hasattr(buffer, "write")
            and hasattr(builder, "message_indices")
        )

    def add_message(
        self, channel_id: int, log_time: int, data: bytes, publish_time: int, sequence: int = 0
    ) -> None:
        """Add one message to the current chunk (see :meth:`mcap.writer.Writer.add_message`)."""
        if not self.fast:
            super().add_message(channel_id, log_time, data, publish_time, sequence)
            return
        stats = self._Writer__statistics  # type: ignore[attr-defined]
        if stats.message_count == 0 or log_time < stats.message_start_time:
            stats.message_start_time = log_time
        if log_time > stats.message_end_time:
            stats.message_end_time = log_time
        stats.channel_message_counts[channel_id] += 1
        stats.message_count += 1

        chunk = self._Writer__chunk_builder  # type: ignore[attr-defined]
        if chunk.num_messages == 0 or log_time < chunk.message_start_time:
            chunk.message_start_time = log_time
        if log_time > chunk.message_end_time:
            chunk.message_end_time = log_time
        index = chunk.message_indices.get(channel_id)
        if index is None:
            index = chunk.message_indices[channel_id] = MessageIndex(channel_id, [])
        buffer = chunk.record_writer._buffer
        offset = buffer.tell()
        index.records.append((log_time, offset))
        chunk.num_messages += 1
        buffer.write(_MESSAGE_HEAD.pack(
            _MESSAGE_OPCODE, _MESSAGE_FIELDS + len(data), channel_id, sequence, log_time,
            publish_time,
        ))
        buffer.write(data)
        if offset + _MESSAGE_HEAD.size + len(data) > self._Writer__chunk_size:  # type: ignore[attr-defined]
            self._Writer__finalize_chunk()  # type: ignore[attr-defined]
