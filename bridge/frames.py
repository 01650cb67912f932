"""The one place that converts between the simulator's frames and MAVLink's.

Simulator: world ENU (x east, y north, z up), body FLU (x forward, y left, z up), ZYX Euler
angles ``(phi, theta, psi)`` with ``R_enu_flu = Rz(psi) Ry(theta) Rx(phi)`` and Euler-angle rates.

MAVLink: local NED (x north, y east, z down), body FRD (x forward, y right, z down), attitude
quaternions ``q = (w, x, y, z)`` of the body FRD frame in NED, body angular rates in FRD.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Protocol

import numpy as np

__all__ = [
    "AttitudeTelemetry",
    "LocalPositionTelemetry",
    "body_rates_to_euler_rates",
    "enu_to_body_frd",
    "enu_to_ned",
    "euler_from_rotation",
    "euler_rates_to_body_rates",
    "euler_to_quaternion_ned_frd",
    "flu_to_frd",
    "frd_to_flu",
    "mavlink_kinematics",
    "ned_euler_from_quaternion",
    "ned_to_enu",
    "quaternion_from_ned_euler",
    "quaternion_from_rotation",
    "quaternion_ned_frd_to_euler",
    "rotation_from_euler",
    "rotation_from_quaternion",
    "state_from_telemetry",
]

#: ``v_ned = T_NED_ENU v_enu`` (a symmetric involution).
T_NED_ENU = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]])
#: ``v_frd = T_FRD_FLU v_flu`` (a symmetric involution).
T_FRD_FLU = np.diag([1.0, -1.0, -1.0])


def enu_to_ned(v: np.ndarray) -> np.ndarray:
    """A vector (or an (N, 3) array of them) from ENU to NED."""
    return np.asarray(v, dtype=float) @ T_NED_ENU.T


def ned_to_enu(v: np.ndarray) -> np.ndarray:
    """A vector (or an (N, 3) array of them) from NED to ENU."""
    return np.asarray(v, dtype=float) @ T_NED_ENU.T


def flu_to_frd(v: np.ndarray) -> np.ndarray:
    """A body vector (rates, forces) from FLU to FRD."""
    return np.asarray(v, dtype=float) @ T_FRD_FLU.T


def frd_to_flu(v: np.ndarray) -> np.ndarray:
    """A body vector from FRD to FLU."""
    return np.asarray(v, dtype=float) @ T_FRD_FLU.T


def rotation_from_euler(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """``R = Rz(yaw) Ry(pitch) Rx(roll)`` (body to world, ZYX)."""
    return np.array(_rotation_from_euler(roll, pitch, yaw))


def _rotation_from_euler(roll: float, pitch: float, yaw: float) -> tuple[tuple[float, ...], ...]:
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return (
        (cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr),
        (sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr),
        (-sp, cp * sr, cp * cr),
    )


def euler_from_rotation(R: np.ndarray) -> tuple[float, float, float]:
    """ZYX Euler angles ``(roll, pitch, yaw)`` of a body-to-world rotation matrix."""
    pitch = -math.asin(max(-1.0, min(1.0, float(R[2][0]))))
    roll = math.atan2(float(R[2][1]), float(R[2][2]))
    yaw = math.atan2(float(R[1][0]), float(R[0][0]))
    return roll, pitch, yaw


def quaternion_from_rotation(R: np.ndarray) -> np.ndarray:
    """Unit quaternion ``(w, x, y, z)`` with ``w >= 0`` of a rotation matrix (Shepperd)."""
    return np.array(_quaternion_from_rotation(R))


def _quaternion_from_rotation(R: Sequence[Sequence[float]]) -> tuple[float, float, float, float]:
    r00, r01, r02 = R[0]
    r10, r11, r12 = R[1]
    r20, r21, r22 = R[2]
    trace = r00 + r11 + r22
    if trace > 0.0:
        s = 2.0 * math.sqrt(1.0 + trace)
        q = (0.25 * s, (r21 - r12) / s, (r02 - r20) / s, (r10 - r01) / s)
    elif r00 > r11 and r00 > r22:
        s = 2.0 * math.sqrt(1.0 + r00 - r11 - r22)
        q = ((r21 - r12) / s, 0.25 * s, (r01 + r10) / s, (r02 + r20) / s)
    elif r11 > r22:
        s = 2.0 * math.sqrt(1.0 + r11 - r00 - r22)
        q = ((r02 - r20) / s, (r01 + r10) / s, 0.25 * s, (r12 + r21) / s)
    else:
        s = 2.0 * math.sqrt(1.0 + r22 - r00 - r11)
        q = ((r10 - r01) / s, (r02 + r20) / s, (r12 + r21) / s, 0.25 * s)
    norm = math.sqrt(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3])
    sign = -1.0 if q[0] < 0.0 else 1.0
    return (sign * q[0] / norm, sign * q[1] / norm, sign * q[2] / norm, sign * q[3] / norm)


def rotation_from_quaternion(q: Sequence[float]) -> np.ndarray:
    """Rotation matrix of a quaternion ``(w, x, y, z)`` (normalised first)."""
    return np.array(_rotation_from_quaternion(q))


def _rotation_from_quaternion(q: Sequence[float]) -> tuple[tuple[float, ...], ...]:
    w, x, y, z = (float(v) for v in q)
    norm = math.sqrt(w * w + x * x + y * y + z * z)
    w, x, y, z = w / norm, x / norm, y / norm, z / norm
    return (
        (1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)),
        (2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)),
        (2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)),
    )


def _swap_frames(R: Sequence[Sequence[float]]) -> tuple[tuple[float, ...], ...]:
    """``T_NED_ENU R T_FRD_FLU``; the same map takes ENU/FLU to NED/FRD and back."""
    (a, b, c), (d, e, f), (g, h, i) = R
    # T_NED_ENU swaps rows 0 and 1 and negates row 2; T_FRD_FLU negates columns 1 and 2.
    return ((d, -e, -f), (a, -b, -c), (-g, h, i))


def euler_to_quaternion_ned_frd(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """MAVLink attitude quaternion (FRD body in NED) of simulator Euler angles (FLU in ENU)."""
    return np.array(_quaternion_from_rotation(_swap_frames(_rotation_from_euler(roll, pitch, yaw))))


def quaternion_ned_frd_to_euler(q: Sequence[float]) -> tuple[float, float, float]:
    """Simulator Euler angles (FLU in ENU) of a MAVLink attitude quaternion (FRD in NED)."""
    return euler_from_rotation(_swap_frames(_rotation_from_quaternion(q)))


def euler_rates_to_body_rates(roll: float, pitch: float, rates: Sequence[float]) -> np.ndarray:
    """Body angular rates (in the frame the Euler angles are of) from Euler-angle rates (ZYX)."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    droll, dpitch, dyaw = (float(v) for v in rates)
    return np.array(
        [droll - sp * dyaw, cr * dpitch + sr * cp * dyaw, -sr * dpitch + cr * cp * dyaw]
    )


