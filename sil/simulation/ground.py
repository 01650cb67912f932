"""The ground under a vehicle: a one-sided contact at ``z = 0`` for a plant that has none.

The plant FMU integrates a free rigid body.  A vehicle that descends to the ground must rest
on it, and its accelerometer must read the ground's reaction (``-g`` on the body z axis at rest,
what ArduPilot's arming checks and land detector expect).  :class:`Ground` is that contact, as
additive accelerations on the FMU's disturbance inputs (``dist_roll, dist_pitch, dist_yaw,
dist_x, dist_y, dist_z``, per unit mass and inertia):

- vertical: a pre-loaded spring-damper (natural frequency ``wn``, damping ``zeta``), one-sided
  (it pushes, never pulls), pre-loaded so that a vehicle without thrust rests at exactly
  ``z = 0``;
- horizontal and yaw: viscous friction, scaled by how firmly the vehicle sits;
- roll and pitch: the legs' restoring moment (a stiff spring-damper on the angles), scaled the
  same way.

Because these are contact forces, they are part of the specific force an accelerometer
measures.

A vehicle that has flown (been higher than :data:`FLOWN_HEIGHT_M`) and comes back into contact
has touched down, at its descent speed then (ArduPilot's SITL says "SIM Hit ground at ... m/s").
Faster than :data:`TOUCHDOWN_SPEED_MAX_M_S` it has hit the ground: the world stops it there
(:mod:`sil.simulation.world_core`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["FLOWN_HEIGHT_M", "TOUCHDOWN_SPEED_MAX_M_S", "Ground", "Touchdown"]

#: A vehicle that has been this high has flown: its next contact with the ground is a touchdown.
FLOWN_HEIGHT_M = 0.5
#: The fastest descent a vehicle survives at touchdown [m/s]: twice ArduCopter's default
#: fastest commanded descent (WPNAV_SPEED_DN, 1.5 m/s; LAND_SPEED is 0.5 m/s), so that every
#: descent an autopilot flies lands, and a fall from 0.5 m (3.1 m/s) or a dive does not.
TOUCHDOWN_SPEED_MAX_M_S = 3.0


@dataclass(frozen=True)
class Touchdown:
    """A vehicle that had flown came into contact with the ground.

    Attributes
    ----------
    index : int
        The vehicle (0-based).
    speed_m_s : float
        Its descent speed at the contact [m/s].
    time_s : float
        When [s].
    """

    index: int
    speed_m_s: float
    time_s: float

    @property
    def hard(self) -> bool:
        """Faster than :data:`TOUCHDOWN_SPEED_MAX_M_S`: it hit the ground."""
        return self.speed_m_s > TOUCHDOWN_SPEED_MAX_M_S


@dataclass(frozen=True)
class Ground:
    """One-sided contact at ``z = 0`` (ENU), as disturbance accelerations.

    Attributes
    ----------
    g : float
        Gravity [m/s²].
    wn, zeta : float
        Vertical spring-damper: natural frequency [rad/s] and damping ratio.
    wn_tilt : float
        Natural frequency of the legs' restoring moment on roll and pitch [rad/s].
    friction : float
        Horizontal viscous friction when fully resting [1/s].
    """

    g: float = 9.81
    wn: float = 40.0
    zeta: float = 1.0
    wn_tilt: float = 25.0
    friction: float = 4.0

    @property
    def rest_depth_m(self) -> float:
        """How far the spring is compressed by the vehicle's weight: the pre-load."""
        return self.g / self.wn**2

    def contact(self, state: np.ndarray) -> np.ndarray:
        """``[dist_roll, dist_pitch, dist_yaw, dist_x, dist_y, dist_z]`` for a 12-element ENU
        state (zeros in the air)."""
        z, vz = float(state[2]), float(state[5])
        depth = self.rest_depth_m - z
        if depth <= 0.0:
            return np.zeros(6)
        push = self.wn**2 * depth - 2.0 * self.zeta * self.wn * vz
        if push <= 0.0:
            return np.zeros(6)
        share = min(1.0, push / self.g)  # how firmly it sits, 0..1
        k_tilt, c_tilt = self.wn_tilt**2, 2.0 * self.wn_tilt
        rub = self.friction * share
        return np.array([
            -(k_tilt * state[6] + c_tilt * state[9]) * share,
            -(k_tilt * state[7] + c_tilt * state[10]) * share,
            -5.0 * rub * state[11],
            -rub * state[3],
            -rub * state[4],
            push,
        ])

    def resting(self, state: np.ndarray, tolerance_m: float = 0.05) -> bool:
        """Whether the vehicle sits on the ground (within ``tolerance_m``, nearly still)."""
        speed = math.hypot(math.hypot(float(state[3]), float(state[4])), float(state[5]))
        return float(state[2]) <= tolerance_m and speed < 0.1
