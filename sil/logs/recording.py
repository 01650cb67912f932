"""The flight log: every message of a run, plus Foxglove views of it, in one MCAP file.

A :class:`FlightRecorder` is fed the messages that cross Zenoh (key expressions relative to
``sil/<run>/``, see :mod:`sil.wire.messages`) and writes, per message,

- the **raw** channel ``/<key>``: the exact protobuf bytes, schema ``sil.<Type>``;
- **derived** channels, computed deterministically from the payload with the same log time:

  ==================================  ========================  ==============================
  channel                             schema                    from
  ==================================  ========================  ==============================
  ``/tf``                             foxglove.FrameTransforms  ``uav/<i>/state`` (world->uav<i>)
  ``/uav<i>/pose``                    foxglove.PoseInFrame      ``uav/<i>/state``
  ``/scene``                          foxglove.SceneUpdate      ``uav/<i>/state`` every
                                                                ``scene_every``-th tick: body
                                                                (locked to ``uav<i>``), trail
                                                                and reference trail
  ``/uav<i>/attitude_target/decoded``  JSON                      ``uav/<i>/attitude_target``
  ``/formation/distances``            JSON                      all N states of one tick
  ``/log``                            foxglove.Log              ``event``
  ==================================  ========================  ==============================

Log and publish times are the caller's ``log_time_ns`` (simulation time): two recorders fed the
same ``(topic, log_time_ns, payload)`` sequence with the same metadata write byte-identical files.
A message that carries a ``tick`` is recorded once per ``(topic, tick)``: retransmissions are
dropped (and counted, :meth:`FlightRecorder.dropped`).

Chunks are flushed to the operating system as soon as they are complete, so a recorder that is
killed leaves a file readable up to its last complete chunk (:func:`sil.logs.reader.read_log`).
"""

from __future__ import annotations

import contextlib
import errno
import json
import math
import os
import threading
from collections import deque
from collections.abc import Mapping
from importlib.metadata import PackageNotFoundError
from importlib.metadata import version as _package_version
from pathlib import Path
from types import TracebackType
from typing import IO, Any, Literal

import numpy as np
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.Log_pb2 import Log
from foxglove_schemas_protobuf.PoseInFrame_pb2 import PoseInFrame
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate
from mcap.writer import LIBRARY_IDENTIFIER, CompressionType
from mcap_protobuf.schema import build_file_descriptor_set

from bridge.attitude_target import AttitudeTargetCodec, CodecError
from bridge.frames import euler_rates_to_body_rates, flu_to_frd
from sil.logs.disk_reserve import DiskReserve
from sil.logs.mcap_writer import MessageWriter
from sil.simulation.timeliness import LATE, OVERRUN
from sil.wire.messages import message_class
from sil.wire.topics import parse_uav_topic

__all__ = [
    "LOG_FORMAT",
    "METADATA_NAME",
    "FlightRecorder",
    "RecordingError",
    "attachment_media_type",
    "quaternion_xyzw_from_euler",
]

#: Name of the metadata record that marks a file as a formation-sil flight log.
METADATA_NAME = "formation-sil"
#: Value of its ``format`` key (bumped when the channel layout changes incompatibly).
LOG_FORMAT = "formation-sil-flight-log/1"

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
#: Distinct colours (r, g, b) of UAV 1, 2, ... in the 3D scene (cycled).
_PALETTE = (
    (0.12, 0.47, 0.71), (1.00, 0.50, 0.05), (0.17, 0.63, 0.17), (0.84, 0.15, 0.16),
    (0.58, 0.40, 0.74), (0.55, 0.34, 0.29), (0.89, 0.47, 0.76), (0.50, 0.50, 0.50),
)
_DEDUP_WINDOW = 4096  # remembered ticks per topic
_PENDING_TICKS = 64  # incomplete ticks kept while waiting for the other UAVs' states
_NS = 1_000_000_000