def body_rates_to_euler_rates(roll: float, pitch: float, omega: Sequence[float]) -> np.ndarray:
    """Euler-angle rates from body angular rates (singular at ``|pitch| = pi/2``)."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, tp = math.cos(pitch), math.tan(pitch)
    p, q, r = (float(v) for v in omega)
    lateral = q * sr + r * cr
    return np.array([p + lateral * tp, q * cr - r * sr, lateral / cp])


def ned_euler_from_quaternion(q: Sequence[float]) -> tuple[float, float, float]:
    """MAVLink's ZYX Euler angles (roll, pitch, yaw of FRD in NED) of a (w, x, y, z) quaternion,
    as in ATTITUDE."""
    w, x, y, z = q
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2.0 * (w * y - z * x))))
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return roll, pitch, yaw


def quaternion_from_ned_euler(roll: float, pitch: float, yaw: float) -> tuple[float, ...]:
    """The (w, x, y, z) quaternion of MAVLink ZYX Euler angles (the inverse of
    :func:`ned_euler_from_quaternion`)."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return (cr * cp * cy + sr * sp * sy, sr * cp * cy - cr * sp * sy,
            cr * sp * cy + sr * cp * sy, cr * cp * sy - sr * sp * cy)


def mavlink_kinematics(
    state: Sequence[float], origin_enu: Sequence[float] = (0.0, 0.0, 0.0)
) -> tuple[tuple[float, ...], tuple[float, ...], tuple[float, ...], tuple[float, ...]]:
    """A simulator state (ENU / FLU, Euler angles and their rates) as MAVLink sees it.

    Plain floats, for a per-frame path (an autopilot's physics at hundreds of hertz).

    Parameters
    ----------
    state : sequence of 12 float
        ``x y z vx vy vz phi theta psi phi_dot theta_dot psi_dot`` (:mod:`interfaces.types`).
    origin_enu : sequence of 3 float
        The local origin (home) in the simulator's world frame [m].

    Returns
    -------
    position_ned, velocity_ned, quaternion_wxyz, body_rates_frd : tuple of float
        Position relative to ``origin_enu`` and velocity in NED, the attitude of the FRD body
        in NED, the body angular rates in FRD.
    """
    x, y, z, vx, vy, vz, roll, pitch, yaw = (float(v) for v in state[:9])
    p, q, r = euler_rates_to_body_rates(roll, pitch, state[9:12]).tolist()
    ox, oy, oz = (float(v) for v in origin_enu)
    quaternion = _quaternion_from_rotation(_swap_frames(_rotation_from_euler(roll, pitch, yaw)))
    # T_NED_ENU swaps x and y and negates z; T_FRD_FLU negates y and z.
    return ((y - oy, x - ox, oz - z), (vy, vx, -vz), quaternion, (p, -q, -r))


