"""The flight log: every message of a run, plus Foxglove views of it, in one MCAP file.

A :class:`FlightRecorder` is fed the messages that cross Zenoh (key expressions relative to
``sil/<run>/``, see :mod:`sil.wire.messages`) and writes, per message,

- the **raw** channel ``/<key>``: the exact protobuf bytes, schema ``sil.<Type>``;
- **derived** channels, computed deterministically from the payload with the same log time, by
  the view builders of :mod:`sil.logs.views` (``/tf``, ``/uav<i>/pose``, ``/scene``,
  ``/formation/distances``, ``/uav<i>/attitude_target/decoded``, ``/log``).

Log and publish times are the caller's ``log_time_ns`` (simulation time): two recorders fed the
same ``(topic, log_time_ns, payload)`` sequence with the same metadata write byte-identical files.
A message that carries a ``tick`` is recorded once per ``(topic, tick)``: retransmissions are
dropped (and counted, :meth:`FlightRecorder.dropped`; :mod:`sil.logs.repeated_ticks`).

Chunks are flushed to the operating system as soon as they are complete, so a recorder that is
killed leaves a file readable up to its last complete chunk (:func:`sil.logs.reader.read_log`);
a disk that fills ends the log complete (:mod:`sil.logs.disk_reserve`).

Where a log is written: a new file is created (``O_CREAT | O_EXCL | O_NOFOLLOW``); a symbolic
link at the path, dangling or not, is refused (a log is never written through one: it could
create or overwrite a file anywhere), and so is anything else that is not a regular file (a
FIFO would block, a device is not a log).  An existing regular file (``--force``) is replaced:
the new log is written beside it (``.<name>.<random>.partial``) and renamed over it once it has
started, so a log that cannot start leaves the old one whole.  A log that cannot start deletes
only what it created.  Chunks are at most :data:`MAX_CHUNK_SIZE` (4 MiB) uncompressed, a quarter
of what the reader takes (:data:`sil.logs.reader.MAX_CHUNK_BYTES`): room for the message that
ends a chunk.
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import secrets
import stat
import threading
from collections.abc import Mapping, Sequence
from importlib.metadata import PackageNotFoundError
from importlib.metadata import version as _package_version
from pathlib import Path
from types import TracebackType
from typing import IO, Any, Literal

import numpy as np
from mcap.writer import LIBRARY_IDENTIFIER, CompressionType

from sil.logs.disk_reserve import DiskReserve
from sil.logs.mcap_writer import MessageWriter
from sil.logs.repeated_ticks import RepeatedTicks
from sil.logs.views import Schema, ViewBuilder, flight_views
from sil.logs.views.base import NS, protobuf_schema
from sil.wire.messages import message_class
from sil.wire.topics import parse_uav_topic

__all__ = [
    "LOG_FORMAT",
    "MAX_CHUNK_SIZE",
    "METADATA_NAME",
    "DiskFullError",
    "FlightRecorder",
    "RecordingError",
    "attachment_media_type",
    "one_line",
]

#: Name of the metadata record that marks a file as a formation-sil flight log.
METADATA_NAME = "formation-sil"
#: Value of its ``format`` key (bumped when the channel layout changes incompatibly).
LOG_FORMAT = "formation-sil-flight-log/1"
#: The largest ``chunk_size`` of a recorder (the reader takes chunks of up to 16 MiB).
MAX_CHUNK_SIZE = 4 << 20

#: Input topics whose ``(uav, kind)`` is remembered (a run has ``6 N + 2``).
_TOPICS_REMEMBERED = 4096
_COMPRESSION = {
    "zstd": CompressionType.ZSTD, "lz4": CompressionType.LZ4, "none": CompressionType.NONE,
}
#: Leaf of ``uav/<i>/<leaf>`` (or the whole topic) -> ``sil.wire.messages`` type of the payload.
_RAW_TYPE = {
    "state": "VehicleState",
    "attitude_target": "MavlinkFrame",
    "diag": "ControllerDiagnostics",
    "inputs": "VehicleInputs",
    "heartbeat": "Heartbeat",
    "timing": "Timing",
    "motors": "MotorOutputs",
    "clock": "Clock",
    "event": "RunEvent",
}
_MEDIA_TYPES = {
    ".toml": "application/toml",
    ".json": "application/json",
    ".yaml": "application/yaml",
    ".yml": "application/yaml",
    ".txt": "text/plain",
    ".log": "text/plain",
    ".csv": "text/csv",
    ".md": "text/markdown",
    ".png": "image/png",
    ".svg": "image/svg+xml",
}


#: What ``str.splitlines`` ends a line at (a path may hold any of them).
_LINE_BREAKS = {ord(c): repr(c)[1:-1] for c in "\n\r\x0b\x0c\x1c\x1d\x1e\x85\u2028\u2029"}


def one_line(text: str) -> str:
    """``text`` with every character that ends a line escaped (``\\n``, ``\\x1e`` ...): an error
    message that quotes a path stays one line whatever the path holds."""
    return str(text).translate(_LINE_BREAKS)


class RecordingError(OSError):
    """The flight log cannot be written (its one-line message says why)."""

    def __init__(self, message: str) -> None:
        super().__init__(one_line(message))


class DiskFullError(RecordingError):
    """The disk filled: the log was ended there, complete (its one-line message says where)."""


def attachment_media_type(name: str) -> str:
    """The media type of an attachment, from its file name's suffix."""
    return _MEDIA_TYPES.get(Path(name).suffix.lower(), "application/octet-stream")