#: A number that is null when not finite (JSON has no NaN).  One type, not ["number", "null"]:
#: Foxglove's JSON-schema reader refuses a list of types, and with it the whole channel.
_NUMBER = {"type": "number", "description": "null when not finite"}
_INTEGER = {"type": "integer"}
ATTITUDE_SCHEMA: dict[str, Any] = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": "formation_sil.AttitudeTargetDecoded",
    "description": "A SET_ATTITUDE_TARGET frame decoded (simulator frames: ENU world, FLU body).",
    "type": "object",
    "properties": {
        "tick": _INTEGER,
        "uav": _INTEGER,
        "valid": {"type": "boolean", "description": "false: the frame did not decode"},
        "error": {"type": "string", "description": "why the frame did not decode"},
        "time_boot_ms": _INTEGER,
        "source_system": _INTEGER,
        "source_component": _INTEGER,
        "target_system": _INTEGER,
        "target_component": _INTEGER,
        "type_mask": _INTEGER,
        "roll_deg": _NUMBER,
        "pitch_deg": _NUMBER,
        "yaw_deg": _NUMBER,
        "roll_rate_deg_s": {**_NUMBER, "description": "Euler-angle rate"},
        "pitch_rate_deg_s": {**_NUMBER, "description": "Euler-angle rate"},
        "yaw_rate_deg_s": {**_NUMBER, "description": "Euler-angle rate"},
        "body_roll_rate_rad_s": {**_NUMBER, "description": "FRD body rate, as on the wire"},
        "body_pitch_rate_rad_s": {**_NUMBER, "description": "FRD body rate, as on the wire"},
        "body_yaw_rate_rad_s": {**_NUMBER, "description": "FRD body rate, as on the wire"},
        "thrust_n": _NUMBER,
        "thrust_normalized": _NUMBER,
        "max_thrust_n": _NUMBER,
    },
    "required": ["tick", "uav", "valid"],
}
_INTEGERS = {"type": "array", "items": _INTEGER}
_NUMBERS = {"type": "array", "items": _NUMBER}
_PAIR_COLUMNS = {
    "i": {**_INTEGERS, "description": "first UAV of each pair (i < j, UAVs numbered from 1)"},
    "j": {**_INTEGERS, "description": "second UAV of each pair"},
    "dx_m": {**_NUMBERS, "description": "x_j - x_i (ENU)"},
    "dy_m": {**_NUMBERS, "description": "y_j - y_i (ENU)"},
    "dz_m": {**_NUMBERS, "description": "z_j - z_i (ENU)"},
    "distance_m": {**_NUMBERS, "description": "|p_j - p_i|"},
    "error_x_m": {**_NUMBERS, "description": "(p_j - p_i) - (p_j* - p_i*), x"},
    "error_y_m": _NUMBERS,
    "error_z_m": _NUMBERS,
    "error_m": {**_NUMBERS, "description": "|(p_j - p_i) - (p_j* - p_i*)|"},
}
DISTANCES_SCHEMA: dict[str, Any] = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": "formation_sil.FormationDistances",
    "description": "Pairwise separations of all UAVs at one tick, one column per quantity and "
    "one entry per pair (pair k is UAVs i[k] < j[k]; a Foxglove plot path is, for example, "
    "distance_m[0]); error columns only when the formation offsets are known.",
    "type": "object",
    "properties": {
        "tick": _INTEGER,
        "time_s": _NUMBER,
        **_PAIR_COLUMNS,
        "min_distance_m": _NUMBER,
        "max_error_m": _NUMBER,
        "rms_error_m": _NUMBER,
    },
    "required": ["tick", "time_s", "i", "j", "dx_m", "dy_m", "dz_m", "distance_m",
                 "min_distance_m"],
}


class RecordingError(OSError):
    """The flight log cannot be written (its one-line message says why)."""


class DiskFullError(RecordingError):
    """The disk filled: the log was ended there, complete (its one-line message says where)."""