def enu_to_body_frd(roll: float, pitch: float, yaw: float, v_enu: Sequence[float]
                    ) -> tuple[float, float, float]:
    """A world ENU vector in the body FRD frame of the simulator attitude ``roll, pitch, yaw``
    (``T_FRD_FLU R^T v``), as plain floats."""
    R = _rotation_from_euler(roll, pitch, yaw)
    a, b, c = (float(v) for v in v_enu)
    fx = R[0][0] * a + R[1][0] * b + R[2][0] * c
    fy = R[0][1] * a + R[1][1] * b + R[2][1] * c
    fz = R[0][2] * a + R[1][2] * b + R[2][2] * c
    return (fx, -fy, -fz)


class AttitudeTelemetry(Protocol):
    """What is read of MAVLink's ATTITUDE: ZYX Euler angles of the FRD body in NED [rad] and the
    body angular rates in FRD [rad/s]."""

    roll: float
    pitch: float
    yaw: float
    rollspeed: float
    pitchspeed: float
    yawspeed: float


class LocalPositionTelemetry(Protocol):
    """What is read of MAVLink's LOCAL_POSITION_NED: position [m] and velocity [m/s] in the
    vehicle's local NED frame."""

    x: float
    y: float
    z: float
    vx: float
    vy: float
    vz: float


def state_from_telemetry(attitude: AttitudeTelemetry, local: LocalPositionTelemetry) -> np.ndarray:
    """The simulator state (ENU / FLU, :mod:`interfaces.types`) of a vehicle's telemetry.

    Parameters
    ----------
    attitude : AttitudeTelemetry
        ATTITUDE: ``(roll, pitch, yaw)`` of FRD in NED and ``omega_frd``.
    local : LocalPositionTelemetry
        LOCAL_POSITION_NED, in the vehicle's local frame.

    Returns
    -------
    numpy.ndarray, shape (12,)
        ``x y z vx vy vz phi theta psi phi_dot theta_dot psi_dot``: position and velocity in ENU
        (relative to the vehicle's local origin), ZYX Euler angles of FLU in ENU and their rates.
    """
    q = quaternion_from_ned_euler(attitude.roll, attitude.pitch, attitude.yaw)
    phi, theta, psi = quaternion_ned_frd_to_euler(q)
    omega_flu = frd_to_flu(np.array([attitude.rollspeed, attitude.pitchspeed, attitude.yawspeed]))
    rates = body_rates_to_euler_rates(phi, theta, omega_flu)
    position = ned_to_enu(np.array([local.x, local.y, local.z], dtype=float))
    velocity = ned_to_enu(np.array([local.vx, local.vy, local.vz], dtype=float))
    return np.array([*position, *velocity, phi, theta, psi, *rates], dtype=float)
