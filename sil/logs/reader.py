"""Read a formation-sil flight log (see :mod:`sil.logs.recording`), complete or cut short.

A log whose writer finished has a summary: metadata, attachments and channel counts come from
its indexes. A log whose writer was killed has none: it is read front to back up to its last
complete chunk, :attr:`LogContents.truncated` is set and a warning says where it stops.

Every chunk's CRC is checked (MCAP's ``uncompressed_crc``).  A chunk that fails it, or does not
decompress, is *corrupt*, not the end of the file: it is skipped, with a warning naming it and
the stretch of log time it held, and the chunks after it are read
(:attr:`LogContents.corrupt_chunks`).  A record whose framing is broken in a file that still
ends with MCAP's magic is corruption too, and an error (no way to find the next record).

Messages are returned in log-time order (ties in file order) in both cases.
"""

from __future__ import annotations

import heapq
import importlib
import json
import os
import struct
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

from mcap.exceptions import McapError
from mcap.reader import SeekingReader
from mcap.records import (
    Attachment,
    Channel,
    Chunk,
    DataEnd,
    Footer,
    Header,
    Message,
    Metadata,
    Schema,
)
from mcap.stream_reader import StreamReader, breakup_chunk

from sil.logs.recording import LOG_FORMAT, METADATA_NAME
from sil.wire.messages import message_class
from sil.wire.topics import parse_uav_topic

__all__ = [
    "ChannelInfo",
    "LogContents",
    "LogError",
    "LogMessage",
    "decode",
    "read_log",
]

_MAGIC = b"\x89MCAP0\r\n"
_FOOTER_AND_MAGIC = 1 + 8 + 8 + 8 + 4 + 8  # footer record (opcode, length, body) + magic


class LogError(Exception):
    """The file is not a readable formation-sil flight log (the message is one line)."""


@dataclass(frozen=True)
class LogMessage:
    """One message of the log."""

    topic: str
    log_time_ns: int
    schema_name: str
    data: bytes
    message_encoding: str = "protobuf"


@dataclass(frozen=True)
class ChannelInfo:
    """One channel of the log and how many of its messages are readable."""

    topic: str
    schema_name: str
    message_encoding: str
    count: int


@dataclass
class LogContents:
    """What :func:`read_log` found.

    Attributes
    ----------
    path : Path
        The file.
    library : str
        The MCAP header's writer identification.
    metadata : dict of str to dict of str to str
        The metadata records by name (``"formation-sil"``, ``"run"``, ``"scenario"``, ...).
    attachments : dict of str to bytes
        Embedded files by name.
    channels : dict of str to ChannelInfo
        Channels by topic (MCAP topics, with their leading ``/``).
    truncated : bool
        The file ends before its summary (the writer did not finish): only the complete chunks
        were read.
    warnings : list of str
        One line per problem met while reading.
    corrupt_chunks : list of int
        File offsets of the chunks that failed their CRC (skipped by :meth:`messages`).
    """

    path: Path
    library: str
    metadata: dict[str, dict[str, str]]
    attachments: dict[str, bytes]
    channels: dict[str, ChannelInfo]
    truncated: bool
    warnings: list[str] = field(default_factory=list)
    corrupt_chunks: list[int] = field(default_factory=list)
    _chunk_starts: list[tuple[int, int]] = field(default_factory=list, repr=False)

    @property
    def n_uavs(self) -> int:
        """Number of vehicles of the run."""
        return int(self.metadata[METADATA_NAME].get("n_uavs", "0"))

    def messages(self, topics: Iterable[str] | None = None) -> Iterator[LogMessage]:
        """The messages of ``topics`` (all if ``None``), in log-time order.

        Parameters
        ----------
        topics : iterable of str, optional
            MCAP topics; a missing leading ``/`` is added (``"uav/1/state"`` works).

        Raises
        ------
        LogError
            A complete file turned out to be corrupt part-way (a truncated file just ends).
        """
        wanted = None if topics is None else {t if t.startswith("/") else f"/{t}" for t in topics}
        with open(self.path, "rb") as stream:
            yield from _ordered_messages(stream, wanted, self._chunk_starts, self.truncated,
                                         self.path, set(self.corrupt_chunks))


