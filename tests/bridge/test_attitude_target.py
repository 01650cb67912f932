"""SET_ATTITUDE_TARGET codec: real MAVLink 2 bytes, round trips, refusals."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink2

from bridge.attitude_target import AttitudeTargetCodec, CodecError
from interfaces.types import AttitudeTarget

MAX_THRUST = 11.23
RNG = np.random.default_rng(3)


def random_target() -> AttitudeTarget:
    roll, pitch, yaw = RNG.uniform([-0.6, -0.6, -3.0], [0.6, 0.6, 3.0])
    rates = RNG.normal(scale=0.5, size=3)
    return AttitudeTarget(roll, pitch, yaw, *rates, RNG.uniform(0, MAX_THRUST), MAX_THRUST)


def test_frame_is_mavlink2_set_attitude_target_for_the_uav() -> None:
    codec = AttitudeTargetCodec(3, MAX_THRUST)
    frame = codec.encode(random_target(), target_system=3, time_boot_ms=1500)
    assert frame[0] == 0xFD  # MAVLink 2 magic
    parsed = mavlink2.MAVLink(None).decode(bytearray(frame))
    assert parsed.get_type() == "SET_ATTITUDE_TARGET"
    assert parsed.target_system == 3 and parsed.target_component == 1
    assert parsed.type_mask == 0  # attitude, body rates and thrust all used
    assert parsed.get_header().srcSystem == 3
    assert parsed.get_header().srcComponent == mavlink2.MAV_COMP_ID_ONBOARD_COMPUTER
    assert parsed.time_boot_ms == 1500
    assert abs(np.linalg.norm(parsed.q) - 1.0) < 1e-6


@pytest.mark.parametrize("seed", range(30))
def test_round_trip_within_float32(seed: int) -> None:
    target = random_target()
    codec = AttitudeTargetCodec(1, MAX_THRUST)
    decoded = codec.decode(codec.encode(target, 1, 0)).target
    for name in ("roll_rad", "pitch_rad", "yaw_rad"):
        assert getattr(decoded, name) == pytest.approx(getattr(target, name), abs=1e-6)
    for name in ("roll_rate_rad_s", "pitch_rate_rad_s", "yaw_rate_rad_s"):
        assert getattr(decoded, name) == pytest.approx(getattr(target, name), abs=1e-5)
    assert decoded.thrust_n == pytest.approx(target.thrust_n, rel=1e-6)


def test_thrust_is_normalised_and_clipped() -> None:
    codec = AttitudeTargetCodec(1, MAX_THRUST)
    parser = mavlink2.MAVLink(None)
    half = AttitudeTarget.level(MAX_THRUST / 2, MAX_THRUST)
    assert parser.decode(bytearray(codec.encode(half, 1, 0))).thrust == pytest.approx(0.5)
    over = AttitudeTarget.level(2 * MAX_THRUST, MAX_THRUST)
    assert parser.decode(bytearray(codec.encode(over, 1, 0))).thrust == 1.0


def _frame(q: list[float], thrust: float = 0.5, rate: float = 0.0) -> bytes:
    mav = mavlink2.MAVLink(None, srcSystem=1, srcComponent=191)
    message = mavlink2.MAVLink_set_attitude_target_message(0, 1, 1, 0, q, rate, 0.0, 0.0, thrust)
    return bytes(message.pack(mav))


def test_refuses_non_unit_quaternion_nan_garbage_and_other_messages() -> None:
    codec = AttitudeTargetCodec(1, MAX_THRUST)
    with pytest.raises(CodecError, match="unit length"):
        codec.decode(_frame([0.9, 0.0, 0.0, 0.0]))
    with pytest.raises(CodecError, match="non-finite"):
        codec.decode(_frame([1.0, 0.0, 0.0, 0.0], thrust=math.nan))
    with pytest.raises(CodecError, match="non-finite"):
        codec.decode(_frame([1.0, 0.0, 0.0, 0.0], rate=math.inf))
    with pytest.raises(CodecError):
        codec.decode(b"\x00\x01garbage")
    good = bytearray(_frame([1.0, 0.0, 0.0, 0.0]))
    good[-1] ^= 0xFF  # broken CRC
    with pytest.raises(CodecError):
        codec.decode(bytes(good))
    heartbeat = mavlink2.MAVLink_heartbeat_message(18, 8, 0, 0, 4, 3)
    with pytest.raises(CodecError, match="expected SET_ATTITUDE_TARGET"):
        codec.decode(bytes(heartbeat.pack(mavlink2.MAVLink(None, 1, 191))))


def test_bad_system_id_is_refused() -> None:
    with pytest.raises(ValueError, match=r"1\.\.255"):
        AttitudeTargetCodec(0, MAX_THRUST)
