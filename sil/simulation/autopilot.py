"""What our MAVLink vehicles do like ArduCopter, between a SET_ATTITUDE_TARGET and the motors.

``sil world --mavlink`` flies each UAV as an ArduCopter-like vehicle, so that ``sil fly`` meets
the same rules on our vehicles as on a real ArduCopter SITL (ArduCopter's
``GCS_MAVLink_Copter.cpp`` and ``mode_guided.cpp``, and the land detector):

- **Thrust.** With ``GUID_OPTIONS`` bit 3 (8) the thrust field is thrust: clamped to [-1, 1] (a
  negative value stops the motors), scaled so that ``MOT_THST_HOVER`` holds the vehicle's weight;
  with ``ATC_ANGLE_BOOST`` (1, the default) it is divided by ``cos(roll) cos(pitch)`` (at most
  by 2), so that the field is the *vertical* thrust.  Without bit 3 (the default) the field is a
  climb rate: clamped to [0, 1], 0.5 holds the altitude, above it ``(t - 0.5) 2 WPNAV_SPEED_UP``,
  below it ``(0.5 - t) 2 WPNAV_SPEED_DN`` downwards, tracked by a vertical speed loop of gain
  ``PSC_VELZ_P`` (and an integral, relaxed while landed).
- **No command** (none since arming, or none for ``GUID_TIMEOUT``, the world's command
  timeout): level at the last commanded heading, climb rate 0, whatever ``GUID_OPTIONS`` says,
  as ArduCopter's guided angle control (``mode_guided.cpp``: ``angle_control_start`` and the
  timeout of ``angle_control_run``, which also leaves thrust mode for the climb-rate
  controller).  The vehicle holds its altitude in the air and stays on the ground on it.
- **LAND mode** (9): level, descending at ``LAND_SPEED``; once the land detector has declared
  the landing, the vehicle disarms itself.
- **The land detector**: landed after a second on the ground (within 5 cm of it, nearly still)
  with a thrust that no longer lifts (below 60 % of the weight); a disarm is refused until then
  unless forced (21196).
- **Disarmed**: the motors stop; the ground (:mod:`sil.simulation.ground`) holds the vehicle.

The mode numbers are ArduCopter's (:mod:`interfaces.ardupilot`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from interfaces.ardupilot import LAND
from interfaces.types import AttitudeTarget

__all__ = ["ArduCopterRules", "Landing", "ardupilot_parameters"]

_THRUST_IS_THRUST = 8  # GUID_OPTIONS bit 3
_CLIMB_INTEGRAL_GAIN = 2.0  # 1/s^2: its integral (it winds the thrust down on the ground)
_MAX_BOOST = 2.0
_LAND_TRIGGER_S = 1.0
_LOW_THRUST = 0.6  # of the weight
_ON_GROUND_M = 0.05


def ardupilot_parameters(hover_throttle: float) -> dict[str, float]:
    """Our vehicles' parameters, with ArduCopter's names and defaults (its hover throttle is the
    vehicle's ``m g / U1_max``)."""
    return {
        "GUID_OPTIONS": 0.0, "GUID_TIMEOUT": 3.0, "MOT_THST_HOVER": hover_throttle,
        "WPNAV_SPEED_UP": 250.0, "WPNAV_SPEED_DN": 150.0, "ATC_ANGLE_BOOST": 1.0,
        "LAND_SPEED": 50.0, "ARMING_CHECK": 1.0, "DISARM_DELAY": 10.0, "PSC_VELZ_P": 5.0,
    }


@dataclass(frozen=True)
class Landing:
    """What the land detector said at the end of a period.

    Attributes
    ----------
    landed : bool
        The vehicle has just been declared landed (it was not at the start of the period).
    disarms : bool
        And it disarms itself: it was armed and in LAND mode.
    """

    landed: bool = False
    disarms: bool = False


@dataclass
class ArduCopterRules:
    """One vehicle's thrust semantics, LAND mode and land detector.

    Parameters
    ----------
    mass_kg, g : float
        The vehicle (the world's nominal model).
    max_thrust_n : float
        ``U1`` at full throttle.
    """

    mass_kg: float
    g: float
    max_thrust_n: float
    landed: bool = True
    _low_on_ground_s: float = 0.0
    _climb_integral: float = 0.0  # the vertical speed loop's integral [m/s^2]
    _yaw_rad: float | None = None  # the last command's heading (ENU)

    @property
    def weight_n(self) -> float:
        return self.mass_kg * self.g

    def flown_target(self, command: AttitudeTarget | None, state: np.ndarray, mode: int,
                     params: dict[str, float], dt_s: float) -> AttitudeTarget:
        """The target the attitude loop flies for ``command`` (the decoded SET_ATTITUDE_TARGET,
        its thrust the field times ``max_thrust_n``; ``None``: no command to fly, none since
        arming or past the command timeout) in ``mode``, over the next ``dt_s``."""
        if command is not None:
            self._yaw_rad = command.yaw_rad
        if mode == LAND or command is None:
            # Level at the heading last commanded (or the vehicle's own, never commanded):
            # descending at LAND_SPEED, or holding the altitude (a climb rate of 0).
            yaw = float(state[8]) if self._yaw_rad is None else self._yaw_rad
            level = AttitudeTarget.level(0.0, self.max_thrust_n, yaw)
            climb = -params.get("LAND_SPEED", 50.0) / 100.0 if mode == LAND else 0.0
            return replace(level, thrust_n=self._climb_thrust(
                climb, state, level, dt_s, params.get("PSC_VELZ_P", 5.0)))
        field = command.thrust_n / self.max_thrust_n
        if int(params.get("GUID_OPTIONS", 0.0)) & _THRUST_IS_THRUST:
            self._climb_integral = 0.0
            field = min(1.0, max(-1.0, field))
            hover = params.get("MOT_THST_HOVER", self.weight_n / self.max_thrust_n)
            thrust = max(0.0, field) / max(hover, 1e-6) * self.weight_n
            if params.get("ATC_ANGLE_BOOST", 1.0) >= 0.5:
                tilt = math.cos(command.roll_rad) * math.cos(command.pitch_rad)
                thrust /= max(tilt, 1.0 / _MAX_BOOST)
            return replace(command, thrust_n=min(thrust, self.max_thrust_n))
        field = min(1.0, max(0.0, field))
        if field >= 0.5:
            climb = (field - 0.5) * 2.0 * params.get("WPNAV_SPEED_UP", 250.0) / 100.0
        else:
            climb = -(0.5 - field) * 2.0 * params.get("WPNAV_SPEED_DN", 150.0) / 100.0
        return replace(command, thrust_n=self._climb_thrust(
            climb, state, command, dt_s, params.get("PSC_VELZ_P", 5.0)))

    def _climb_thrust(self, climb_m_s: float, state: np.ndarray, target: AttitudeTarget,
                      dt_s: float, gain_per_s: float) -> float:
        """The thrust of a vertical speed loop (proportional, gain ``PSC_VELZ_P``, and
        integral) towards ``climb_m_s`` at ``target``'s tilt."""
        if self.landed and climb_m_s <= 0.0:
            # ArduCopter on the ground asked to descend: motors at ground idle, the loop
            # relaxed (no integral wound up against the ground).
            self._climb_integral = 0.0
            return 0.0
        error = climb_m_s - float(state[5])
        self._climb_integral = min(self.g, max(-self.g, self._climb_integral
                                               + _CLIMB_INTEGRAL_GAIN * error * dt_s))
        accel = self.g + max(gain_per_s, 0.0) * error + self._climb_integral
        tilt = max(math.cos(target.roll_rad) * math.cos(target.pitch_rad), 1.0 / _MAX_BOOST)
        return min(self.max_thrust_n, max(0.0, self.mass_kg * accel / tilt))

    def detect_landing(self, state: np.ndarray, thrust_n: float, dt_s: float) -> bool:
        """Update the land detector with one period; whether the vehicle is landed."""
        on_ground = float(state[2]) <= _ON_GROUND_M and float(np.linalg.norm(state[3:6])) < 0.3
        if on_ground and thrust_n < _LOW_THRUST * self.weight_n:
            self._low_on_ground_s += dt_s
        else:
            self._low_on_ground_s = 0.0
        if self._low_on_ground_s >= _LAND_TRIGGER_S:
            self.landed = True
        elif not on_ground or thrust_n > self.weight_n:
            self.landed = False
        return self.landed

    def end_period(self, state: np.ndarray, thrust_n: float, dt_s: float, mode: int,
                   armed: bool) -> Landing:
        """The land detector over one period (:meth:`detect_landing`) and what ArduCopter does
        when it fires: in LAND mode, an armed vehicle disarms itself.

        Parameters
        ----------
        state : ndarray of shape (12,)
            The vehicle's state at the end of the period.
        thrust_n : float
            Its thrust over the period [N] (0 with its motors stopped).
        dt_s : float
            The period [s].
        mode : int
            Its flight mode (:mod:`interfaces.ardupilot`).
        armed : bool
            Whether its motors run.
        """
        was = self.landed
        if not self.detect_landing(state, thrust_n, dt_s) or was:
            return Landing()
        return Landing(landed=True, disarms=armed and mode == LAND)
