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

A log is untrusted input: every size it declares is checked before anything is read or
allocated by it, and each refusal is one line (:class:`LogError`, or a corrupt-chunk warning):

- only a regular file is read: a FIFO, a device, a socket or a directory is refused before it
  is opened for reading (so a FIFO never blocks);
- a record (the framing of every MCAP record: a chunk, an attachment, metadata ...) declares at
  most :data:`MAX_RECORD_BYTES` (16 MiB) and no more than the file has left: a longer one is
  corruption, refused before it is read;
- a chunk declares at most :data:`MAX_CHUNK_BYTES` (16 MiB) uncompressed, and at most
  :data:`MAX_CHUNK_RATIO` (1000) times its compressed size (beyond 1 MiB), checked before it is
  decompressed; it is decompressed to its declared size and no further (a chunk that inflates
  past it is corrupt), and holds only schemas, channels and messages.  The recorder writes
  256 KiB chunks that compress about 3 to 1 (three UAVs); with 255 UAVs in a rigid formation
  one message (``/formation/distances``) is 2 MB and its chunk compresses 115 to 1;
- a log has at most :data:`MAX_CHANNELS` (4144) channels (and as many schemas): 16 per UAV for
  the most UAVs a run can have (255; a run writes 9 per UAV) and 64 more of the run's own (it
  writes 6), counted as they are read;
- its metadata and attachments, kept in memory, hold at most :data:`MAX_HELD_BYTES` (16 MiB)
  together (a run attaches its scenario, at most 1 MiB).

