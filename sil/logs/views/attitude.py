"""The decoded attitude target view: each SET_ATTITUDE_TARGET frame, read back as numbers.

``/uav<i>/attitude_target/decoded`` (JSON, schema ``formation_sil.AttitudeTargetDecoded``), from
``uav/<i>/attitude_target``: the attitude ``(phi, theta, psi)`` and its Euler rates in degrees,
the FRD body rates as on the wire, the thrust ``T`` in newtons and normalised; a frame that does
not decode is written with ``valid: false`` and why.
"""

from __future__ import annotations

import math
from typing import Any, ClassVar

import numpy as np

from bridge.attitude_target import AttitudeTargetCodec, CodecError
from bridge.frames import euler_rates_to_body_rates, flu_to_frd
from sil.logs.views.base import DerivedMessage, json_bytes, json_schema
from sil.logs.views.json_values import INTEGER, NUMBER, number

__all__ = ["ATTITUDE_SCHEMA", "AttitudeView"]

ATTITUDE_SCHEMA: dict[str, Any] = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": "formation_sil.AttitudeTargetDecoded",
    "description": "A SET_ATTITUDE_TARGET frame decoded (simulator frames: ENU world, FLU body).",
    "type": "object",
    "properties": {
        "tick": INTEGER,
        "uav": INTEGER,
        "valid": {"type": "boolean", "description": "false: the frame did not decode"},
        "error": {"type": "string", "description": "why the frame did not decode"},
        "time_boot_ms": INTEGER,
        "source_system": INTEGER,
        "source_component": INTEGER,
        "target_system": INTEGER,
        "target_component": INTEGER,
        "type_mask": INTEGER,
        "roll_deg": NUMBER,
        "pitch_deg": NUMBER,
        "yaw_deg": NUMBER,
        "roll_rate_deg_s": {**NUMBER, "description": "Euler-angle rate"},
        "pitch_rate_deg_s": {**NUMBER, "description": "Euler-angle rate"},
        "yaw_rate_deg_s": {**NUMBER, "description": "Euler-angle rate"},
        "body_roll_rate_rad_s": {**NUMBER, "description": "FRD body rate, as on the wire"},
        "body_pitch_rate_rad_s": {**NUMBER, "description": "FRD body rate, as on the wire"},
        "body_yaw_rate_rad_s": {**NUMBER, "description": "FRD body rate, as on the wire"},
        "thrust_n": NUMBER,
        "thrust_normalized": NUMBER,
        "max_thrust_n": NUMBER,
    },
    "required": ["tick", "uav", "valid"],
}
_DECODED = json_schema(ATTITUDE_SCHEMA)


class AttitudeView:
    """``/uav<i>/attitude_target/decoded`` of every attitude-target frame.

    Parameters
    ----------
    n_uavs : int
        Number of vehicles N (UAVs 1..N).
    max_thrust_n : float
        Thrust that the normalised SET_ATTITUDE_TARGET thrust 1 stands for.
    """

    kinds: ClassVar[tuple[str, ...]] = ("attitude_target",)

    def __init__(self, n_uavs: int, max_thrust_n: float) -> None:
        self.max_thrust_n = max_thrust_n
        self._topics = [f"/uav{i}/attitude_target/decoded" for i in range(1, n_uavs + 1)]
        self._codecs: list[AttitudeTargetCodec | None] = [None] * n_uavs

    def derive(self, kind: str, uav: int, log_time_ns: int, frame: Any) -> list[DerivedMessage]:
        """The decoded frame of UAV ``uav`` (see :class:`.ViewBuilder`)."""
        data = json_bytes(self._decoded(uav, frame))
        return [(self._topics[uav - 1], _DECODED, data)]

    def _decoded(self, uav: int, frame: Any) -> dict[str, Any]:
        """The JSON object of one :class:`~sil.wire.messages.MavlinkFrame`."""
        codec = self._codecs[uav - 1]
        if codec is None:
            codec = self._codecs[uav - 1] = AttitudeTargetCodec(uav, self.max_thrust_n)
        out: dict[str, Any] = {"tick": frame.tick, "uav": uav}
        try:
            decoded = codec.decode(frame.frame)
        except CodecError as exc:
            out.update(valid=False, error=str(exc))
            return out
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
            roll_deg=number(deg(t.roll_rad)),
            pitch_deg=number(deg(t.pitch_rad)),
            yaw_deg=number(deg(t.yaw_rad)),
            roll_rate_deg_s=number(deg(t.roll_rate_rad_s)),
            pitch_rate_deg_s=number(deg(t.pitch_rate_rad_s)),
            yaw_rate_deg_s=number(deg(t.yaw_rate_rad_s)),
            body_roll_rate_rad_s=number(body[0]),
            body_pitch_rate_rad_s=number(body[1]),
            body_yaw_rate_rad_s=number(body[2]),
            thrust_n=number(t.thrust_n),
            thrust_normalized=number(t.thrust_normalized),
            max_thrust_n=number(t.max_thrust_n),
        )
        return out