def read_log(path: str | os.PathLike[str]) -> LogContents:
    """Open a flight log and read its metadata, attachments and channel list.

    Parameters
    ----------
    path : path-like
        The ``.mcap`` file.

    Returns
    -------
    LogContents
        Its contents; iterate :meth:`LogContents.messages` for the messages.

    Raises
    ------
    LogError
        The file cannot be opened, is not an MCAP file, is corrupt before its first complete
        chunk, or was not written by formation-sil.
    """
    path = Path(path)
    try:
        stream = open(path, "rb")  # noqa: SIM115 - closed below
    except OSError as exc:
        raise LogError(f"cannot read {path}: {exc.strerror or type(exc).__name__}") from None
    with stream:
        if stream.read(len(_MAGIC)) != _MAGIC:
            raise LogError(f"{path} is not an MCAP file")
        size = stream.seek(0, os.SEEK_END)
        contents = None
        if size >= 2 * len(_MAGIC) + _FOOTER_AND_MAGIC:
            stream.seek(-len(_MAGIC), os.SEEK_END)
            if stream.read(len(_MAGIC)) == _MAGIC:
                contents = _from_summary(stream, path)
        if contents is None:
            contents = _from_scan(stream, path)
        else:
            _check_chunks(stream, contents)
    info = contents.metadata.get(METADATA_NAME)
    if info is None or not info.get("format", "").startswith(LOG_FORMAT.split("/")[0]):
        raise LogError(f"{path} was not written by formation-sil (no {METADATA_NAME!r} metadata)")
    if info["format"] != LOG_FORMAT:
        contents.warnings.append(
            f"{path}: log format {info['format']!r}, this reader knows {LOG_FORMAT!r}"
        )
    _check_metadata(contents)
    return contents


def _check_metadata(contents: LogContents) -> None:
    """What the log says of itself against what it holds, before any reader sizes anything by
    it: ``n_uavs`` an integer of 1..255, the run configuration's the same, and no channel of a
    UAV beyond it (a crafted ``n_uavs: "100000"`` is refused, not allocated)."""
    from sil.wire.runspec import MAX_UAVS, RunSpec

    path = contents.path
    text = contents.metadata[METADATA_NAME].get("n_uavs", "")
    if not (text.isdigit() and 1 <= int(text) <= MAX_UAVS):
        raise LogError(f"{path}: its metadata says n_uavs = {text[:20]!r}, not 1..{MAX_UAVS}")
    n = int(text)
    spec = contents.metadata.get("spec", {}).get("json")
    if spec is not None:
        try:
            declared = RunSpec.from_json(spec).n_uavs
        except ValueError as exc:
            raise LogError(f"{path}: its run configuration is unreadable: {exc}") from None
        if declared != n:
            raise LogError(f"{path}: its metadata says {n} UAVs, its run configuration "
                           f"{declared}")
    uavs = {parsed[0] for topic in contents.channels
            if (parsed := parse_uav_topic(topic.lstrip("/"))) is not None}
    beyond = sorted(uav for uav in uavs if not 1 <= uav <= n)
    if beyond:
        raise LogError(f"{path}: its metadata says {n} UAVs but it holds channels of UAV "
                       f"{beyond[0]}")


def decode(msg: LogMessage) -> Any:
    """The message object of a :class:`LogMessage`.

    Returns
    -------
    object
        For protobuf channels the message (``sil.*`` via :func:`sil.wire.messages.message_class`,
        ``foxglove.*`` via ``foxglove_schemas_protobuf``); for JSON channels a ``dict``.

    Raises
    ------
    LogError
        Unknown schema or undecodable bytes.
    """
    if msg.message_encoding == "json":
        try:
            return json.loads(msg.data)
        except ValueError as exc:
            raise LogError(f"{msg.topic}: invalid JSON at {msg.log_time_ns} ns: {exc}") from None
    if msg.message_encoding != "protobuf":
        raise LogError(f"{msg.topic}: no decoder for message encoding {msg.message_encoding!r}")
    cls = _protobuf_class(msg.schema_name)
    try:
        return cls.FromString(msg.data)
    except Exception as exc:  # protobuf's DecodeError
        raise LogError(f"{msg.topic}: undecodable {msg.schema_name}: {exc}") from None


# ---------------------------------------------------------------------------- internals

_CLASSES: dict[str, Any] = {}


def _protobuf_class(schema_name: str) -> Any:
    cls = _CLASSES.get(schema_name)
    if cls is not None:
        return cls
    package, _, name = schema_name.partition(".")
    try:
        if package == "sil":
            cls = message_class(name)
        elif package == "foxglove":
            cls = getattr(importlib.import_module(f"foxglove_schemas_protobuf.{name}_pb2"), name)
    except (KeyError, ImportError, AttributeError):
        cls = None
    if cls is None:
        raise LogError(f"no decoder for schema {schema_name!r}")
    _CLASSES[schema_name] = cls
    return cls


#: What a cut or damaged file makes the mcap readers raise.
_READ_ERRORS = (McapError, struct.error, ValueError, EOFError, UnicodeDecodeError, KeyError,
                MemoryError, OSError, IndexError)