The file as a whole has no size bound: it is read one record, one chunk at a time, so what is
held at once is bounded by the above whatever its length.
"""

from __future__ import annotations

import heapq
import importlib
import io
import json
import os
import stat
import struct
import zlib
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, Any

from mcap.data_stream import ReadDataStream
from mcap.exceptions import McapError
from mcap.opcode import Opcode
from mcap.records import (
    Attachment,
    AttachmentIndex,
    Channel,
    Chunk,
    ChunkIndex,
    DataEnd,
    Footer,
    Header,
    McapRecord,
    Message,
    MessageIndex,
    Metadata,
    MetadataIndex,
    Schema,
    Statistics,
    SummaryOffset,
)

from sil.logs.recording import LOG_FORMAT, METADATA_NAME, one_line
from sil.wire.messages import message_class
from sil.wire.runspec import MAX_UAVS
from sil.wire.topics import parse_uav_topic

__all__ = [
    "MAX_CHANNELS",
    "MAX_CHUNK_BYTES",
    "MAX_CHUNK_RATIO",
    "MAX_HELD_BYTES",
    "MAX_RECORD_BYTES",
    "ChannelInfo",
    "LogContents",
    "LogError",
    "LogMessage",
    "decode",
    "read_log",
]

_MAGIC = b"\x89MCAP0\r\n"
_FOOTER_AND_MAGIC = 1 + 8 + 8 + 8 + 4 + 8  # footer record (opcode, length, body) + magic

#: The most bytes one record may declare (any record, a chunk's compressed data included).
MAX_RECORD_BYTES = 16 << 20
#: The most bytes a chunk may declare uncompressed (the recorder writes 256 KiB chunks, and
#: one more message: 2 MB with 255 UAVs).
MAX_CHUNK_BYTES = 16 << 20
#: The most a chunk may declare uncompressed per compressed byte, beyond :data:`_RATIO_FLOOR`
#: (the recorder's chunks compress 3 to 1 with three UAVs, 115 to 1 with 255 in a rigid
#: formation; a chunk of zeros, 30 000 to 1).
MAX_CHUNK_RATIO = 1000
_RATIO_FLOOR = 1 << 20
#: The most channels (and schemas) of a log: 16 per UAV of the most a run has, and 64 more.
MAX_CHANNELS = 16 * MAX_UAVS + 64
#: The most bytes of metadata and attachments a log may hold (they are kept in memory).
MAX_HELD_BYTES = 16 << 20


class LogError(Exception):
    """The file is not a readable formation-sil flight log (the message is one line: what
    would end a line in it, a path's ``\\n`` or ``\\x1e``, is escaped)."""

    def __init__(self, message: str) -> None:
        super().__init__(one_line(message))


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
        File offsets of the chunks that failed their CRC, a bound of this module, or
        decompression (skipped by :meth:`messages`).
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
            A complete file turned out to be corrupt part-way (a truncated file just ends), or
            the path is no longer a regular file.
        """
        wanted = None if topics is None else {t if t.startswith("/") else f"/{t}" for t in topics}
        stream, size = _open_regular(self.path)
        with stream:
            yield from _ordered_messages(stream, size, wanted, self._chunk_starts,
                                         self.truncated, self.path, set(self.corrupt_chunks))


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
        The file cannot be opened, is not a regular file, is not an MCAP file, is corrupt
        before its first complete chunk, declares a size beyond this module's bounds, or was
        not written by formation-sil.
    """
    path = Path(path)
    stream, size = _open_regular(path)
    with stream:
        if stream.read(len(_MAGIC)) != _MAGIC:
            raise LogError(f"{path} is not an MCAP file")
        contents = None
        if size >= 2 * len(_MAGIC) + _FOOTER_AND_MAGIC:
            stream.seek(size - len(_MAGIC))
            if stream.read(len(_MAGIC)) == _MAGIC:
                contents = _from_summary(stream, size, path)
        if contents is None:
            contents = _from_scan(stream, size, path)
        else:
            _check_chunks(stream, size, contents)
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


_KINDS: tuple[tuple[Callable[[int], bool], str], ...] = (
    (stat.S_ISDIR, "a directory"), (stat.S_ISFIFO, "a FIFO"),
    (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
    (stat.S_ISSOCK, "a socket"),
)


def _not_regular(path: Path, mode: int) -> LogError:
    kind = next((name for test, name in _KINDS if test(mode)), "not a file")
    return LogError(f"cannot read {path}: not a regular file ({kind})")


def _open_regular(path: Path) -> tuple[IO[bytes], int]:
    """``path`` opened for reading, and its size; :class:`LogError` when it is not a regular
    file (checked before it is opened, and again on what was opened: a FIFO put there in
    between does not block either, it is opened without waiting for a writer)."""
    try:
        if not stat.S_ISREG(mode := os.stat(path).st_mode):
            raise _not_regular(path, mode)
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC)
    except OSError as exc:
        raise LogError(f"cannot read {path}: {exc.strerror or type(exc).__name__}") from None
    try:
        info = os.fstat(fd)
        if not stat.S_ISREG(info.st_mode):
            raise _not_regular(path, info.st_mode)
        os.set_blocking(fd, True)
        return os.fdopen(fd, "rb"), info.st_size
    except BaseException:
        os.close(fd)
        raise


class _UnreadableError(Exception):
    """A record that cannot be read where it is (the message says why, in one line)."""


class _OversizedError(_UnreadableError):
    """A record that declares more than :data:`MAX_RECORD_BYTES`: no writer of ours makes one,
    so it is corruption wherever it is (not a cut)."""


_RECORD_HEAD = struct.Struct("<BQ")  # opcode, length of what follows
_MESSAGE_HEAD = struct.Struct("<HIQQ")  # channel id, sequence, log time, publish time
_PARSERS: dict[int, Callable[[ReadDataStream, int], McapRecord]] = {
    Opcode.HEADER: lambda s, n: Header.read(s),
    Opcode.FOOTER: lambda s, n: Footer.read(s),
    Opcode.SCHEMA: lambda s, n: Schema.read(s),
    Opcode.CHANNEL: lambda s, n: Channel.read(s),
    Opcode.MESSAGE: lambda s, n: Message.read(s, n),
    Opcode.CHUNK: lambda s, n: Chunk.read(s),
    Opcode.MESSAGE_INDEX: lambda s, n: MessageIndex.read(s),
    Opcode.CHUNK_INDEX: lambda s, n: ChunkIndex.read(s),
    Opcode.ATTACHMENT: lambda s, n: Attachment.read(s),
    Opcode.ATTACHMENT_INDEX: lambda s, n: AttachmentIndex.read(s),
    Opcode.STATISTICS: lambda s, n: Statistics.read(s),
    Opcode.METADATA: lambda s, n: Metadata.read(s),
    Opcode.METADATA_INDEX: lambda s, n: MetadataIndex.read(s),
    Opcode.SUMMARY_OFFSET: lambda s, n: SummaryOffset.read(s),
    Opcode.DATA_END: lambda s, n: DataEnd.read(s),
}
#: What parsing a record's fields out of its (bounded) bytes raises when they are malformed.
_PARSE_ERRORS = (McapError, struct.error, ValueError, KeyError, IndexError, OverflowError)


def _parse(opcode: int, body: bytes) -> McapRecord:
    """The record of ``opcode`` whose bytes (after its opcode and length) are ``body``."""
    try:
        return _PARSERS[opcode](ReadDataStream(io.BytesIO(body)), len(body))
    except _PARSE_ERRORS as exc:
        raise _UnreadableError(f"a malformed {Opcode(opcode).name.lower()} record "
                          f"({_first_line(exc)})") from None


class _Records:
    """The MCAP records of ``stream`` from its current offset, each one's length checked
    against :data:`MAX_RECORD_BYTES` and against what the file (``size`` bytes) has left
    before it is read; ``crc`` continues a CRC-32 of everything read (the data section's)."""

    def __init__(self, stream: IO[bytes], size: int, crc: int | None = None) -> None:
        self.stream, self.size, self.crc = stream, size, crc
        #: The CRC before the last record read (what a data end record states).
        self.crc_before = crc

    def next(self) -> McapRecord:
        """The next record.

        Raises
        ------
        _OversizedError
            Its length is beyond :data:`MAX_RECORD_BYTES`.
        _UnreadableError
            The file ends before it does, its opcode is none of MCAP's, or it is malformed.
        """
        offset = self.stream.tell()
        head = self.stream.read(_RECORD_HEAD.size)
        if len(head) < _RECORD_HEAD.size:
            raise _UnreadableError(f"the file ends inside a record's framing at byte {offset}")
        opcode, length = _RECORD_HEAD.unpack(head)
        if opcode not in _PARSERS:
            raise _UnreadableError(f"byte {offset} is not the start of an MCAP record "
                              f"(opcode {opcode:#04x})")
        if length > MAX_RECORD_BYTES:
            raise _OversizedError(f"its {Opcode(opcode).name.lower()} record at byte {offset} "
                             f"declares {length} bytes, at most {MAX_RECORD_BYTES} are read")
        left = self.size - offset - len(head)
        if length > left:
            raise _UnreadableError(f"the file ends inside the {Opcode(opcode).name.lower()} record "
                              f"at byte {offset} ({length} bytes, {max(left, 0)} left)")
        body = self.stream.read(length)
        if len(body) < length:
            raise _UnreadableError(f"the file ends inside the record at byte {offset}")
        if self.crc is not None:
            self.crc_before = self.crc
            self.crc = zlib.crc32(body, zlib.crc32(head, self.crc))
        return _parse(opcode, body)


def _chunk_data(chunk: Chunk) -> bytes:
    """The uncompressed records of ``chunk``, its declared sizes checked before it is
    decompressed and decompression stopped at its declared size.

    Raises
    ------
    _UnreadableError
        Beyond a bound, undecompressable, of another size than declared, or failing its CRC.
    """
    declared = chunk.uncompressed_size
    if declared > MAX_CHUNK_BYTES:
        raise _UnreadableError(f"it declares {declared} bytes, more than {MAX_CHUNK_BYTES}")
    if declared > max(MAX_CHUNK_RATIO * len(chunk.data), _RATIO_FLOOR):
        raise _UnreadableError(f"it declares {declared} bytes from {len(chunk.data)}, more than "
                          f"{MAX_CHUNK_RATIO} to 1")
    try:
        if chunk.compression == "zstd":
            data = _inflate_zstd(chunk.data, declared)
        elif chunk.compression == "lz4":
            data = _inflate_lz4(chunk.data, declared)
        elif chunk.compression == "":
            data = bytes(chunk.data)
        else:
            raise _UnreadableError(f"unknown compression {chunk.compression[:20]!r}")
    except (RuntimeError, ValueError) as exc:  # lz4's errors
        raise _UnreadableError(f"it does not decompress: {_first_line(exc)}") from None
    if len(data) > declared:
        raise _UnreadableError(f"it inflates past its declared {declared} bytes")
    if len(data) < declared:
        raise _UnreadableError(f"it inflates to {len(data)} bytes, not its declared {declared}")
    if chunk.uncompressed_crc != 0:
        crc = zlib.crc32(data)
        if crc != chunk.uncompressed_crc:
            raise _UnreadableError(f"crc validation failed, expected: {chunk.uncompressed_crc}, "
                              f"calculated: {crc}")
    return data


def _inflate_zstd(data: bytes, declared: int) -> bytes:
    """At most ``declared + 1`` bytes of the zstd frames ``data`` (whatever their headers say:
    a frame that states its content size is decompressed to it by ``zstandard.decompress``,
    whatever the limit it is given)."""
    import zstandard

    out = bytearray()
    try:
        with zstandard.ZstdDecompressor().stream_reader(data, read_across_frames=True) as reader:
            while len(out) <= declared:
                piece = reader.read(declared + 1 - len(out))
                if not piece:
                    break
                out += piece
    except zstandard.ZstdError as exc:
        raise _UnreadableError(f"it does not decompress: {_first_line(exc)}") from None
    return bytes(out)


def _inflate_lz4(data: bytes, declared: int) -> bytes:
    """At most ``declared + 1`` bytes of the lz4 frame ``data`` (and an error when it is cut)."""
    import lz4.frame

    decompressor = lz4.frame.LZ4FrameDecompressor()
    out = decompressor.decompress(data, max_length=declared + 1)
    if len(out) <= declared and not decompressor.eof:
        raise _UnreadableError("its lz4 frame is cut")
    return out


def _chunk_records(chunk: Chunk) -> list[McapRecord]:
    """The schemas, channels and messages of ``chunk`` (:func:`_chunk_data`), each record's
    length checked against what the chunk holds.

    Raises
    ------
    _UnreadableError
        The chunk is beyond a bound or damaged, or holds another kind of record.
    """
    data = _chunk_data(chunk)
    out: list[McapRecord] = []
    position, end = 0, len(data)
    while position < end:
        if end - position < _RECORD_HEAD.size:
            raise _UnreadableError(f"a record is cut at byte {position} of its {end}")
        opcode, length = _RECORD_HEAD.unpack_from(data, position)
        start = position + _RECORD_HEAD.size
        if length > end - start:
            raise _UnreadableError(f"its record at byte {position} declares {length} bytes, "
                              f"{end - start} are left")
        if opcode == Opcode.MESSAGE:
            if length < _MESSAGE_HEAD.size:
                raise _UnreadableError(f"its message at byte {position} is {length} bytes long")
            channel_id, sequence, log_time, publish_time = _MESSAGE_HEAD.unpack_from(data, start)
            out.append(Message(channel_id=channel_id, log_time=log_time,
                               data=data[start + _MESSAGE_HEAD.size:start + length],
                               publish_time=publish_time, sequence=sequence))
        elif opcode in (Opcode.SCHEMA, Opcode.CHANNEL):
            out.append(_parse(opcode, data[start:start + length]))
        else:
            raise _UnreadableError(f"it holds a record of opcode {opcode:#04x} (a chunk holds "
                              "schemas, channels and messages)")
        position = start + length
    return out


class _Held:
    """What a log's metadata and attachments hold in memory, against :data:`MAX_HELD_BYTES`."""

    def __init__(self, path: Path) -> None:
        self.path, self.total = path, 0

    def add(self, record: Metadata | Attachment) -> None:
        if isinstance(record, Metadata):
            size = len(record.name) + sum(len(k) + len(v) for k, v in record.metadata.items())
        else:
            size = len(record.name) + len(record.media_type) + len(record.data)
        self.total += size + 1
        if self.total > MAX_HELD_BYTES:
            raise LogError(f"{self.path} is not a formation-sil flight log: its metadata and "
                           f"attachments hold more than {MAX_HELD_BYTES} bytes")


def _counted(table: dict[int, Any], key: int, value: Any, path: Path, what: str) -> None:
    """``table[key] = value``, refusing the log when ``table`` would hold more than
    :data:`MAX_CHANNELS` entries (``what``: ``"channels"`` or ``"schemas"``)."""
    if key not in table and len(table) >= MAX_CHANNELS:
        raise LogError(f"{path} is not a formation-sil flight log: it holds more than "
                       f"{MAX_CHANNELS} {what}")
    table[key] = value


def _first_line(exc: BaseException) -> str:
    return str(exc).splitlines()[0] if str(exc) else type(exc).__name__


def _from_summary(stream: IO[bytes], size: int, path: Path) -> LogContents | None:
    """The contents of a finished log from its summary (``None``: no usable summary).

    Raises
    ------
    LogError
        Its summary lists more channels or schemas than :data:`MAX_CHANNELS`, or its metadata
        and attachments hold more than :data:`MAX_HELD_BYTES`.
    """
    # The data section's CRC is not checked here: one bad chunk would hide the summary; each
    # chunk's own CRC is (_check_chunks).
    end = size - _FOOTER_AND_MAGIC
    try:
        stream.seek(end)
        footer = _Records(stream, size).next()
        if not isinstance(footer, Footer) or not len(_MAGIC) < footer.summary_start < end:
            return None
        stream.seek(footer.summary_start)
        records = _Records(stream, size)
        schemas: dict[int, Schema] = {}
        channels: dict[int, Channel] = {}
        chunk_indexes: list[ChunkIndex] = []
        indexes: list[MetadataIndex | AttachmentIndex] = []
        statistics = None
        while stream.tell() < end:
            record = records.next()
            if isinstance(record, Schema):
                _counted(schemas, record.id, record, path, "schemas")
            elif isinstance(record, Channel):
                _counted(channels, record.id, record, path, "channels")
            elif isinstance(record, ChunkIndex):
                chunk_indexes.append(record)
            elif isinstance(record, MetadataIndex | AttachmentIndex):
                indexes.append(record)
            elif isinstance(record, Statistics):
                statistics = record
        if statistics is None or not _chunks_apart(chunk_indexes, footer.summary_start):
            return None
        stream.seek(len(_MAGIC))
        header = _Records(stream, size).next()
        if not isinstance(header, Header):
            return None
        held = _Held(path)
        metadata: dict[str, dict[str, str]] = {}
        attachments: dict[str, bytes] = {}
        for index in indexes:
            stream.seek(index.offset)
            record = _Records(stream, size).next()
            wanted = Metadata if isinstance(index, MetadataIndex) else Attachment
            if not isinstance(record, wanted):
                return None
            held.add(record)
            if isinstance(record, Metadata):
                metadata[record.name] = dict(record.metadata)
            else:
                attachments[record.name] = bytes(record.data)
    except (_UnreadableError, OSError):
        return None
    counts = statistics.channel_message_counts
    info: dict[str, ChannelInfo] = {}
    for channel in channels.values():
        _merge_channel(info, channel, schemas.get(channel.schema_id), counts.get(channel.id, 0))
    starts = sorted((c.chunk_start_offset, c.message_start_time) for c in chunk_indexes)
    return LogContents(path, header.library, metadata, attachments, info, False,
                       _chunk_starts=starts)


def _chunks_apart(indexes: list[ChunkIndex], data_end: int) -> bool:
    """Whether the chunks ``indexes`` point at lie one after the other inside the data section
    (a summary that lists one chunk many times would have it decompressed as often)."""
    previous_end = len(_MAGIC)
    for index in sorted(indexes, key=lambda c: c.chunk_start_offset):
        if index.chunk_start_offset < previous_end or index.chunk_length < _RECORD_HEAD.size:
            return False
        previous_end = index.chunk_start_offset + index.chunk_length
    return previous_end <= data_end


def _chunk_problem(chunk: Chunk) -> str:
    """Why ``chunk`` cannot be read ("" when it can): a bound, decompression, CRC, framing."""
    try:
        _chunk_records(chunk)
    except _UnreadableError as exc:
        return _first_line(exc)
    return ""


def _corrupt_warning(path: Path, number: int, total: int, offset: int, chunk: Chunk,
                     why: str) -> str:
    return (f"{path}: chunk {number} of {total} (byte {offset}) is corrupt ({why}): its "
            f"messages from t = {chunk.message_start_time / 1e9:.2f} s to "
            f"{chunk.message_end_time / 1e9:.2f} s are not read; the chunks after it are")


def _check_chunks(stream: IO[bytes], size: int, contents: LogContents) -> None:
    """Check every chunk of a finished log; note the corrupt ones (offsets and warnings)."""
    starts = [offset for offset, _ in contents._chunk_starts]
    for number, offset in enumerate(starts, start=1):
        stream.seek(offset)
        try:
            record = _Records(stream, size).next()
        except (_UnreadableError, OSError) as exc:
            raise LogError(f"{contents.path} is corrupt: chunk {number} of {len(starts)} (byte "
                           f"{offset}) cannot be parsed ({_first_line(exc)})") from None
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


def _from_scan(stream: IO[bytes], size: int, path: Path) -> LogContents:
    """The contents of a log read front to back, up to the first unreadable record.

    Raises
    ------
    LogError
        No readable header; a finished file (one that ends with MCAP's magic) whose framing
        breaks; a record beyond :data:`MAX_RECORD_BYTES`; more channels or schemas than
        :data:`MAX_CHANNELS`; more metadata and attachments than :data:`MAX_HELD_BYTES`.
    """
    stream.seek(len(_MAGIC))
    header: Header | None = None
    metadata: dict[str, dict[str, str]] = {}
    attachments: dict[str, bytes] = {}
    held = _Held(path)
    schemas: dict[int, Schema] = {}
    channels: dict[int, Channel] = {}
    counts: dict[int, int] = {}
    starts: list[tuple[int, int]] = []
    complete, error = False, None
    corrupt: list[tuple[int, Chunk, str]] = []
    n_messages = 0
    good_offset = len(_MAGIC)
    records = _Records(stream, size, crc=zlib.crc32(_MAGIC))
    try:
        while not complete:
            record = records.next()
            inner: list[Any] = [record]
            if isinstance(record, Chunk):
                starts.append((good_offset, record.message_start_time))
                try:
                    inner = _chunk_records(record)
                except _UnreadableError as exc:  # framed, but its content is damaged: skip it
                    corrupt.append((good_offset, record, _first_line(exc)))
                    inner = []
            elif isinstance(record, DataEnd) and record.data_section_crc not in (
                    0, records.crc_before):
                raise _UnreadableError(f"the data section's CRC is {records.crc_before}, its data "
                                  f"end says {record.data_section_crc}")
            for rec in inner:
                if isinstance(rec, Message):
                    counts[rec.channel_id] = counts.get(rec.channel_id, 0) + 1
                    n_messages += 1
                elif isinstance(rec, Channel):
                    _counted(channels, rec.id, rec, path, "channels")
                elif isinstance(rec, Schema):
                    _counted(schemas, rec.id, rec, path, "schemas")
                elif isinstance(rec, Metadata):
                    held.add(rec)
                    metadata[rec.name] = dict(rec.metadata)
                elif isinstance(rec, Attachment):
                    held.add(rec)
                    attachments[rec.name] = bytes(rec.data)
                elif isinstance(rec, Header):
                    header = rec
                elif isinstance(rec, DataEnd | Footer):
                    complete = True
            good_offset = stream.tell()
    except _OversizedError as exc:
        raise LogError(f"{path} is corrupt: {exc}") from None
    except (_UnreadableError, OSError) as exc:
        error = exc
    if header is None:
        reason = f": {_first_line(error)}" if error is not None else ""
        raise LogError(f"{path} is a corrupt MCAP file (no readable header){reason}")
    warnings = [_corrupt_warning(path, starts.index((offset, chunk.message_start_time)) + 1,
                                 len(starts), offset, chunk, why)
                for offset, chunk, why in corrupt]
    if not complete:
        stream.seek(size - len(_MAGIC))
        if size > good_offset + len(_MAGIC) and stream.read(len(_MAGIC)) == _MAGIC:
            # The file was finished (it ends with the magic) but a record cannot be parsed.
            raise LogError(f"{path} is corrupt at byte {good_offset}: {_first_line(error)}")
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
    size: int,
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
                _counted(schemas, rec.id, rec, path, "schemas")
            elif isinstance(rec, Channel):
                schema = schemas.get(rec.schema_id)
                _counted(channels, rec.id, (
                    rec.topic, schema.name if schema is not None else "", rec.message_encoding
                ), path, "channels")

    stream.seek(len(_MAGIC))
    records = _Records(stream, size)
    try:
        while True:
            record = records.next()
            if isinstance(record, Chunk):
                limit = later_min[min(chunk_number, len(chunk_starts))]
                while heap and heap[0][0] <= limit:
                    yield heapq.heappop(heap)[2]
                offset = chunk_starts[chunk_number][0] if chunk_number < len(chunk_starts) else -1
                chunk_number += 1
                if offset not in corrupt:  # a corrupt chunk is skipped, as read_log warned
                    take(_chunk_records(record))
            elif isinstance(record, DataEnd | Footer):
                break
            else:
                take((record,))
            if truncated and chunk_number >= len(chunk_starts) and chunk_starts:
                break  # the scan stopped after this chunk: what follows is unreadable
    except (_UnreadableError, OSError) as exc:
        if not truncated:
            raise LogError(f"{path} is corrupt: {_first_line(exc)}") from None
    while heap:
        yield heapq.heappop(heap)[2]
