"""The one place that converts between the simulator's frames and MAVLink's.

Simulator: world ENU (x east, y north, z up), body FLU (x forward, y left, z up), ZYX Euler
angles ``(phi, theta, psi)`` with ``R_enu_flu = Rz(psi) Ry(theta) Rx(phi)`` and Euler-angle rates.

MAVLink: local NED (x north, y east, z down), body FRD (x forward, y right, z down), attitude
quaternions ``q = (w, x, y, z)`` of the body FRD frame in NED, body angular rates in FRD.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = [
    "body_rates_to_euler_rates",
    "enu_to_ned",
    "euler_from_rotation",
    "euler_rates_to_body_rates",
    "euler_to_quaternion_ned_frd",
    "flu_to_frd",
    "frd_to_flu",
    "ned_to_enu",
    "quaternion_from_rotation",
    "quaternion_ned_frd_to_euler",
    "rotation_from_euler",
    "rotation_from_quaternion",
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
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    return np.array(
        [
            [cy * cp, cy * sp * sr - sy * cr, cy * sp * cr + sy * sr],
            [sy * cp, sy * sp * sr + cy * cr, sy * sp * cr - cy * sr],
            [-sp, cp * sr, cp * cr],
        ]
    )


def euler_from_rotation(R: np.ndarray) -> tuple[float, float, float]:
    """ZYX Euler angles ``(roll, pitch, yaw)`` of a body-to-world rotation matrix."""
    pitch = -math.asin(max(-1.0, min(1.0, float(R[2, 0]))))
    roll = math.atan2(float(R[2, 1]), float(R[2, 2]))
    yaw = math.atan2(float(R[1, 0]), float(R[0, 0]))
    return roll, pitch, yaw


def quaternion_from_rotation(R: np.ndarray) -> np.ndarray:
    """Unit quaternion ``(w, x, y, z)`` with ``w >= 0`` of a rotation matrix (Shepperd)."""
    trace = R[0, 0] + R[1, 1] + R[2, 2]
    if trace > 0.0:
        s = 2.0 * math.sqrt(1.0 + trace)
        q = [0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s]
    elif R[0, 0] > R[1, 1] and R[0, 0] > R[2, 2]:
        s = 2.0 * math.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2])
        q = [(R[2, 1] - R[1, 2]) / s, 0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s]
    elif R[1, 1] > R[2, 2]:
        s = 2.0 * math.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2])
        q = [(R[0, 2] - R[2, 0]) / s, (R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s]
    else:
        s = 2.0 * math.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1])
        q = [(R[1, 0] - R[0, 1]) / s, (R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s]
    out = np.array(q, dtype=float)
    out /= np.linalg.norm(out)
    return -out if out[0] < 0.0 else out


def rotation_from_quaternion(q: np.ndarray) -> np.ndarray:
    """Rotation matrix of a quaternion ``(w, x, y, z)`` (normalised first)."""
    w, x, y, z = np.asarray(q, dtype=float) / np.linalg.norm(q)
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def euler_to_quaternion_ned_frd(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """MAVLink attitude quaternion (FRD body in NED) of simulator Euler angles (FLU in ENU)."""
    R_enu_flu = rotation_from_euler(roll, pitch, yaw)
    return quaternion_from_rotation(T_NED_ENU @ R_enu_flu @ T_FRD_FLU)


def quaternion_ned_frd_to_euler(q: np.ndarray) -> tuple[float, float, float]:
    """Simulator Euler angles (FLU in ENU) of a MAVLink attitude quaternion (FRD in NED)."""
    R_ned_frd = rotation_from_quaternion(q)
    return euler_from_rotation(T_NED_ENU @ R_ned_frd @ T_FRD_FLU)


def _euler_rate_matrix(roll: float, pitch: float) -> np.ndarray:
    """``W`` with ``omega_body = W(roll, pitch) [roll_dot, pitch_dot, yaw_dot]`` (ZYX)."""
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    return np.array([[1.0, 0.0, -sp], [0.0, cr, sr * cp], [0.0, -sr, cr * cp]])


def euler_rates_to_body_rates(roll: float, pitch: float, rates: np.ndarray) -> np.ndarray:
    """Body angular rates (in the frame the Euler angles are of) from Euler-angle rates."""
    return _euler_rate_matrix(roll, pitch) @ np.asarray(rates, dtype=float)


def body_rates_to_euler_rates(roll: float, pitch: float, omega: np.ndarray) -> np.ndarray:
    """Euler-angle rates from body angular rates (singular at ``|pitch| = pi/2``)."""
    return np.linalg.solve(_euler_rate_matrix(roll, pitch), np.asarray(omega, dtype=float))