_KINDS = ((stat.S_ISDIR, "a directory"), (stat.S_ISFIFO, "a FIFO"),
          (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
          (stat.S_ISSOCK, "a socket"))
_CREATE = os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW | os.O_CLOEXEC


class _LogFile:
    """The file a log is written to: created by this process, at its path or, when a regular
    file is there to be replaced, beside it (:attr:`partial`, renamed over it by
    :meth:`commit`).

    Raises
    ------
    RecordingError
        A symbolic link or something other than a regular file is at ``path``, or the file
        cannot be created.
    """

    def __init__(self, path: Path) -> None:
        self.path = path
        #: The file written beside an existing log, until :meth:`commit` (None: at ``path``).
        self.partial: Path | None = None
        try:
            try:
                fd = os.open(path, _CREATE, 0o666)
            except FileExistsError:
                self._check_replaceable()
                fd = self._create_beside()
        except RecordingError:
            raise
        except OSError as exc:
            raise RecordingError(f"cannot write the flight log {path}: "
                                 f"{exc.strerror or type(exc).__name__}") from exc
        info = os.fstat(fd)
        self.identity = (info.st_dev, info.st_ino)
        self.file: IO[bytes] = os.fdopen(fd, "wb")

    def _check_replaceable(self) -> None:
        mode = os.lstat(self.path).st_mode
        if stat.S_ISLNK(mode):
            raise RecordingError(f"cannot write the flight log {self.path}: it is a symbolic "
                                 "link (a log is never written through one)")
        if not stat.S_ISREG(mode):
            kind = next((name for test, name in _KINDS if test(mode)), "not a file")
            raise RecordingError(f"cannot write the flight log {self.path}: not a regular file "
                                 f"({kind})")

    def _create_beside(self) -> int:
        while True:
            partial = self.path.with_name(f".{self.path.name}.{secrets.token_hex(4)}.partial")
            try:
                fd = os.open(partial, _CREATE, 0o666)
            except FileExistsError:
                continue
            self.partial = partial
            return fd

    def commit(self) -> None:
        """The new log takes the place of the one it replaces (the path, never a target)."""
        if self.partial is not None:
            os.replace(self.partial, self.path)
            self.partial = None

    def discard(self) -> None:
        """Close the file and delete it, if it is still the one this process created (what was
        at the path before, or was put there since, is left alone)."""
        with contextlib.suppress(OSError):
            self.file.close()
        created = self.partial if self.partial is not None else self.path
        with contextlib.suppress(OSError):
            info = os.lstat(created)
            if (info.st_dev, info.st_ino) == self.identity:
                created.unlink()


def _library() -> str:
    try:
        ours = _package_version("formation-sil")
    except PackageNotFoundError:  # pragma: no cover - running from a source tree
        ours = "unknown"
    return f"formation-sil/{ours}; {LIBRARY_IDENTIFIER}"


class _ChunkFlushingStream:
    """The file under the MCAP writer: remembers whether records reached it since the last flush.

    The writer only writes to its stream when a chunk (or a record outside chunks) is complete,
    so "something was written" means "a chunk is complete": flushing then hands it to the OS.
    """

    def __init__(self, file: IO[bytes]) -> None:
        self.file = file
        self.dirty = False

    def write(self, data: bytes) -> int:
        if data:
            self.dirty = True
        return self.file.write(data)

    def tell(self) -> int:
        return self.file.tell()

    def flush(self) -> None:
        self.file.flush()
        self.dirty = False


class FlightRecorder:
    """Writes one run's messages, and Foxglove views of them, to an MCAP file.

    The recorder owns the file (its life cycle, the disk reserve, the raw channels) and drops
    repeated ticks; what each raw message adds beside it comes from the view builders of
    :func:`sil.logs.views.flight_views`, written in their order right after it.

    Parameters
    ----------
    path : Path
        The file to create, or a regular file to replace (the new log takes its place once it
        has started; a log that cannot start leaves it as it was).  A symbolic link there, or
        anything else that is not a regular file, is refused.
    metadata : mapping of str to mapping of str to str
        One MCAP metadata record per top-level key, e.g. ``"run"`` (command line, git revision),
        ``"scenario"``, ``"tuning"``, ``"versions"``. Values that are numbers, booleans or paths
        are converted with ``str``. The name ``"formation-sil"`` is reserved.
    attachments : mapping of str to bytes
        Files to embed, e.g. ``{"scenario.toml": b"..."}``; the media type follows the suffix.
    n_uavs : int
        Number of vehicles (UAVs are numbered 1..n_uavs in the topics).
    formation_offsets_m : ndarray of shape (n_uavs, 3), optional
        Formation positions ``p_i*``; with them ``/formation/distances`` carries formation errors.
    max_thrust_n : float
        Thrust that the normalised SET_ATTITUDE_TARGET thrust 1 stands for.
    chunk_size : int
        Uncompressed bytes per MCAP chunk: at most this much is lost when the process is killed
        (1 .. :data:`MAX_CHUNK_SIZE`).
    compression : {"zstd", "lz4", "none"}
        Chunk compression.
    scene_every : int
        A UAV's ``/scene`` update (and trail point) is written on ticks divisible by this.
    trail_points : int
        Points kept in each trail (the oldest are dropped).

    Raises
    ------
    RecordingError
        The file cannot be created, or a symbolic link or something other than a regular
        file is at ``path`` (an :class:`OSError`; the message is one line).
    ValueError
        Inconsistent arguments.
    """

    def __init__(
        self,
        path: Path,
        *,
        metadata: Mapping[str, Mapping[str, Any]],
        attachments: Mapping[str, bytes] | None = None,
        n_uavs: int,
        formation_offsets_m: np.ndarray | None = None,
        max_thrust_n: float = 11.23,
        chunk_size: int = 256 * 1024,
        compression: Literal["zstd", "lz4", "none"] = "zstd",
        scene_every: int = 10,
        trail_points: int = 300,
    ) -> None:
        if n_uavs < 1:
            raise ValueError(f"n_uavs must be >= 1, got {n_uavs}")
        if compression not in _COMPRESSION:
            raise ValueError(
                f"compression must be one of {sorted(_COMPRESSION)}, got {compression!r}"
            )
        if not max_thrust_n > 0.0:
            raise ValueError(f"max_thrust_n must be > 0, got {max_thrust_n}")
        if not 1 <= chunk_size <= MAX_CHUNK_SIZE or scene_every < 1 or trail_points < 2:
            raise ValueError(f"chunk_size must be 1..{MAX_CHUNK_SIZE}, scene_every >= 1, "
                             "trail_points >= 2")
        offsets = None
        if formation_offsets_m is not None:
            offsets = np.asarray(formation_offsets_m, dtype=float)
            if offsets.shape != (n_uavs, 3):
                raise ValueError(
                    f"formation_offsets_m must have shape ({n_uavs}, 3), got {offsets.shape}"
                )
        records = _metadata_records(metadata, n_uavs, max_thrust_n, offsets, scene_every)

        self.path = Path(path)
        self.n_uavs = n_uavs
        self.max_thrust_n = float(max_thrust_n)
        self.scene_every = scene_every
        self._log_file = _LogFile(self.path)
        self._file: IO[bytes] = self._log_file.file
        self._stream = _ChunkFlushingStream(self._file)
        self._reserve = DiskReserve(self._file.fileno())
        self._chunk_size = chunk_size
        self._chunks = 0
        self._writer = MessageWriter(
            self._stream,  # type: ignore[arg-type]
            chunk_size=chunk_size,
            compression=_COMPRESSION[compression],
        )
        self._lock = threading.Lock()
        self._closed = False
        self._schemas: dict[str, int] = {}
        self._channels: dict[str, int] = {}
        self._counts: dict[str, int] = {}
        self._topics: dict[str, tuple[int, str]] = {}  # input topic -> (uav, kind)
        self._repeats = RepeatedTicks()
        self._raw_classes = {key: message_class(name) for key, name in _RAW_TYPE.items()}
        self._raw_schemas = {key: protobuf_schema(cls) for key, cls in self._raw_classes.items()}
        views = flight_views(n_uavs, offsets, self.max_thrust_n, scene_every, trail_points)
        #: The views that read each raw kind, in the order their messages are written.
        self._readers: dict[str, Sequence[ViewBuilder]] = {
            kind: tuple(view for view in views if kind in view.kinds) for kind in _RAW_TYPE
        }
        try:
            self._writer.start(profile="", library=_library())
            for name, values in records.items():
                self._writer.add_metadata(name, values)
            for name, data in (attachments or {}).items():
                self._writer.add_attachment(
                    create_time=0, log_time=0, name=name,
                    media_type=attachment_media_type(name), data=bytes(data),
                )
            self._stream.flush()
            if not self._hold_reserve():
                raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
            self._log_file.commit()
        except OSError as exc:
            self._log_file.discard()  # a log that could not start is not left half-written
            raise self._error(exc) from exc

    # ------------------------------------------------------------------ public API

    def write(self, topic: str, log_time_ns: int, payload: bytes) -> None:
        """Record one message and its derived views.

        Parameters
        ----------
        topic : str
            Key expression relative to ``sil/<run>/``: ``uav/<i>/state``,
            ``uav/<i>/attitude_target``, ``uav/<i>/diag``, ``uav/<i>/inputs``,
            ``uav/<i>/heartbeat``, ``uav/<i>/timing``, ``clock``, ``event``.
        log_time_ns : int
            Simulation time [ns]; the log and publish time of every record written.
        payload : bytes
            The protobuf bytes as received.

        Raises
        ------
        ValueError
            Unknown topic, UAV out of range, negative time, a payload that does not parse, or
            the recorder is closed.
        RecordingError
            The file cannot be written (disk full, ...).
        """
        known = self._topics.get(topic)
        uav, kind = known if known is not None else self._topic(topic)
        if log_time_ns < 0:
            raise ValueError(f"{topic}: log time must be >= 0 ns, got {log_time_ns}")
        log_time_ns = int(log_time_ns)
        try:
            message = self._raw_classes[kind].FromString(payload)
        except Exception as exc:  # protobuf raises DecodeError (a bare Exception subclass)
            raise ValueError(f"{topic}: payload is not a sil.{_RAW_TYPE[kind]}: {exc}") from None

        with self._lock:
            if self._closed:
                raise ValueError(f"the flight log {self.path} is closed")
            if kind != "event" and self._repeats.is_repeat(topic, message.tick):
                return
            try:
                self._record(topic, kind, uav, log_time_ns, bytes(payload), message)
                if self._stream.dirty:
                    self._stream.flush()
                    self._chunks += 1
                    if not self._hold_reserve():
                        self._end_on_full_disk(log_time_ns)
            except DiskFullError:
                raise
            except OSError as exc:  # the file system gone, a disk full without a reserve ...
                raise self._error(exc) from exc

    def _finish_file(self) -> None:
        """The last chunk, the summary and the footer; the reserve past the end let go."""
        self._writer.finish()
        self._file.flush()
        os.ftruncate(self._file.fileno(), self._file.tell())

    def _hold_reserve(self) -> bool:
        """Hold room past the end for what ending the log writes (:mod:`sil.logs.disk_reserve`):
        two chunks (the one being filled and the event's), the summary's chunk indexes and
        room for its schemas, channels and statistics."""
        per_chunk = 64 + 10 * max(len(self._channels), 1)
        size = 2 * self._chunk_size + 256 * 1024 + self._chunks * per_chunk
        return self._reserve.hold(self._file.tell(), size)

    def _end_on_full_disk(self, log_time_ns: int) -> None:
        """The disk is full: say so in the log, finish it in the reserve, close it, raise."""
        time_s = log_time_ns / NS
        text = (f"the disk is full: the log ends here, at t = {time_s:.2f} s (what followed "
                "was not recorded)")
        event = self._raw_classes["event"](time_s=time_s, kind="disk_full", text=text)
        self._record("event", "event", 0, log_time_ns, event.SerializeToString(), event)
        self._closed = True
        try:
            self._finish_file()
            size = self._file.tell() / 2**20
        finally:
            with contextlib.suppress(OSError):
                self._file.close()
        raise DiskFullError(f"the disk is full: the flight log {self.path} ends at t = "
                            f"{time_s:.2f} s, complete ({size:.1f} MiB)")

    def event(self, time_s: float, kind: str, text: str, uav: int = 0) -> None:
        """Record a :class:`~sil.wire.messages.RunEvent` on ``event`` at simulation time
        ``time_s``."""
        payload = self._raw_classes["event"](
            time_s=time_s, kind=kind, uav=uav, text=text
        ).SerializeToString()
        self.write("event", round(time_s * NS), payload)

    def counts(self) -> dict[str, int]:
        """Messages written per MCAP channel topic (e.g. ``"/uav/1/state"``, ``"/tf"``)."""
        with self._lock:
            return dict(self._counts)

    def dropped(self) -> dict[str, int]:
        """Messages not written per input topic: repeated ``(topic, tick)``."""
        with self._lock:
            return self._repeats.dropped()

    def flush(self) -> None:
        """Hand everything buffered to the OS, ending the current chunk early (costs size)."""
        with self._lock:
            if not self._closed:
                self._writer.flush()

    def close(self) -> None:
        """Write the last chunk, the summary and the footer, and close the file (idempotent)."""
        with self._lock:
            if self._closed:
                return
            self._closed = True
            try:
                self._finish_file()
            except OSError as exc:
                raise self._error(exc) from exc
            finally:
                with contextlib.suppress(OSError):
                    self._file.close()

    def detach(self) -> None:
        """Let go of the file without ending it: another process owns it now (a forked writer,
        :class:`sil.logs.log_process.LogProcess`); this recorder is closed.

        Nothing is buffered here to be lost or written twice: every :meth:`write` hands what it
        completed to the OS, and what a chunk has gathered is the other process's copy.
        """
        with self._lock:
            self._closed = True
            with contextlib.suppress(OSError):
                self._file.close()

    @property
    def closed(self) -> bool:
        """Whether :meth:`close` (or :meth:`detach`) was called."""
        return self._closed

    def __enter__(self) -> FlightRecorder:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    # ------------------------------------------------------------------ internals

    def _error(self, exc: OSError) -> RecordingError:
        reason = exc.strerror or str(exc) or type(exc).__name__
        return RecordingError(f"cannot write the flight log {self.path}: {reason}")

    def _topic(self, topic: str) -> tuple[int, str]:
        """``(uav, kind)`` of an input topic (uav 0: ``clock``, ``event``), remembered.

        Raises
        ------
        ValueError
            Not a formation-sil topic, or a UAV out of range.
        """
        uav = 0
        parsed = parse_uav_topic(topic)
        if parsed is not None and parsed[1] in _RAW_TYPE and parsed[1] not in ("clock", "event"):
            uav, kind = parsed
            if not 1 <= uav <= self.n_uavs:
                raise ValueError(f"{topic}: UAVs are numbered 1..{self.n_uavs}")
        elif topic in ("clock", "event"):
            kind = topic
        else:
            raise ValueError(f"not a formation-sil topic: {topic!r}")
        if len(self._topics) < _TOPICS_REMEMBERED:
            self._topics[topic] = (uav, kind)
        return uav, kind

    def _channel(self, topic: str, schema: Schema) -> int:
        schema_id = self._schemas.get(schema.name)
        if schema_id is None:
            schema_id = self._schemas[schema.name] = self._writer.register_schema(
                schema.name, schema.encoding, schema.data
            )
        channel_id = self._channels[topic] = self._writer.register_channel(
            topic, schema.message_encoding, schema_id
        )
        return channel_id

    def _add(self, topic: str, schema: Schema, log_time_ns: int, data: bytes) -> None:
        channel_id = self._channels.get(topic)
        if channel_id is None:
            channel_id = self._channel(topic, schema)
        count = self._counts.get(topic, 0)
        self._writer.add_message(channel_id, log_time_ns, data, log_time_ns, count)
        self._counts[topic] = count + 1

    def _record(self, topic: str, kind: str, uav: int, log_time_ns: int, payload: bytes,
                message: Any) -> None:
        """The raw message on ``/<topic>``, then what the views make of it."""
        self._add(f"/{topic}", self._raw_schemas[kind], log_time_ns, payload)
        for view in self._readers[kind]:
            for derived_topic, schema, data in view.derive(kind, uav, log_time_ns, message):
                self._add(derived_topic, schema, log_time_ns, data)


def _metadata_records(
    metadata: Mapping[str, Mapping[str, Any]],
    n_uavs: int,
    max_thrust_n: float,
    offsets: np.ndarray | None,
    scene_every: int,
) -> dict[str, dict[str, str]]:
    """The file's metadata records: ours (:data:`METADATA_NAME`) first, then the caller's."""
    records = {name: _string_map(name, values) for name, values in metadata.items()}
    if METADATA_NAME in records:
        raise ValueError(f"the metadata record name {METADATA_NAME!r} is reserved")
    return {
        METADATA_NAME: {
            "format": LOG_FORMAT,
            "n_uavs": str(n_uavs),
            "max_thrust_n": repr(float(max_thrust_n)),
            "formation_offsets_m": "" if offsets is None else json.dumps(offsets.tolist()),
            "time_base": "log_time = simulation time [ns]",
            "scene_every": str(scene_every),
        },
        **records,
    }


def _string_map(name: str, values: Mapping[str, Any]) -> dict[str, str]:
    out: dict[str, str] = {}
    for key, value in sorted(values.items()):
        if isinstance(value, str):
            out[str(key)] = value
        elif isinstance(value, bool | int | float | Path):
            out[str(key)] = str(value)
        else:
            raise TypeError(
                f"metadata {name}.{key}: expected a string, got {type(value).__name__}"
            )
    return out
