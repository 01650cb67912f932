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
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

__all__ = ["Ground"]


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
