"""Four rotors between an autopilot's PWM outputs and the plant FMU's inputs.

The plant FMU takes the collective thrust and body torques (``U1..U4``) and the rotor speed
residual ``Omega_r`` of the gyroscopic terms.  An autopilot drives four ESCs with PWM.  This
module is the physics in between, per rotor ``i`` (``dt`` is the physics frame):

.. code-block:: text

    c_i   = (pwm_i - PWM_MIN) / (PWM_MAX - PWM_MIN)          ESC command, clipped to [0, 1]
    s_i   = (c_i - SPIN_MIN) / (SPIN_MAX - SPIN_MIN)         ESC dead band and saturation,
                                                             clipped to [0, 1]
    w_i*  = W_MAX s_i                                        commanded rotor speed [rad/s]
    dw_i/dt = (w_i* - w_i) / tau                             first-order rotor lag (exact
                                                             discretisation over dt)
    T_i = b w_i^2,   Q_i = d w_i^2                           thrust [N], drag torque [N m]

The paper prints no rotor coefficients (it defers its parameters to its ref. [19]); ``b`` is the
thrust coefficient of the widely used set its mass, arm and inertias come from (3.13e-5 N s^2),
``W_MAX`` follows from the paper's thrust bound (``4 b W_MAX^2 = 11.23 N``: 299.5 rad/s) and ``d``
from its yaw-input bound (two rotors of one spin at ``W_MAX``, the others stopped, give
``|U4| = 2 d W_MAX^2 = 0.16 N m``: d = 8.92e-7 N m s^2), so that the rotors' authority is the
paper's input bounds.

``4 b W_MAX^2`` is the vehicle's maximum collective thrust, so the thrust of a rotor is
``T_max / 4 * s_i^2``: exactly ArduPilot's model of a motor with ``MOT_THST_EXPO = 1``,
``MOT_SPIN_MIN`` and ``MOT_SPIN_MAX`` at ``SPIN_MIN`` and ``SPIN_MAX``.  ArduPilot's thrust
(``GUID_OPTIONS`` bit 3: "thrust is thrust") of ``t`` then gives ``t * T_max`` on the vehicle.

Geometry: ArduPilot's QUAD frames (``AP_MotorsMatrix``), motor ``n`` on servo channel ``n``,
each at an angle measured clockwise from the nose seen from above, spinning counter-clockwise
(CCW, ArduPilot's yaw factor +1) or clockwise (CW, -1)::

    frame  motor 1        motor 2         motor 3         motor 4
    +      90 deg CCW     -90 deg CCW     0 deg CW        180 deg CW
    x      45 deg CCW     -135 deg CCW    -45 deg CW      135 deg CW

Rotor ``i`` at ``(x_i, y_i)`` in the body FLU frame (``l`` from the centre) gives the FMU's
inputs

.. code-block:: text

    U1 = sum T_i                                   collective thrust [N]
    U2 = sum y_i T_i / l                           roll  (FMU: phi_ddot  = l/Ix U2) [N]
    U3 = -sum x_i T_i / l                          pitch (FMU: theta_ddot = l/Iy U3) [N]
    U4 = -sum spin_i Q_i                           yaw torque [N m] (a CCW rotor's drag turns
                                                   the body clockwise: -z in FLU)
    Omega_r = sum_CW w_i - sum_CCW w_i             rotor speed residual [rad/s]

averaged over the frame (``w^2`` of a linear ramp between the frame's two speeds).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Literal

__all__ = ["FRAMES", "Airframe", "MotorModel", "MotorOutput"]

#: ArduPilot's QUAD frames: per motor (channel 1 first) the angle clockwise from the nose
#: [deg] and the spin (+1 CCW, -1 CW seen from above).
FRAMES: dict[str, tuple[tuple[float, int], ...]] = {
    "+": ((90.0, +1), (-90.0, +1), (0.0, -1), (180.0, -1)),
    "x": ((45.0, +1), (-135.0, +1), (-45.0, -1), (135.0, -1)),
}


@dataclass(frozen=True)
class Airframe:
    """The rotors of one quadrotor and its ESCs.

    Parameters
    ----------
    frame : {"x", "+"}
        ArduPilot's QUAD frame type (FRAME_TYPE 1 or 0).
    arm_length_m : float
        Rotor distance from the centre ``l`` [m] (the FMU's ``arm_length``).
    max_thrust_n : float
        Collective thrust with every rotor at full speed [N] (the paper's ``U1`` bound).
    thrust_coefficient : float
        ``b`` of ``T = b w^2`` [N s^2].
    yaw_torque_max_nm : float
        ``|U4|`` with two rotors of one spin at full speed and the other two stopped [N m];
        it fixes the drag coefficient ``d = yaw_torque_max_nm / (2 W_MAX^2)``.
    rotor_time_constant_s : float
        ``tau`` of the first-order rotor lag [s].
    pwm_min_us, pwm_max_us : float
        PWM of a stopped and of a full ESC command (MOT_PWM_MIN / MOT_PWM_MAX) [us].
    spin_min, spin_max : float
        ESC command below which a rotor makes no thrust, and above which no more
        (MOT_SPIN_MIN / MOT_SPIN_MAX).
    """

    frame: Literal["x", "+"] = "x"
    arm_length_m: float = 0.23
    max_thrust_n: float = 11.23
    thrust_coefficient: float = 3.13e-5
    yaw_torque_max_nm: float = 0.16
    rotor_time_constant_s: float = 0.03
    pwm_min_us: float = 1000.0
    pwm_max_us: float = 2000.0
    spin_min: float = 0.15
    spin_max: float = 0.95

    def __post_init__(self) -> None:
        if self.frame not in FRAMES:
            raise ValueError(f"frame must be one of {sorted(FRAMES)}, got {self.frame!r}")
        for name in ("arm_length_m", "max_thrust_n", "thrust_coefficient", "yaw_torque_max_nm",
                     "rotor_time_constant_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"airframe {name} must be finite and > 0, got {value}")
        if not self.pwm_min_us < self.pwm_max_us:
            raise ValueError("airframe pwm_min_us must be below pwm_max_us")
        if not 0.0 <= self.spin_min < self.spin_max <= 1.0:
            raise ValueError("airframe needs 0 <= spin_min < spin_max <= 1")

    @property
    def rotor_speed_max_rad_s(self) -> float:
        """``W_MAX``: ``4 b W_MAX^2 = max_thrust_n``."""
        return math.sqrt(self.max_thrust_n / (4.0 * self.thrust_coefficient))

    @property
    def drag_coefficient(self) -> float:
        """``d`` of ``Q = d w^2`` [N m s^2]."""
        return self.yaw_torque_max_nm / (2.0 * self.rotor_speed_max_rad_s**2)

    def rotor_positions_flu(self) -> list[tuple[float, float, int]]:
        """``(x_i, y_i, spin_i)`` of each rotor in the body FLU frame, motor 1 first."""
        out = []
        for angle_deg, spin in FRAMES[self.frame]:
            a = math.radians(angle_deg)
            # clockwise from the nose: FRD y = l sin a, so FLU y = -l sin a
            out.append((self.arm_length_m * math.cos(a), -self.arm_length_m * math.sin(a), spin))
        return out

    def pwm_for_thrust(self, rotor_thrust_n: float) -> float:
        """The PWM [us] at which a rotor settles at ``rotor_thrust_n`` [N] (the inverse of the
        motor model, within ``0 .. max_thrust_n / 4``)."""
        share = rotor_thrust_n / (self.max_thrust_n / 4.0)
        if not 0.0 <= share <= 1.0:
            raise ValueError(f"a rotor makes 0..{self.max_thrust_n / 4.0:g} N, "
                             f"not {rotor_thrust_n:g} N")
        command = self.spin_min + (self.spin_max - self.spin_min) * math.sqrt(share)
        return self.pwm_min_us + (self.pwm_max_us - self.pwm_min_us) * command


@dataclass(frozen=True)
class MotorOutput:
    """The FMU inputs of one frame (means over the frame).

    Attributes
    ----------
    thrust_n : float
        ``U1`` [N].
    u2_n, u3_n : float
        ``U2``, ``U3``: roll and pitch torques divided by the arm length [N].
    u4_nm : float
        ``U4``: yaw torque [N m].
    omega_r_rad_s : float
        ``Omega_r`` [rad/s].
    """

    thrust_n: float
    u2_n: float
    u3_n: float
    u4_nm: float
    omega_r_rad_s: float

    def as_tuple(self) -> tuple[float, float, float, float, float]:
        """``(U1, U2, U3, U4, Omega_r)``, the order of the FMU's first five inputs."""
        return (self.thrust_n, self.u2_n, self.u3_n, self.u4_nm, self.omega_r_rad_s)


class MotorModel:
    """Four rotors of an :class:`Airframe` driven by PWM (see the module doc).

    Parameters
    ----------
    airframe : Airframe
    """

    def __init__(self, airframe: Airframe) -> None:
        self.airframe = airframe
        self._geometry = airframe.rotor_positions_flu()
        self._w_max = airframe.rotor_speed_max_rad_s
        self._b = airframe.thrust_coefficient
        self._d = airframe.drag_coefficient
        self._tau = airframe.rotor_time_constant_s
        self._pwm0 = airframe.pwm_min_us
        self._pwm_span = airframe.pwm_max_us - airframe.pwm_min_us
        self._c0 = airframe.spin_min
        self._c_span = airframe.spin_max - airframe.spin_min
        self._l = airframe.arm_length_m
        #: Rotor speeds [rad/s], motor 1 first (at the end of the last frame).
        self.speeds_rad_s = [0.0, 0.0, 0.0, 0.0]

    def reset(self) -> None:
        """Every rotor stopped."""
        self.speeds_rad_s = [0.0, 0.0, 0.0, 0.0]

    def commanded_speed(self, pwm_us: float) -> float:
        """The rotor speed [rad/s] a PWM value asks for (after dead band and saturation)."""
        c = (pwm_us - self._pwm0) / self._pwm_span
        s = (c - self._c0) / self._c_span
        return self._w_max * (0.0 if s < 0.0 else 1.0 if s > 1.0 else s)

    def step(self, pwm_us: Sequence[float], dt_s: float) -> MotorOutput:
        """Advance the rotors by ``dt_s`` under ``pwm_us`` (motor 1 first; 4 values used).

        Returns
        -------
        MotorOutput
            The frame's mean FMU inputs.
        """
        decay = math.exp(-dt_s / self._tau)
        u1 = roll = pitch = yaw = omega_r = 0.0
        speeds = self.speeds_rad_s
        for i, (x, y, spin) in enumerate(self._geometry):
            target = self.commanded_speed(pwm_us[i])
            w0 = speeds[i]
            w1 = target + (w0 - target) * decay
            speeds[i] = w1
            w_squared = (w0 * w0 + w0 * w1 + w1 * w1) / 3.0  # mean of w^2 over a linear ramp
            thrust = self._b * w_squared
            u1 += thrust
            roll += y * thrust
            pitch -= x * thrust
            yaw -= spin * self._d * w_squared
            omega_r -= spin * 0.5 * (w0 + w1)
        return MotorOutput(u1, roll / self._l, pitch / self._l, yaw, omega_r)

    @property
    def thrust_n(self) -> float:
        """Collective thrust at the rotors' present speeds [N]."""
        return self._b * sum(w * w for w in self.speeds_rad_s)
