"""MAVLink 2 SET_ATTITUDE_TARGET: the wire form of :class:`interfaces.types.AttitudeTarget`.

The message is the one an ArduPilot or PX4 autopilot accepts from a companion computer:

- ``target_system`` = the UAV's system id, ``target_component`` = 1 (the autopilot);
- ``type_mask`` = 0: attitude, body rates and thrust are all used;
- ``q`` = ``(w, x, y, z)``, the attitude of body FRD in local NED (``bridge.frames``);
- body rates in FRD [rad/s], from the target's Euler-angle rates (eq. 20);
- ``thrust`` = ``U1 / U1_max`` in ``[0, 1]``.

Every field is float32 on the wire: the vehicle sees the quantised target, and so must any
in-process reference run (it encodes and decodes the same bytes).
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass

from pymavlink.dialects.v20 import common as mavlink2
from pymavlink.generator.mavcrc import x25crc

from bridge.frames import (
    body_rates_to_euler_rates,
    euler_rates_to_body_rates,
    euler_to_quaternion_ned_frd,
    quaternion_ned_frd_to_euler,
)
from interfaces.types import AttitudeTarget

__all__ = [
    "AUTOPILOT_COMPONENT",
    "TYPE_MASK_ATTITUDE_RATES_THRUST",
    "AttitudeTargetCodec",
    "CodecError",
    "DecodedAttitudeTarget",
    "frame_header",
    "payload_values",
]

TYPE_MASK_ATTITUDE_RATES_THRUST = 0
AUTOPILOT_COMPONENT = 1


_MSG = mavlink2.MAVLink_set_attitude_target_message
_FULL_PAYLOAD = _MSG.unpacker.size  # MAVLink 2 trims trailing zeros; unpack the padded payload
_HEADER = struct.Struct("<BBBBBBBHB")  # magic, len, incompat, compat, seq, sys, comp, msgid 24 bit
_CRC_EXTRA = bytes((_MSG.crc_extra,))
_CRC = struct.Struct("<H")


class CodecError(ValueError):
    """Bytes that are not one valid SET_ATTITUDE_TARGET."""


@dataclass(frozen=True)
class DecodedAttitudeTarget:
    """A received SET_ATTITUDE_TARGET."""

    source_system: int
    source_component: int
    target_system: int
    target_component: int
    time_boot_ms: int
    type_mask: int
    target: AttitudeTarget


class AttitudeTargetCodec:
    """Encode and decode SET_ATTITUDE_TARGET with pymavlink's generated MAVLink 2 classes.

    Parameters
    ----------
    source_system : int
        System id of the sender (the companion computer shares its UAV's id).
    max_thrust_n : float
        The thrust that the normalised value 1 stands for.
    source_component : int
        MAVLink component of the sender (default: onboard computer, 191).
    """

    def __init__(
        self,
        source_system: int,
        max_thrust_n: float,
        source_component: int = mavlink2.MAV_COMP_ID_ONBOARD_COMPUTER,
    ) -> None:
        if not 1 <= source_system <= 255:
            raise ValueError(f"MAVLink system ids are 1..255, got {source_system}")
        self.max_thrust_n = max_thrust_n
        self.mav = mavlink2.MAVLink(None, srcSystem=source_system, srcComponent=source_component)
        self._parser = mavlink2.MAVLink(None)
        self._parser.robust_parsing = False

    def encode(self, target: AttitudeTarget, target_system: int, time_boot_ms: int) -> bytes:
        """The MAVLink 2 frame for ``target`` addressed to ``target_system``."""
        q = euler_to_quaternion_ned_frd(target.roll_rad, target.pitch_rad, target.yaw_rad).tolist()
        p, q_flu, r_flu = euler_rates_to_body_rates(
            target.roll_rad,
            target.pitch_rad,
            (target.roll_rate_rad_s, target.pitch_rate_rad_s, target.yaw_rate_rad_s),
        ).tolist()
        q_rate, r = -q_flu, -r_flu  # FLU -> FRD (bridge.frames.flu_to_frd)
        thrust = float(min(max(target.thrust_n / self.max_thrust_n, 0.0), 1.0))
        time_ms = int(time_boot_ms) & 0xFFFFFFFF
        if self.mav.signing.sign_outgoing:  # a signed link: pymavlink signs it
            message = mavlink2.MAVLink_set_attitude_target_message(
                time_ms, target_system, AUTOPILOT_COMPONENT, TYPE_MASK_ATTITUDE_RATES_THRUST, q,
                p, q_rate, r, thrust,
            )
            return bytes(message.pack(self.mav))
        return _unsigned_frame(self.mav, _MSG.unpacker.pack(
            time_ms, *q, p, q_rate, r, thrust, target_system, AUTOPILOT_COMPONENT,
            TYPE_MASK_ATTITUDE_RATES_THRUST,
        ))

    def decode(self, data: bytes) -> DecodedAttitudeTarget:
        """Parse one frame; raises :class:`CodecError` on anything else."""
        fields = _unsigned_frame_fields(data)
        if fields is None:  # anything but a plain unsigned SET_ATTITUDE_TARGET: pymavlink's view
            try:
                message = self._parser.decode(bytearray(data))
            except Exception as exc:  # pymavlink raises MAVError and struct errors
                raise CodecError(f"not a valid MAVLink frame: {exc}") from None
            if message.get_type() != "SET_ATTITUDE_TARGET":
                raise CodecError(f"expected SET_ATTITUDE_TARGET, got {message.get_type()}")
            header = message.get_header()
            fields = (
                header.srcSystem, header.srcComponent, message.time_boot_ms, *message.q,
                message.body_roll_rate, message.body_pitch_rate, message.body_yaw_rate,
                message.thrust, message.target_system, message.target_component,
                message.type_mask,
            )
        (src_system, src_component, time_boot_ms, qw, qx, qy, qz, p, q_rate, r, thrust,
         target_system, target_component, type_mask) = fields
        q = (qw, qx, qy, qz)
        norm = math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
        if not math.isfinite(norm) or abs(norm - 1.0) > 1e-3:
            raise CodecError(f"attitude quaternion is not unit length (|q| = {norm:.6f})")
        if not (math.isfinite(p) and math.isfinite(q_rate) and math.isfinite(r)
                and math.isfinite(thrust)):
            raise CodecError("non-finite body rate or thrust")
        roll, pitch, yaw = quaternion_ned_frd_to_euler(q)
        # FRD -> FLU (bridge.frames.frd_to_flu), then body rates -> Euler-angle rates.
        roll_rate, pitch_rate, yaw_rate = body_rates_to_euler_rates(
            roll, pitch, (p, -q_rate, -r)).tolist()
        target = AttitudeTarget(
            roll, pitch, yaw, roll_rate, pitch_rate, yaw_rate,
            float(thrust) * self.max_thrust_n, self.max_thrust_n,
        )
        return DecodedAttitudeTarget(
            src_system, src_component, target_system, target_component, time_boot_ms,
            type_mask, target,
        )


def frame_header(frame: bytes) -> tuple[int, int, int, int, int, int, int, int] | None:
    """The MAVLink 2 header of ``frame``: ``(magic, length, incompat_flags, compat_flags, seq,
    sysid, compid, msgid)``, or ``None`` if ``frame`` does not start as a MAVLink 2 frame."""
    if len(frame) < _HEADER.size + 2 or frame[0] != 0xFD:
        return None
    *head, msgid_low, msgid_high = _HEADER.unpack_from(frame)
    return (*head, msgid_low | (msgid_high << 16))  # type: ignore[return-value]


def payload_values(frame: bytes, length: int) -> tuple:
    """SET_ATTITUDE_TARGET's payload fields in wire order (MAVLink 2 trims trailing zeros: the
    payload of ``length`` bytes after the header is padded back first)."""
    payload = bytes(frame[_HEADER.size : _HEADER.size + length]).ljust(_FULL_PAYLOAD, b"\0")
    return _MSG.unpacker.unpack(payload[:_FULL_PAYLOAD])


def _unsigned_frame(mav: mavlink2.MAVLink, payload: bytes) -> bytes:
    """The unsigned MAVLink 2 frame of a SET_ATTITUDE_TARGET ``payload`` (packed in wire
    order) from ``mav``'s system and component at its sequence number: the bytes of pymavlink's
    ``MAVLink_message._pack``, in fewer steps (trailing zeros trimmed, one byte kept; the
    X.25 CRC of header and payload with the message's CRC extra)."""
    payload = payload.rstrip(b"\0") or payload[:1]
    frame = _HEADER.pack(0xFD, len(payload), 0, 0, mav.seq, mav.srcSystem, mav.srcComponent,
                         _MSG.id & 0xFFFF, _MSG.id >> 16) + payload
    return frame + _CRC.pack(x25crc(frame[1:] + _CRC_EXTRA).crc)


def _unsigned_frame_fields(data: bytes) -> tuple | None:
    """The fields of an unsigned MAVLink 2 SET_ATTITUDE_TARGET frame with a good checksum
    (source system and component first, then the payload's fields in wire order), or ``None``
    for anything else, which pymavlink's parser then judges.

    The hot path of every world and recorder tick: one header unpack, one CRC (X.25 with the
    message's CRC extra, as pymavlink computes it) and one payload unpack.
    """
    header = frame_header(data)
    if header is None:
        return None
    _, length, incompat, _, _, src_system, src_component, msgid = header
    if incompat != 0 or msgid != _MSG.id or length > _FULL_PAYLOAD or len(data) != 12 + length:
        return None
    crc = x25crc(bytes(data[1 : 10 + length]) + _CRC_EXTRA).crc  # header, payload, the extra
    if crc != data[10 + length] | (data[11 + length] << 8):
        return None
    return (src_system, src_component, *payload_values(data, length))
