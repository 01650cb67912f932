"""From the TS force to thrust and attitude reference (paper eq. 18-20, DESIGN.md section 3).

With z up and yaw compensation::

    U1      = sqrt(u_x^2 + u_y^2 + (u_z + m g)^2)                      (18)
    phi_r   = asin((u_x sin psi - u_y cos psi) / U1)                    (19)
    theta_r = atan2(u_x cos psi + u_y sin psi, u_z + m g)

Saturation keeps the vertical part: the vertical force is clipped to ``[0, U1_max]``, then the
horizontal force is limited by the tilt bound and by what thrust remains.  The *realised* force
(what the saturated thrust and attitude produce) is returned for anti-windup.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from controller.params import QuadrotorParams
from interfaces.types import AttitudeTarget

__all__ = ["AttitudeTargetShaper", "ThrustAttitude", "force_to_thrust_attitude"]


@dataclass(frozen=True)
class ThrustAttitude:
    """Result of eq. (18)-(19) after saturation.

    Attributes
    ----------
    thrust_n : float
        Collective thrust ``U1``.
    roll_rad, pitch_rad : float
        ``phi_r`` and ``theta_r``.
    realized_force_n : ndarray of shape (3,)
        The TS force ``[u_x, u_y, u_z]`` that this thrust and attitude produce.
    saturated : bool
        True when the requested force was changed.
    """

    thrust_n: float
    roll_rad: float
    pitch_rad: float
    realized_force_n: np.ndarray
    saturated: bool


def force_to_thrust_attitude(
    force_n: np.ndarray,
    yaw_rad: float,
    params: QuadrotorParams,
    max_tilt_rad: float,
) -> ThrustAttitude:
    """Thrust and reference angles for a desired TS force (eq. 18-19).

    Parameters
    ----------
    force_n : ndarray of shape (3,)
        ``[u_x, u_y, u_z]``; ``u_z`` is the vertical force above ``m g``.
    yaw_rad : float
        Current (or reference) yaw ``psi`` used for the yaw compensation.
    params : QuadrotorParams
        Nominal parameters (mass, gravity, maximum thrust).
    max_tilt_rad : float
        Bound on the tilt of the thrust vector from vertical.
    """
    ux, uy, uz = float(force_n[0]), float(force_n[1]), float(force_n[2])
    mg = params.hover_thrust_n
    u_max = params.max_thrust_n
    vertical = min(max(uz + mg, 0.0), u_max)
    horizontal = math.hypot(ux, uy)
    limit = min(vertical * math.tan(max_tilt_rad), math.sqrt(max(u_max**2 - vertical**2, 0.0)))
    scale = 1.0
    if horizontal > limit:
        scale = limit / horizontal if horizontal > 0.0 else 0.0
    hx, hy = ux * scale, uy * scale
    thrust = math.sqrt(hx * hx + hy * hy + vertical * vertical)
    saturated = scale != 1.0 or vertical != uz + mg
    if thrust <= 0.0:
        return ThrustAttitude(0.0, 0.0, 0.0, np.array([0.0, 0.0, -mg]), True)
    s, c = math.sin(yaw_rad), math.cos(yaw_rad)
    roll = math.asin(max(-1.0, min(1.0, (hx * s - hy * c) / thrust)))
    pitch = math.atan2(hx * c + hy * s, vertical)
    return ThrustAttitude(thrust, roll, pitch, np.array([hx, hy, vertical - mg]), saturated)


class AttitudeTargetShaper:
    """Eq. (18)-(20) with memory: a TS force into an :class:`AttitudeTarget`.

    The target's roll and pitch rates are eq. (20)'s backward differences of the reference
    angles over one TS period; the yaw rate is 0 (the paper holds ``psi_r`` constant).

    Parameters
    ----------
    params : QuadrotorParams
        Nominal parameters.
    period_s : float
        The TS period ``T_T``.
    max_tilt_rad : float
        Tilt bound of the thrust vector.
    """

    def __init__(self, params: QuadrotorParams, period_s: float, max_tilt_rad: float) -> None:
        self.params, self.period_s, self.max_tilt_rad = params, period_s, max_tilt_rad
        self._previous = (0.0, 0.0)

    def shape(self, force_n: np.ndarray, yaw_rad: float) -> tuple[AttitudeTarget, ThrustAttitude]:
        """The target for ``force_n`` and the saturated thrust/attitude it came from."""
        shaped = force_to_thrust_attitude(force_n, yaw_rad, self.params, self.max_tilt_rad)
        roll_prev, pitch_prev = self._previous
        self._previous = (shaped.roll_rad, shaped.pitch_rad)
        target = AttitudeTarget(
            roll_rad=shaped.roll_rad,
            pitch_rad=shaped.pitch_rad,
            yaw_rad=yaw_rad,
            roll_rate_rad_s=(shaped.roll_rad - roll_prev) / self.period_s,
            pitch_rate_rad_s=(shaped.pitch_rad - pitch_prev) / self.period_s,
            yaw_rate_rad_s=0.0,
            thrust_n=shaped.thrust_n,
            max_thrust_n=self.params.max_thrust_n,
        )
        return target, shaped

    def reset(self) -> None:
        """Forget the previous angles (the next rates are taken from level)."""
        self._previous = (0.0, 0.0)