def _zstd_errors() -> tuple[type[BaseException], ...]:
    out: list[type[BaseException]] = []
    try:
        import zstandard

        out.append(zstandard.ZstdError)
    except ImportError:  # pragma: no cover
        pass
    try:
        import lz4.frame  # noqa: F401

        out.append(RuntimeError)  # lz4 raises RuntimeError on a cut frame
    except ImportError:  # pragma: no cover
        pass
    return tuple(out)


_ERRORS = _READ_ERRORS + _zstd_errors()


def _from_summary(stream: IO[bytes], path: Path) -> LogContents | None:
    """The contents of a finished log from its summary (``None``: no usable summary)."""
    try:
        # The data section's CRC is not checked here: one bad chunk would hide the summary;
        # each chunk's own CRC is (_check_chunks).
        reader = SeekingReader(stream, validate_crcs=False)
        summary = reader.get_summary()
        if summary is None or summary.statistics is None:
            return None
        header = reader.get_header()
        metadata = {m.name: dict(m.metadata) for m in reader.iter_metadata()}
        attachments = {a.name: bytes(a.data) for a in reader.iter_attachments()}
    except _ERRORS:
        return None
    counts = summary.statistics.channel_message_counts
    channels: dict[str, ChannelInfo] = {}
    for channel in summary.channels.values():
        schema = summary.schemas.get(channel.schema_id)
        _merge_channel(channels, channel, schema, counts.get(channel.id, 0))
    starts = sorted((c.chunk_start_offset, c.message_start_time) for c in summary.chunk_indexes)
    return LogContents(path, header.library, metadata, attachments, channels, False,
                       _chunk_starts=starts)


def _chunk_problem(chunk: Chunk) -> str:
    """Why ``chunk`` cannot be read ("" when it can): CRC or decompression."""
    try:
        breakup_chunk(chunk, validate_crc=True)
    except _ERRORS as exc:
        return str(exc).splitlines()[0] if str(exc) else type(exc).__name__
    return ""


def _corrupt_warning(path: Path, number: int, total: int, offset: int, chunk: Chunk,
                     why: str) -> str:
    return (f"{path}: chunk {number} of {total} (byte {offset}) is corrupt ({why}): its "
            f"messages from t = {chunk.message_start_time / 1e9:.2f} s to "
            f"{chunk.message_end_time / 1e9:.2f} s are not read; the chunks after it are")


def _check_chunks(stream: IO[bytes], contents: LogContents) -> None:
    """Check every chunk of a finished log; note the corrupt ones (offsets and warnings)."""
    starts = [offset for offset, _ in contents._chunk_starts]
    for number, offset in enumerate(starts, start=1):
        stream.seek(offset)
        try:
            record = next(iter(StreamReader(stream, skip_magic=True, emit_chunks=True,
                                            validate_crcs=False).records))
        except (StopIteration, *_ERRORS) as exc:
            raise LogError(f"{contents.path} is corrupt: chunk {number} of {len(starts)} (byte "
                           f"{offset}) cannot be parsed ({exc})") from None
        why = _chunk_problem(record) if isinstance(record, Chunk) else "not a chunk"
        if why:
            contents.corrupt_chunks.append(offset)
            contents.warnings.append(_corrupt_warning(contents.path, number, len(starts),
                                                      offset, record, why))


def _merge_channel(
    channels: dict[str, ChannelInfo], channel: Channel, schema: Schema | None, count: int
) -> None:
    previous = channels.get(channel.topic)
    channels[channel.topic] = ChannelInfo(
        channel.topic, schema.name if schema is not None else "", channel.message_encoding,
        count + (previous.count if previous is not None else 0),
    )