def attachment_media_type(name: str) -> str:
    """The media type of an attachment, from its file name's suffix."""
    return _MEDIA_TYPES.get(Path(name).suffix.lower(), "application/octet-stream")


def quaternion_xyzw_from_euler(phi: float, theta: float, psi: float) -> tuple[float, ...]:
    """``(x, y, z, w)`` with ``w >= 0`` of ``R = Rz(psi) Ry(theta) Rx(phi)`` (ZYX Euler).

    The same rotation as :func:`bridge.frames.quaternion_from_rotation` of
    :func:`bridge.frames.rotation_from_euler`, in closed form (a few µs cheaper per state).
    """
    cr, sr = math.cos(0.5 * phi), math.sin(0.5 * phi)
    cp, sp = math.cos(0.5 * theta), math.sin(0.5 * theta)
    cy, sy = math.cos(0.5 * psi), math.sin(0.5 * psi)
    w = cr * cp * cy + sr * sp * sy
    x = sr * cp * cy - cr * sp * sy
    y = cr * sp * cy + sr * cp * sy
    z = cr * cp * sy - sr * sp * cy
    return (-x, -y, -z, -w) if w < 0.0 else (x, y, z, w)


def _num(value: float) -> float | None:
    """A JSON number (``None`` for NaN and infinities, which JSON cannot hold)."""
    value = float(value)
    return value if math.isfinite(value) else None


def _numbers(values: np.ndarray) -> list[float | None]:
    """A JSON array of numbers (``None`` for NaN and infinities)."""
    out = values.tolist()
    if not np.isfinite(values).all():
        out = [_num(v) for v in out]
    return out


def _json(obj: Mapping[str, Any]) -> bytes:
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=False).encode()


def _stamp(target: Any, log_time_ns: int) -> None:
    target.seconds, target.nanos = divmod(log_time_ns, _NS)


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


class _TickFilter:
    """Remembers the last ``window`` ticks seen on one topic."""

    __slots__ = ("order", "seen", "window")

    def __init__(self, window: int) -> None:
        self.seen: set[int] = set()
        self.order: deque[int] = deque()
        self.window = window

    def is_new(self, tick: int) -> bool:
        if tick in self.seen:
            return False
        self.seen.add(tick)
        self.order.append(tick)
        if len(self.order) > self.window:
            self.seen.discard(self.order.popleft())
        return True


