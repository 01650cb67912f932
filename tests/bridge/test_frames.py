"""Frame conversions against independent references (pymavlink's quaternion, explicit matrices)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from pymavlink.quaternion import Quaternion

from bridge import frames

RNG = np.random.default_rng(7)
ANGLES = [tuple(RNG.uniform([-1.4, -1.4, -math.pi], [1.4, 1.4, math.pi])) for _ in range(200)]


def test_vector_frames_are_involutions_with_the_right_axes() -> None:
    east_north_up = np.array([1.0, 2.0, 3.0])
    assert np.array_equal(frames.enu_to_ned(east_north_up), [2.0, 1.0, -3.0])
    assert np.array_equal(frames.ned_to_enu(frames.enu_to_ned(east_north_up)), east_north_up)
    assert np.array_equal(frames.flu_to_frd([1.0, 2.0, 3.0]), [1.0, -2.0, -3.0])
    many = RNG.normal(size=(10, 3))
    assert np.allclose(frames.ned_to_enu(frames.enu_to_ned(many)), many)


@pytest.mark.parametrize("roll, pitch, yaw", ANGLES)
def test_quaternion_matches_pymavlink_ned_euler(roll: float, pitch: float, yaw: float) -> None:
    # ENU/FLU (roll, pitch, yaw) is NED/FRD (roll, -pitch, pi/2 - yaw).
    q = frames.euler_to_quaternion_ned_frd(roll, pitch, yaw)
    reference = np.array(Quaternion([roll, -pitch, math.pi / 2 - yaw]).q)
    reference *= np.sign(reference[0]) or 1.0
    assert np.allclose(q, reference, atol=1e-12)
    assert abs(np.linalg.norm(q) - 1.0) < 1e-12 and q[0] >= 0.0


@pytest.mark.parametrize("roll, pitch, yaw", ANGLES[:50])
def test_euler_quaternion_round_trip(roll: float, pitch: float, yaw: float) -> None:
    back = frames.quaternion_ned_frd_to_euler(frames.euler_to_quaternion_ned_frd(roll, pitch, yaw))
    assert np.allclose(back, (roll, pitch, yaw), atol=1e-10)


def test_level_east_facing_vehicle_faces_east_in_ned() -> None:
    # psi = 0 in ENU: nose east; in NED that is yaw = +90 degrees.
    q = frames.euler_to_quaternion_ned_frd(0.0, 0.0, 0.0)
    R = frames.rotation_from_quaternion(q)
    assert np.allclose(R @ [1.0, 0.0, 0.0], [0.0, 1.0, 0.0])  # body x = east
    assert np.allclose(R @ [0.0, 0.0, 1.0], [0.0, 0.0, 1.0])  # body down = down


def test_rotation_matrix_is_zyx() -> None:
    roll, pitch, yaw = 0.3, -0.2, 1.1
    Rx = np.array([[1, 0, 0], [0, math.cos(roll), -math.sin(roll)],
                   [0, math.sin(roll), math.cos(roll)]])
    Ry = np.array([[math.cos(pitch), 0, math.sin(pitch)], [0, 1, 0],
                   [-math.sin(pitch), 0, math.cos(pitch)]])
    Rz = np.array([[math.cos(yaw), -math.sin(yaw), 0], [math.sin(yaw), math.cos(yaw), 0],
                   [0, 0, 1]])
    assert np.allclose(frames.rotation_from_euler(roll, pitch, yaw), Rz @ Ry @ Rx)
    assert np.allclose(frames.euler_from_rotation(Rz @ Ry @ Rx), (roll, pitch, yaw))


@pytest.mark.parametrize("roll, pitch, yaw", ANGLES[:50])
def test_body_rates_are_the_angular_velocity(roll: float, pitch: float, yaw: float) -> None:
    rates = RNG.normal(size=3)
    omega = frames.euler_rates_to_body_rates(roll, pitch, rates)
    # Finite difference of R(t): R' = R [omega]_x.
    h = 1e-6
    R0 = frames.rotation_from_euler(roll, pitch, yaw)
    R1 = frames.rotation_from_euler(roll + h * rates[0], pitch + h * rates[1], yaw + h * rates[2])
    skew = R0.T @ (R1 - R0) / h
    assert np.allclose([skew[2, 1], skew[0, 2], skew[1, 0]], omega, atol=1e-5)
    assert np.allclose(frames.body_rates_to_euler_rates(roll, pitch, omega), rates, atol=1e-9)


def test_mavlink_euler_angles_round_trip_through_the_quaternion() -> None:
    from bridge.frames import (
        euler_to_quaternion_ned_frd,
        ned_euler_from_quaternion,
        quaternion_from_ned_euler,
    )

    rng = np.random.default_rng(11)
    for _ in range(200):
        roll, yaw = rng.uniform(-math.pi, math.pi, 2)
        pitch = rng.uniform(-1.5, 1.5)
        q = quaternion_from_ned_euler(roll, pitch, yaw)
        np.testing.assert_allclose(ned_euler_from_quaternion(q), (roll, pitch, yaw), atol=1e-9)
    # Simulator level, facing east (psi = 0 in ENU): MAVLink roll 0, pitch 0, yaw +90 degrees.
    q = euler_to_quaternion_ned_frd(0.0, 0.0, 0.0)
    np.testing.assert_allclose(ned_euler_from_quaternion(q), (0.0, 0.0, math.pi / 2), atol=1e-12)


def test_state_from_telemetry_inverts_the_vehicle_frames() -> None:
    from bridge.gcs import Home, state_messages

    rng = np.random.default_rng(3)
    for _ in range(20):
        state = np.concatenate([rng.uniform(-5, 5, 6), rng.uniform(-0.6, 0.6, 2),
                                rng.uniform(-3, 3, 1), rng.uniform(-1, 1, 3)])
        attitude, _, local, _ = state_messages(0, state, Home())
        np.testing.assert_allclose(frames.state_from_telemetry(attitude, local), state,
                                   atol=1e-9)
