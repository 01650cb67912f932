"""ArduPilot SITL's JSON physics interface, on the wire (``arducopter --model JSON:HOST``).

SITL sends one binary *servo packet* per physics frame to UDP port ``9002 + 10 I`` of the
physics backend and waits for one *sensor reply*, a line of JSON sent back to the packet's
source address.  This module is the wire format only: it parses the packet, keeps count of the
frame numbers, and writes the reply; what the physics does with the PWM values is elsewhere.

Servo packet (little-endian)::

    uint16 magic        18458 (16 channels) or 29569 (32 channels, SERVO_32_ENABLE = 1)
    uint16 frame_rate   physics frames per second (SIM_RATE_HZ; SITL's --rate)
    uint32 frame_count  +1 per new frame; SITL re-sends a frame unchanged when no reply came
                        (a duplicate); it starts again from 0 when SITL restarts (a reset)
    uint16 pwm[16|32]   servo outputs [us], typically 1000..2000

Sensor reply: ``"\\n{...}\\n"``, a JSON object that SITL reads with ``sscanf``-like parsing, so
there is **no whitespace** after ``:`` or ``,`` (``json.dumps``' default spacing makes SITL
print ``Failed to parse Vector3f`` and wait forever), and the line is framed by newlines.  Its
mandatory fields (SITL stops when one is missing; it prints ``JSON received:`` and the fields
it found once it has the first good reply):

- ``timestamp`` [s]: physics time, strictly increasing (a frozen one stalls SITL's clock);
- ``imu.gyro`` [rad/s]: body rates, FRD;
- ``imu.accel_body`` [m/s²]: specific force, FRD (``(0, 0, -g)`` at rest);
- ``position`` [m]: NED, relative to SITL's home;
- ``velocity`` [m/s]: NED;
- ``quaternion`` ``(w, x, y, z)`` of the FRD body in NED (or ``attitude``, roll pitch yaw
  [rad]; the quaternion wins when both are sent).
"""

from __future__ import annotations

import json
import math
import struct
from collections.abc import Sequence
from dataclasses import dataclass
from enum import Enum

__all__ = [
    "MAGIC_16",
    "MAGIC_32",
    "MANDATORY_FIELDS",
    "FrameCounter",
    "FrameKind",
    "JsonWireError",
    "SensorReply",
    "ServoPacket",
    "encode_reply",
    "encode_servo_packet",
    "parse_reply",
    "parse_servo_packet",
]

#: Magic of a 16-channel servo packet.
MAGIC_16 = 18458
#: Magic of a 32-channel servo packet (SERVO_32_ENABLE = 1).
MAGIC_32 = 29569
_HEADER = struct.Struct("<HHI")
_CHANNELS = {MAGIC_16: 16, MAGIC_32: 32}
_PWM = {n: struct.Struct(f"<{n}H") for n in _CHANNELS.values()}
#: The reply's mandatory fields as SITL names them in its ``JSON received:`` list.
MANDATORY_FIELDS = ("timestamp", "imu: gyro", "imu: accel_body", "position", "quaternion",
                    "velocity")


class JsonWireError(ValueError):
    """A datagram that is not a servo packet (or a reply that is not SITL's format)."""


@dataclass(frozen=True)
class ServoPacket:
    """One servo packet from SITL.

    Attributes
    ----------
    magic : int
        :data:`MAGIC_16` or :data:`MAGIC_32`.
    frame_rate_hz : int
        Physics frames per second SITL asks for (0 when SITL sends none).
    frame_count : int
        The frame's number.
    pwm_us : tuple of int
        16 or 32 servo outputs [us], channel 1 first.
    """

    magic: int
    frame_rate_hz: int
    frame_count: int
    pwm_us: tuple[int, ...]

    @property
    def dt_s(self) -> float | None:
        """The frame's time step ``1 / frame_rate_hz`` [s] (``None`` for a rate of 0)."""
        return 1.0 / self.frame_rate_hz if self.frame_rate_hz > 0 else None


def parse_servo_packet(data: bytes) -> ServoPacket:
    """The :class:`ServoPacket` in a datagram.

    Raises
    ------
    JsonWireError
        Too short, an unknown magic, or fewer PWM values than the magic announces (longer
        datagrams are accepted: their tail is ignored).
    """
    if len(data) < _HEADER.size:
        raise JsonWireError(f"servo packet of {len(data)} bytes: shorter than its "
                            f"{_HEADER.size}-byte header")
    magic, rate, count = _HEADER.unpack_from(data)
    channels = _CHANNELS.get(magic)
    if channels is None:
        raise JsonWireError(f"servo packet with magic {magic}: expected {MAGIC_16} (16 "
                            f"channels) or {MAGIC_32} (32 channels)")
    pwm = _PWM[channels]
    if len(data) < _HEADER.size + pwm.size:
        raise JsonWireError(f"servo packet of {len(data)} bytes: magic {magic} needs "
                            f"{_HEADER.size + pwm.size}")
    return ServoPacket(magic, rate, count, pwm.unpack_from(data, _HEADER.size))


