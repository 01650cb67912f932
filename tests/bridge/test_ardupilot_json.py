"""The JSON physics interface's wire format: both servo packets, frame counts, the reply line."""

from __future__ import annotations

import json
import math
import struct

import pytest

from bridge.ardupilot_json import (
    MAGIC_16,
    MAGIC_32,
    FrameCounter,
    FrameKind,
    JsonWireError,
    SensorReply,
    encode_reply,
    encode_servo_packet,
    parse_reply,
    parse_servo_packet,
)

REPLY = SensorReply(12.5, (0.1, -0.2, 0.3), (0.0, 0.0, -9.81), (1.0, 2.0, -3.0),
                    (0.5, -0.5, 0.25), (0.7071067811865476, 0.0, 0.0, 0.7071067811865476))


@pytest.mark.parametrize(("magic", "channels"), [(MAGIC_16, 16), (MAGIC_32, 32)])
def test_servo_packets_of_both_magics_parse(magic: int, channels: int) -> None:
    pwm = [1000 + 10 * i for i in range(channels)]
    raw = struct.pack(f"<HHI{channels}H", magic, 400, 77, *pwm)
    packet = parse_servo_packet(raw)
    assert (packet.magic, packet.frame_rate_hz, packet.frame_count) == (magic, 400, 77)
    assert packet.pwm_us == tuple(pwm)
    assert packet.dt_s == pytest.approx(1 / 400)
    assert encode_servo_packet(77, pwm, 400, magic) == raw
    assert parse_servo_packet(raw + b"tail").pwm_us == tuple(pwm)  # a longer datagram is fine


@pytest.mark.parametrize(("raw", "why"), [
    (b"\x1aH\x90", "header"),
    (struct.pack("<HHI16H", 1234, 400, 1, *[1500] * 16), "magic 1234"),
    (struct.pack("<HHI16H", MAGIC_32, 400, 1, *[1500] * 16), "needs 72"),
])
def test_a_datagram_that_is_no_servo_packet_is_refused(raw: bytes, why: str) -> None:
    with pytest.raises(JsonWireError, match=why):
        parse_servo_packet(raw)


def test_a_frame_rate_of_zero_has_no_time_step() -> None:
    assert parse_servo_packet(encode_servo_packet(0, [1000] * 4, 0)).dt_s is None


def test_frame_counts_new_lost_duplicate_and_reset() -> None:
    counter = FrameCounter()
    source = ("127.0.0.1", 40000)
    assert counter.classify(0, source) is FrameKind.NEW
    assert counter.classify(1, source) is FrameKind.NEW
    assert counter.classify(1, source) is FrameKind.DUPLICATE  # SITL had no reply: resends
    assert counter.classify(5, source) is FrameKind.NEW  # 2, 3, 4 lost
    assert (counter.frames, counter.duplicates, counter.lost, counter.resets) == (3, 1, 3, 0)
    assert counter.classify(0, source) is FrameKind.RESET  # SITL restarted: count from 0
    assert counter.classify(1, ("127.0.0.1", 40001)) is FrameKind.RESET  # a new process
    assert counter.classify(2, ("127.0.0.1", 40001)) is FrameKind.NEW
    assert (counter.frames, counter.duplicates, counter.lost, counter.resets) == (6, 1, 3, 2)


def test_the_reply_is_one_compact_line_with_every_mandatory_field() -> None:
    line = encode_reply(REPLY)
    text = line.decode()
    assert text.startswith('\n{"') and text.endswith("}\n")
    assert not any(c.isspace() for c in text[1:-1])  # SITL's sscanf stops at whitespace
    doc = json.loads(text)
    assert set(doc) == {"timestamp", "imu", "position", "velocity", "quaternion"}
    assert set(doc["imu"]) == {"gyro", "accel_body"}
    assert doc["timestamp"] == 12.5
    assert doc["imu"]["gyro"] == [0.1, -0.2, 0.3]
    assert doc["imu"]["accel_body"] == [0.0, 0.0, -9.81]
    assert doc["position"] == [1.0, 2.0, -3.0]
    assert doc["velocity"] == [0.5, -0.5, 0.25]
    assert doc["quaternion"] == pytest.approx([math.sqrt(0.5), 0, 0, math.sqrt(0.5)])
    back = parse_reply(line)
    assert back.timestamp_s == REPLY.timestamp_s and back.position_ned_m == REPLY.position_ned_m
    assert back.quaternion_wxyz == pytest.approx(REPLY.quaternion_wxyz, abs=1e-9)


def test_a_reply_with_a_non_finite_value_is_refused() -> None:
    with pytest.raises(ValueError, match="not finite"):
        encode_reply(SensorReply(1.0, (math.nan, 0.0, 0.0), REPLY.accel_frd_m_s2,
                                 REPLY.position_ned_m, REPLY.velocity_ned_m_s,
                                 REPLY.quaternion_wxyz))


@pytest.mark.parametrize(("line", "why"), [
    (b'{"timestamp":1}\n', "newline"),
    (b'\n{"timestamp": 1}\n', "whitespace"),
    (b'\n{"timestamp":1,"imu":{"gyro":[0,0,0]}}\n', "accel_body"),
])
def test_parse_reply_names_what_sitl_would_not_take(line: bytes, why: str) -> None:
    with pytest.raises(JsonWireError, match=why):
        parse_reply(line)


def test_the_fast_mavlink_kinematics_agree_with_the_frame_conversions() -> None:
    import numpy as np

    from bridge.frames import (
        enu_to_body_frd,
        enu_to_ned,
        euler_rates_to_body_rates,
        euler_to_quaternion_ned_frd,
        flu_to_frd,
        mavlink_kinematics,
        rotation_from_euler,
    )

    rng = np.random.default_rng(16)
    for _ in range(50):
        state = rng.normal(size=12)
        origin = rng.normal(size=3)
        position, velocity, q, rates = mavlink_kinematics(state, origin)
        np.testing.assert_allclose(position, enu_to_ned(state[:3] - origin), atol=1e-12)
        np.testing.assert_allclose(velocity, enu_to_ned(state[3:6]), atol=1e-12)
        np.testing.assert_allclose(q, euler_to_quaternion_ned_frd(*state[6:9]), atol=1e-12)
        np.testing.assert_allclose(
            rates, flu_to_frd(euler_rates_to_body_rates(state[6], state[7], state[9:12])),
            atol=1e-12)
        v = rng.normal(size=3)
        np.testing.assert_allclose(enu_to_body_frd(*state[6:9], v),
                                   flu_to_frd(rotation_from_euler(*state[6:9]).T @ v),
                                   atol=1e-12)