def _from_scan(stream: IO[bytes], path: Path) -> LogContents:
    """The contents of a log read front to back, up to the first unreadable record."""
    stream.seek(0)
    header: Header | None = None
    metadata: dict[str, dict[str, str]] = {}
    attachments: dict[str, bytes] = {}
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    counts: dict[int, int] = {}
    starts: list[tuple[int, int]] = []
    complete, error = False, None
    corrupt: list[tuple[int, Chunk, str]] = []
    n_messages = 0
    good_offset = len(_MAGIC)
    records = StreamReader(stream, emit_chunks=True, validate_crcs=True).records
    try:
        for record in records:
            inner: list[Any] = [record]
            if isinstance(record, Chunk):
                starts.append((good_offset, record.message_start_time))
                why = _chunk_problem(record)
                if why:  # framed, but its content is damaged: skip it, read on
                    corrupt.append((good_offset, record, why))
                    inner = []
                else:
                    inner = breakup_chunk(record, validate_crc=True)
            for rec in inner:
                if isinstance(rec, Message):
                    counts[rec.channel_id] = counts.get(rec.channel_id, 0) + 1
                    n_messages += 1
                elif isinstance(rec, Channel):
                    channels[rec.id] = rec
                elif isinstance(rec, Schema):
                    schemas[rec.id] = rec
                elif isinstance(rec, Metadata):
                    metadata[rec.name] = dict(rec.metadata)
                elif isinstance(rec, Attachment):
                    attachments[rec.name] = bytes(rec.data)
                elif isinstance(rec, Header):
                    header = rec
                elif isinstance(rec, DataEnd | Footer):
                    complete = True
            good_offset = stream.tell()
            if complete:
                break
    except _ERRORS as exc:
        error = exc
    if header is None:
        reason = f": {error}" if error is not None else ""
        raise LogError(f"{path} is a corrupt MCAP file (no readable header){reason}")
    warnings = [_corrupt_warning(path, starts.index((offset, chunk.message_start_time)) + 1,
                                 len(starts), offset, chunk, why)
                for offset, chunk, why in corrupt]
    if not complete:
        size = stream.seek(0, os.SEEK_END)
        stream.seek(-len(_MAGIC), os.SEEK_END)
        if size > good_offset + len(_MAGIC) and stream.read(len(_MAGIC)) == _MAGIC:
            # The file was finished (it ends with the magic) but a record cannot be parsed.
            raise LogError(f"{path} is corrupt at byte {good_offset}: {error}")
        warnings.append(
            f"{path} is truncated (the writer did not finish): read {n_messages} messages "
            f"in {len(starts) - len(corrupt)} complete chunks, up to byte {good_offset}"
        )
    info: dict[str, ChannelInfo] = {}
    for channel in channels.values():
        _merge_channel(info, channel, schemas.get(channel.schema_id), counts.get(channel.id, 0))
    return LogContents(path, header.library, metadata, attachments, info, not complete,
                       warnings, [offset for offset, _, _ in corrupt], _chunk_starts=starts)


def _ordered_messages(
    stream: IO[bytes],
    topics: set[str] | None,
    chunk_starts: list[tuple[int, int]],
    truncated: bool,
    path: Path,
    corrupt: set[int],
) -> Iterator[LogMessage]:
    """Merge the chunks' messages into log-time order, one chunk in memory at a time.

    ``chunk_starts`` (offset, first log time) of every chunk, in file order, tells when a
    buffered message can no longer be preceded by one of a later chunk.
    """
    # later_min[k]: the smallest message start time of chunks k, k+1, ... (file order)
    later_min = [0] * (len(chunk_starts) + 1)
    later_min[-1] = 2**64
    for k in range(len(chunk_starts) - 1, -1, -1):
        later_min[k] = min(chunk_starts[k][1], later_min[k + 1])
    schemas: dict[int, Schema] = {}
    channels: dict[int, tuple[str, str, str]] = {}
    heap: list[tuple[int, int, LogMessage]] = []
    sequence = 0
    chunk_number = 0

    def take(records: Iterable[Any]) -> None:
        nonlocal sequence
        for rec in records:
            if isinstance(rec, Message):
                channel = channels.get(rec.channel_id)
                if channel is None or (topics is not None and channel[0] not in topics):
                    continue
                heapq.heappush(heap, (rec.log_time, sequence, LogMessage(
                    channel[0], rec.log_time, channel[1], bytes(rec.data), channel[2],
                )))
                sequence += 1
            elif isinstance(rec, Schema):
                schemas[rec.id] = rec
            elif isinstance(rec, Channel):
                schema = schemas.get(rec.schema_id)
                channels[rec.id] = (
                    rec.topic, schema.name if schema is not None else "", rec.message_encoding
                )

    stream.seek(0)
    try:
        for record in StreamReader(stream, emit_chunks=True, validate_crcs=True).records:
            if isinstance(record, Chunk):
                limit = later_min[min(chunk_number, len(chunk_starts))]
                while heap and heap[0][0] <= limit:
                    yield heapq.heappop(heap)[2]
                offset = chunk_starts[chunk_number][0] if chunk_number < len(chunk_starts) else -1
                chunk_number += 1
                if offset not in corrupt:  # a corrupt chunk is skipped, as read_log warned
                    take(breakup_chunk(record, validate_crc=True))
            elif isinstance(record, DataEnd | Footer):
                break
            else:
                take((record,))
            if truncated and chunk_number >= len(chunk_starts) and chunk_starts:
                break  # the scan stopped after this chunk: what follows is unreadable
    except _ERRORS as exc:
        if not truncated:
            raise LogError(f"{path} is corrupt: {exc}") from None
    while heap:
        yield heapq.heappop(heap)[2]