def encode_servo_packet(frame_count: int, pwm_us: Sequence[int], frame_rate_hz: int = 400,
                        magic: int = MAGIC_16) -> bytes:
    """A servo packet as SITL sends it (for tests and tools); ``pwm_us`` is padded with 0."""
    channels = _CHANNELS.get(magic)
    if channels is None:
        raise ValueError(f"magic must be {MAGIC_16} or {MAGIC_32}, got {magic}")
    values = [int(v) for v in pwm_us]
    if len(values) > channels:
        raise ValueError(f"{len(values)} PWM values for a {channels}-channel packet")
    values += [0] * (channels - len(values))
    return _HEADER.pack(magic, frame_rate_hz, frame_count) + _PWM[channels].pack(*values)


class FrameKind(Enum):
    """What a servo packet is, given the ones before it (:class:`FrameCounter`)."""

    #: The next frame (possibly after lost ones): step the physics by its ``dt``.
    NEW = "new"
    #: The last frame again (SITL had no reply): answer again, do not step.
    DUPLICATE = "duplicate"
    #: SITL started again (its count went back, or it speaks from a new address): start the
    #: physics over, then treat the frame as the first.
    RESET = "reset"


@dataclass
class FrameCounter:
    """Frame numbers of one SITL instance: new, duplicate, lost, reset.

    Attributes
    ----------
    last : int or None
        The last frame count accepted (``None`` before the first).
    frames, duplicates, lost, resets : int
        New frames accepted; repeated frames; frames skipped (a jump of the count); restarts.
    """

    last: int | None = None
    source: object = None
    frames: int = 0
    duplicates: int = 0
    lost: int = 0
    resets: int = 0

    def classify(self, frame_count: int, source: object = None) -> FrameKind:
        """Count the packet numbered ``frame_count`` from ``source`` (the sender's address)."""
        last = self.last
        if last is not None and (frame_count < last
                                 or (source is not None and source != self.source)):
            self.resets += 1
            self.last, self.source = frame_count, source
            self.frames += 1
            return FrameKind.RESET
        if last is not None and frame_count == last:
            self.duplicates += 1
            return FrameKind.DUPLICATE
        if last is not None and frame_count > last + 1:
            self.lost += frame_count - last - 1
        self.last, self.source = frame_count, source
        self.frames += 1
        return FrameKind.NEW


@dataclass(frozen=True)
class SensorReply:
    """What the physics tells SITL after a frame (units and frames as in the module doc).

    Attributes
    ----------
    timestamp_s : float
    gyro_frd_rad_s : tuple of 3 float
    accel_frd_m_s2 : tuple of 3 float
        Specific force (what an accelerometer reads), not the acceleration.
    position_ned_m : tuple of 3 float
    velocity_ned_m_s : tuple of 3 float
    quaternion_wxyz : tuple of 4 float
    """

    timestamp_s: float
    gyro_frd_rad_s: tuple[float, float, float]
    accel_frd_m_s2: tuple[float, float, float]
    position_ned_m: tuple[float, float, float]
    velocity_ned_m_s: tuple[float, float, float]
    quaternion_wxyz: tuple[float, float, float, float]


_REPLY_FORMAT = (
    '\n{"timestamp":%.9f,"imu":{"gyro":[%.9g,%.9g,%.9g],"accel_body":[%.9g,%.9g,%.9g]},'
    '"position":[%.9g,%.9g,%.9g],"velocity":[%.9g,%.9g,%.9g],'
    '"quaternion":[%.9g,%.9g,%.9g,%.9g]}\n'
)


def encode_reply(reply: SensorReply) -> bytes:
    """The reply line: ``\\n{...}\\n``, compact (no whitespace), every mandatory field.

    Raises
    ------
    ValueError
        A value is NaN or infinite (SITL would parse garbage), or a vector has the wrong
        length.
    """
    values = (reply.timestamp_s, *reply.gyro_frd_rad_s, *reply.accel_frd_m_s2,
              *reply.position_ned_m, *reply.velocity_ned_m_s, *reply.quaternion_wxyz)
    if len(values) != 17:
        raise ValueError(f"a sensor reply has 17 numbers, got {len(values)}")
    if not all(map(math.isfinite, values)):
        raise ValueError(f"a sensor reply value is not finite: {values}")
    return (_REPLY_FORMAT % values).encode("ascii")


def parse_reply(data: bytes) -> SensorReply:
    """The :class:`SensorReply` of a reply line (the inverse of :func:`encode_reply`).

    Raises
    ------
    JsonWireError
        Not framed by newlines, whitespace SITL cannot parse, or a mandatory field missing.
    """
    text = data.decode("ascii", errors="replace")
    if not (text.startswith("\n") and text.endswith("\n")):
        raise JsonWireError("a sensor reply must start and end with a newline")
    body = text[1:-1]
    if any(c.isspace() for c in body):
        raise JsonWireError("a sensor reply must have no whitespace (SITL parses it with "
                            "sscanf)")
    try:
        doc = json.loads(body)
        imu = doc["imu"]
        return SensorReply(
            float(doc["timestamp"]), tuple(imu["gyro"]), tuple(imu["accel_body"]),
            tuple(doc["position"]), tuple(doc["velocity"]), tuple(doc["quaternion"]),
        )
    except (ValueError, KeyError, TypeError) as exc:
        raise JsonWireError(f"not a complete sensor reply: {exc!r}") from None