class _UavViews:
    """Per-UAV reusable protobuf messages for the derived views (mutated, then serialised)."""

    def __init__(self, uav: int, trail_points: int) -> None:
        r, g, b = _PALETTE[(uav - 1) % len(_PALETTE)]
        name = f"uav{uav}"
        self.pose_topic = f"/uav{uav}/pose"
        self.decoded_topic = f"/uav{uav}/attitude_target/decoded"
        self.trail_points = trail_points

        self.tf = FrameTransforms()
        self.transform = self.tf.transforms.add(parent_frame_id="world", child_frame_id=name)
        self.pose = PoseInFrame(frame_id="world")

        # Two entities: the body, locked to the frame "uav<i>" (so it moves with /tf at the full
        # state rate), and the trails in "world" (updated every scene_every-th tick).
        self.scene = SceneUpdate()
        body = self.scene.entities.add(frame_id=name, id=name, frame_locked=True)
        self.body = body
        cube = body.cubes.add()
        cube.pose.orientation.w = 1.0
        cube.size.x, cube.size.y, cube.size.z = 0.45, 0.45, 0.12
        cube.color.r, cube.color.g, cube.color.b, cube.color.a = r, g, b, 0.9
        arrow = body.arrows.add(
            shaft_length=0.35, shaft_diameter=0.04, head_length=0.15, head_diameter=0.1
        )
        arrow.pose.orientation.w = 1.0
        arrow.color.r, arrow.color.g, arrow.color.b, arrow.color.a = r, g, b, 1.0
        label = body.texts.add(billboard=True, font_size=14.0, scale_invariant=True, text=name)
        label.pose.position.z = 0.35
        label.pose.orientation.w = 1.0
        label.color.r = label.color.g = label.color.b = label.color.a = 1.0
        entity = self.scene.entities.add(frame_id="world", id=f"{name}/trail")
        self.entity = entity
        self.trail = entity.lines.add(type="LINE_STRIP", thickness=2.0, scale_invariant=True)
        self.trail.color.r, self.trail.color.g, self.trail.color.b, self.trail.color.a = (
            r, g, b, 0.8,
        )
        self.trail.pose.orientation.w = 1.0
        self.reference: Any = None  # the reference-trail line, created on the first reference
        self.color = (r, g, b)
        self.pending_refs: list[tuple[int, float, float, float]] = []

        self.codec: AttitudeTargetCodec | None = None

    def add_reference(self, tick: int, x: float, y: float, z: float) -> None:
        self.pending_refs.append((tick, x, y, z))
        if len(self.pending_refs) > self.trail_points:  # no states: keep the newest only
            del self.pending_refs[0]

    def scene_bytes(self, log_time_ns: int, tick: int, p: tuple[float, float, float]) -> bytes:
        """The SceneUpdate of this UAV at ``tick`` (trail grows by one point per call).

        Reference samples join the reference trail only once their tick is older than ``tick``,
        so the scene does not depend on whether a controller's diagnostics for this very tick
        arrived before or after the state.
        """
        _stamp(self.body.timestamp, log_time_ns)
        _stamp(self.entity.timestamp, log_time_ns)
        points = self.trail.points
        points.add(x=p[0], y=p[1], z=p[2])
        if len(points) > self.trail_points:
            del points[0]
        if self.pending_refs and self.pending_refs[0][0] < tick:
            if self.reference is None:
                r, g, b = self.color
                self.reference = self.entity.lines.add(
                    type="LINE_STRIP", thickness=1.0, scale_invariant=True
                )
                self.reference.pose.orientation.w = 1.0
                c = self.reference.color
                c.r, c.g, c.b, c.a = 0.5 + 0.5 * r, 0.5 + 0.5 * g, 0.5 + 0.5 * b, 0.6
            ref_points = self.reference.points
            keep = []
            for sample in self.pending_refs:
                if sample[0] < tick:
                    ref_points.add(x=sample[1], y=sample[2], z=sample[3])
                else:
                    keep.append(sample)
            self.pending_refs = keep
            excess = len(ref_points) - self.trail_points
            if excess > 0:
                del ref_points[:excess]
        return self.scene.SerializeToString()


