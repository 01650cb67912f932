"""Plain data types shared by the controllers, the bridge and the simulator.

Frames: world ENU (z up), body FLU, ZYX Euler angles ``(phi, theta, psi)`` = (roll, pitch, yaw),
as the plant FMU and DESIGN.md section 2 use them.  Conversions to MAVLink's NED/FRD live in
``bridge.frames`` only.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = [
    "ANGLES",
    "ANGLE_RATES",
    "POSITION",
    "STATE_NAMES",
    "VELOCITY",
    "AttitudeTarget",
    "ReferenceSample",
    "rotational_state",
    "translational_state",
]

#: Order of the 12-element vehicle state (the plant FMU's outputs).
STATE_NAMES = (
    "x", "y", "z", "vx", "vy", "vz", "phi", "theta", "psi", "phi_dot", "theta_dot", "psi_dot",
)
POSITION = slice(0, 3)
VELOCITY = slice(3, 6)
ANGLES = slice(6, 9)
ANGLE_RATES = slice(9, 12)

_TS_ORDER = np.array([0, 3, 1, 4, 2, 5])  # [x, vx, y, vy, z, vz]
_RS_ORDER = np.array([6, 9, 7, 10, 8, 11])  # [phi, phi_dot, theta, theta_dot, psi, psi_dot]


def translational_state(state: np.ndarray) -> np.ndarray:
    """``X_T = [x, vx, y, vy, z, vz]`` (eq. 5) from a 12-element vehicle state."""
    return state[_TS_ORDER]


def rotational_state(state: np.ndarray) -> np.ndarray:
    """``X_R = [phi, phi_dot, theta, theta_dot, psi, psi_dot]`` (eq. 3) from a vehicle state."""
    return state[_RS_ORDER]


@dataclass(frozen=True)
class ReferenceSample:
    """Where one vehicle should be at one instant (ENU).

    Attributes
    ----------
    position_m : ndarray of shape (3,)
    velocity_m_s : ndarray of shape (3,)
    """

    position_m: np.ndarray
    velocity_m_s: np.ndarray

    def translational(self) -> np.ndarray:
        """``r_s = [x_r, vx_r, y_r, vy_r, z_r, vz_r]`` (section 3.1)."""
        out = np.empty(6)
        out[0::2] = self.position_m
        out[1::2] = self.velocity_m_s
        return out


@dataclass(frozen=True)
class AttitudeTarget:
    """The TS -> RS interface: the content of a MAVLink SET_ATTITUDE_TARGET.

    Attributes
    ----------
    roll_rad, pitch_rad, yaw_rad : float
        ZYX Euler angles of the target attitude (ENU world, FLU body), eq. (19).
    roll_rate_rad_s, pitch_rate_rad_s, yaw_rate_rad_s : float
        Euler-angle rates of the target, eq. (20).
    thrust_n : float
        Collective thrust ``U1`` [N], eq. (18).
    max_thrust_n : float
        Thrust that the normalised value 1 stands for.
    """

    roll_rad: float
    pitch_rad: float
    yaw_rad: float
    roll_rate_rad_s: float
    pitch_rate_rad_s: float
    yaw_rate_rad_s: float
    thrust_n: float
    max_thrust_n: float

    @property
    def thrust_normalized(self) -> float:
        """``thrust_n / max_thrust_n`` in ``[0, 1]``."""
        return self.thrust_n / self.max_thrust_n

    def rotational_reference(self) -> np.ndarray:
        """RS reference ``[phi_r, phi_dot_r, theta_r, theta_dot_r, psi_r, psi_dot_r]``."""
        return np.array(
            [
                self.roll_rad,
                self.roll_rate_rad_s,
                self.pitch_rad,
                self.pitch_rate_rad_s,
                self.yaw_rad,
                self.yaw_rate_rad_s,
            ]
        )

    @classmethod
    def level(cls, thrust_n: float, max_thrust_n: float, yaw_rad: float = 0.0) -> AttitudeTarget:
        """Level attitude at a given thrust (the failsafe target at hover thrust)."""
        return cls(0.0, 0.0, yaw_rad, 0.0, 0.0, 0.0, thrust_n, max_thrust_n)