class FlightRecorder:
    """Writes one run's messages, and Foxglove views of them, to an MCAP file.

    Parameters
    ----------
    path : Path
        The file to create (overwritten if it exists).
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
        Uncompressed bytes per MCAP chunk: at most this much is lost when the process is killed.
    compression : {"zstd", "lz4", "none"}
        Chunk compression.
    scene_every : int
        A UAV's ``/scene`` update (and trail point) is written on ticks divisible by this.
    trail_points : int
        Points kept in each trail (the oldest are dropped).

    Raises
    ------
    RecordingError
        The file cannot be created (an :class:`OSError`; the message is one line).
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
        if chunk_size < 1 or scene_every < 1 or trail_points < 2:
            raise ValueError("chunk_size and scene_every must be >= 1, trail_points >= 2")
        offsets = None
        if formation_offsets_m is not None:
            offsets = np.asarray(formation_offsets_m, dtype=float)
            if offsets.shape != (n_uavs, 3):
                raise ValueError(
                    f"formation_offsets_m must have shape ({n_uavs}, 3), got {offsets.shape}"
                )
        records = {name: _string_map(name, values) for name, values in metadata.items()}
        if METADATA_NAME in records:
            raise ValueError(f"the metadata record name {METADATA_NAME!r} is reserved")
        records = {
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

        self.path = Path(path)
        self.n_uavs = n_uavs
        self.max_thrust_n = float(max_thrust_n)
        self.scene_every = scene_every
        self._offsets = None if offsets is None else [tuple(map(float, row)) for row in offsets]
        try:
            self._file: IO[bytes] = open(self.path, "wb")  # noqa: SIM115 - closed in close()
        except OSError as exc:
            reason = exc.strerror or type(exc).__name__
            raise RecordingError(f"cannot write the flight log {self.path}: {reason}") from exc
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
        self._dropped: dict[str, int] = {}
        self._filters: dict[str, _TickFilter] = {}
        self._views = [_UavViews(i, trail_points) for i in range(1, n_uavs + 1)]
        self._tick_positions: dict[int, list[tuple[float, float, float] | None]] = {}
        self._tick_filled: dict[int, int] = {}
        first, second = np.triu_indices(n_uavs, k=1)  # pairs i < j, in row order
        self._pair_index = (first, second)
        self._pair_names = ((first + 1).tolist(), (second + 1).tolist())
        self._pair_offsets = (
            None if offsets is None
            else np.asarray(self._offsets)[second] - np.asarray(self._offsets)[first]
        )
        self._raw_classes = {key: message_class(name) for key, name in _RAW_TYPE.items()}
        self._log = Log()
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
        except OSError as exc:
            with contextlib.suppress(OSError):
                self._file.close()
            with contextlib.suppress(OSError):
                self.path.unlink()  # a log that could not start is not left half-written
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
            if kind != "event":
                filt = self._filters.get(topic)
                if filt is None:
                    filt = self._filters[topic] = _TickFilter(_DEDUP_WINDOW)
                if not filt.is_new(message.tick):
                    self._dropped[topic] = self._dropped.get(topic, 0) + 1
                    return
            try:
                self._add(f"/{topic}", _RAW_TYPE[kind], log_time_ns, bytes(payload))
                if kind == "state":
                    self._state_views(uav, log_time_ns, message)
                elif kind == "attitude_target":
                    self._attitude_view(uav, log_time_ns, message)
                elif kind == "diag":
                    if message.tick % self.scene_every == 0:
                        self._views[uav - 1].add_reference(
                            message.tick, message.ref_x, message.ref_y, message.ref_z
                        )
                elif kind == "event":
                    self._event_view(log_time_ns, message)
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
        time_s = log_time_ns / _NS
        text = (f"the disk is full: the log ends here, at t = {time_s:.2f} s (what followed "
                "was not recorded)")
        event = self._raw_classes["event"](time_s=time_s, kind="disk_full", text=text)
        self._add("/event", _RAW_TYPE["event"], log_time_ns, event.SerializeToString())
        self._event_view(log_time_ns, event)
        self._closed = True
        try:
            self._finish_file()
        finally:
            with contextlib.suppress(OSError):
                self._file.close()
        size = self.path.stat().st_size / 2**20
        raise DiskFullError(f"the disk is full: the flight log {self.path} ends at t = "
                            f"{time_s:.2f} s, complete ({size:.1f} MiB)")

    def event(self, time_s: float, kind: str, text: str, uav: int = 0) -> None:
        """Record a :class:`~sil.wire.messages.RunEvent` on ``event`` at simulation time
        ``time_s``."""
        payload = self._raw_classes["event"](
            time_s=time_s, kind=kind, uav=uav, text=text
        ).SerializeToString()
        self.write("event", round(time_s * _NS), payload)

    def counts(self) -> dict[str, int]:
        """Messages written per MCAP channel topic (e.g. ``"/uav/1/state"``, ``"/tf"``)."""
        with self._lock:
            return dict(self._counts)

    def dropped(self) -> dict[str, int]:
        """Messages not written per input topic: repeated ``(topic, tick)``."""
        with self._lock:
            return dict(self._dropped)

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

    @property
    def closed(self) -> bool:
        """Whether :meth:`close` was called."""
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

    def _channel(self, topic: str, schema_name: str) -> int:
        schema_id = self._schemas.get(schema_name)
        if schema_id is None:
            if schema_name.startswith("formation_sil."):
                schema = ATTITUDE_SCHEMA if schema_name.endswith("Decoded") else DISTANCES_SCHEMA
                schema_id = self._writer.register_schema(
                    schema_name, "jsonschema", _json(schema)
                )
            else:
                cls = _foxglove_class(schema_name) or message_class(schema_name[4:])
                schema_id = self._writer.register_schema(
                    schema_name, "protobuf",
                    build_file_descriptor_set(cls).SerializeToString(),
                )
            self._schemas[schema_name] = schema_id
        encoding = "json" if schema_name.startswith("formation_sil.") else "protobuf"
        channel_id = self._writer.register_channel(topic, encoding, schema_id)
        self._channels[topic] = channel_id
        return channel_id

    def _add(self, topic: str, schema_name: str, log_time_ns: int, data: bytes) -> None:
        channel_id = self._channels.get(topic)
        if channel_id is None:
            if not schema_name.startswith(("foxglove.", "formation_sil.")):
                schema_name = f"sil.{schema_name}"
            channel_id = self._channel(topic, schema_name)
        count = self._counts.get(topic, 0)
        self._writer.add_message(channel_id, log_time_ns, data, log_time_ns, count)
        self._counts[topic] = count + 1

    def _state_views(self, uav: int, log_time_ns: int, state: Any) -> None:
        views = self._views[uav - 1]
        p = (state.x, state.y, state.z)
        q = quaternion_xyzw_from_euler(state.phi, state.theta, state.psi)

        tf = views.transform
        _stamp(tf.timestamp, log_time_ns)
        tf.translation.x, tf.translation.y, tf.translation.z = p
        tf.rotation.x, tf.rotation.y, tf.rotation.z, tf.rotation.w = q
        self._add("/tf", "foxglove.FrameTransforms", log_time_ns, views.tf.SerializeToString())

        pose = views.pose
        _stamp(pose.timestamp, log_time_ns)
        pose.pose.position.x, pose.pose.position.y, pose.pose.position.z = p
        o = pose.pose.orientation
        o.x, o.y, o.z, o.w = q
        self._add(views.pose_topic, "foxglove.PoseInFrame", log_time_ns, pose.SerializeToString())

        tick = state.tick
        if tick % self.scene_every == 0:
            data = views.scene_bytes(log_time_ns, tick, p)
            self._add("/scene", "foxglove.SceneUpdate", log_time_ns, data)

        if self.n_uavs > 1:
            positions = self._tick_positions.get(tick)
            if positions is None:
                positions = self._tick_positions[tick] = [None] * self.n_uavs
                self._tick_filled[tick] = 0
                if len(self._tick_positions) > _PENDING_TICKS:
                    oldest = next(iter(self._tick_positions))
                    del self._tick_positions[oldest], self._tick_filled[oldest]
            if positions[uav - 1] is None:
                positions[uav - 1] = p
                filled = self._tick_filled[tick] = self._tick_filled[tick] + 1
                if filled == self.n_uavs:
                    del self._tick_positions[tick], self._tick_filled[tick]
                    self._distances_view(log_time_ns, tick, positions)  # type: ignore[arg-type]

    def _distances_view(
        self, log_time_ns: int, tick: int, positions: list[tuple[float, float, float]]
    ) -> None:
        p = np.array(positions)
        first, second = self._pair_index
        delta = p[second] - p[first]
        distance = np.sqrt(delta[:, 0] ** 2 + delta[:, 1] ** 2 + delta[:, 2] ** 2)
        out: dict[str, Any] = {
            "tick": tick, "time_s": log_time_ns / _NS, "i": self._pair_names[0],
            "j": self._pair_names[1], "dx_m": _numbers(delta[:, 0]),
            "dy_m": _numbers(delta[:, 1]), "dz_m": _numbers(delta[:, 2]),
            "distance_m": _numbers(distance), "min_distance_m": _num(distance.min()),
        }
        if self._pair_offsets is not None:
            error = delta - self._pair_offsets
            size = np.sqrt(error[:, 0] ** 2 + error[:, 1] ** 2 + error[:, 2] ** 2)
            out.update(
                error_x_m=_numbers(error[:, 0]), error_y_m=_numbers(error[:, 1]),
                error_z_m=_numbers(error[:, 2]), error_m=_numbers(size),
                max_error_m=_num(size.max()), rms_error_m=_num(math.sqrt(np.mean(size**2))),
            )
        self._add("/formation/distances", "formation_sil.FormationDistances", log_time_ns,
                  _json(out))

    def _attitude_view(self, uav: int, log_time_ns: int, frame: Any) -> None:
        views = self._views[uav - 1]
        if views.codec is None:
            views.codec = AttitudeTargetCodec(uav, self.max_thrust_n)
        out: dict[str, Any] = {"tick": frame.tick, "uav": uav}
        try:
            decoded = views.codec.decode(frame.frame)
        except CodecError as exc:
            out.update(valid=False, error=str(exc))
        else:
            t = decoded.target
            body = flu_to_frd(euler_rates_to_body_rates(
                t.roll_rad, t.pitch_rad,
                np.array([t.roll_rate_rad_s, t.pitch_rate_rad_s, t.yaw_rate_rad_s]),
            ))
            deg = math.degrees
            out.update(
                valid=True,
                time_boot_ms=int(decoded.time_boot_ms),
                source_system=int(decoded.source_system),
                source_component=int(decoded.source_component),
                target_system=int(decoded.target_system),
                target_component=int(decoded.target_component),
                type_mask=int(decoded.type_mask),
                roll_deg=_num(deg(t.roll_rad)),
                pitch_deg=_num(deg(t.pitch_rad)),
                yaw_deg=_num(deg(t.yaw_rad)),
                roll_rate_deg_s=_num(deg(t.roll_rate_rad_s)),
                pitch_rate_deg_s=_num(deg(t.pitch_rate_rad_s)),
                yaw_rate_deg_s=_num(deg(t.yaw_rate_rad_s)),
                body_roll_rate_rad_s=_num(body[0]),
                body_pitch_rate_rad_s=_num(body[1]),
                body_yaw_rate_rad_s=_num(body[2]),
                thrust_n=_num(t.thrust_n),
                thrust_normalized=_num(t.thrust_normalized),
                max_thrust_n=_num(t.max_thrust_n),
            )
        self._add(views.decoded_topic, "formation_sil.AttitudeTargetDecoded", log_time_ns,
                  _json(out))

    def _event_view(self, log_time_ns: int, event: Any) -> None:
        log = self._log
        _stamp(log.timestamp, log_time_ns)
        kind = event.kind
        lowered = kind.lower()
        if "error" in lowered or "crash" in lowered:
            log.level = Log.ERROR
        elif kind in (LATE, OVERRUN) or any(
                word in lowered for word in ("fault", "failsafe", "refus", "warn", "timeout")):
            log.level = Log.WARNING
        else:
            log.level = Log.INFO
        log.name = f"uav{event.uav}" if event.uav else "sil"
        log.message = f"{kind}: {event.text}" if event.text else kind
        self._add("/log", "foxglove.Log", log_time_ns, log.SerializeToString())


_FOXGLOVE = {
    "foxglove.FrameTransforms": FrameTransforms,
    "foxglove.PoseInFrame": PoseInFrame,
    "foxglove.SceneUpdate": SceneUpdate,
    "foxglove.Log": Log,
}


def _foxglove_class(schema_name: str) -> Any:
    return _FOXGLOVE.get(schema_name)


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
