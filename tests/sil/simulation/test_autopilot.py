"""ArduCopter's rules at the end of a period (sil.simulation.autopilot): the land detector and
the disarm of LAND mode; the mode numbers are ArduCopter's (interfaces.ardupilot)."""

from __future__ import annotations

import numpy as np
import pytest

from interfaces import ardupilot
from sil.simulation.autopilot import ArduCopterRules, Landing

MASS_KG, G, MAX_THRUST_N = 1.0, 9.81, 20.0
PERIOD_S = 0.05


def test_the_mode_numbers_are_arducopters() -> None:
    assert (ardupilot.STABILIZE, ardupilot.GUIDED, ardupilot.LAND, ardupilot.GUIDED_NOGPS) == (
        0, 4, 9, 20)
    assert ardupilot.GUIDED_MODES == (4, 20)


def _land(mode: int, armed: bool) -> list[tuple[int, Landing]]:
    """A vehicle still on the ground at idle, one period after another, for 2 s: what each
    period's end said (tick, landing) when it said something."""
    rules = ArduCopterRules(MASS_KG, G, MAX_THRUST_N, landed=False)
    on_ground = np.zeros(12)
    said = []
    for k in range(round(2.0 / PERIOD_S)):
        landing = rules.end_period(on_ground, 0.0, PERIOD_S, mode, armed)
        if landing != Landing():
            said.append((k, landing))
    return said


@pytest.mark.parametrize(("mode", "armed", "disarms"), [
    (ardupilot.LAND, True, True),
    (ardupilot.LAND, False, False),  # already disarmed: nothing more to do
    (ardupilot.GUIDED_NOGPS, True, False),  # landed, still armed: the pilot disarms
])
def test_landed_after_a_second_on_the_ground_and_in_land_mode_disarmed(
        mode: int, armed: bool, disarms: bool) -> None:
    said = _land(mode, armed)
    assert said == [(round(1.0 / PERIOD_S) - 1, Landing(landed=True, disarms=disarms))]


def test_a_vehicle_in_the_air_is_not_landed() -> None:
    rules = ArduCopterRules(MASS_KG, G, MAX_THRUST_N, landed=False)
    flying = np.zeros(12)
    flying[2] = 3.0
    for _ in range(40):
        assert rules.end_period(flying, 0.0, PERIOD_S, ardupilot.LAND, True) == Landing()
    assert not rules.landed


@pytest.mark.parametrize("guid_options", [0.0, 8.0])
def test_no_command_holds_the_altitude_in_either_thrust_semantics(guid_options: float) -> None:
    """Issue 22, 7: with no command to fly (none since arming, or past GUID_TIMEOUT) the vehicle
    flies level at its last heading with a climb rate of 0, as ArduCopter's guided angle
    control, whether the thrust field was a climb rate or a thrust (GUID_OPTIONS 8)."""
    from interfaces.types import AttitudeTarget
    from sil.simulation.autopilot import ardupilot_parameters

    weight = MASS_KG * G
    params = dict(ardupilot_parameters(weight / MAX_THRUST_N), GUID_OPTIONS=guid_options)
    in_air = np.zeros(12)
    in_air[2] = 5.0
    rules = ArduCopterRules(MASS_KG, G, MAX_THRUST_N, landed=False)
    held = rules.flown_target(None, in_air, ardupilot.GUIDED_NOGPS, params, PERIOD_S)
    assert held.thrust_n == pytest.approx(weight, rel=1e-6)  # still: it stays still
    commanded = AttitudeTarget(0.1, -0.1, 1.2, 0.0, 0.0, 0.0, 0.7 * MAX_THRUST_N, MAX_THRUST_N)
    rules.flown_target(commanded, in_air, ardupilot.GUIDED_NOGPS, params, PERIOD_S)
    held = rules.flown_target(None, in_air, ardupilot.GUIDED_NOGPS, params, PERIOD_S)
    assert (held.roll_rad, held.pitch_rad, held.yaw_rad) == (0.0, 0.0, 1.2)  # its heading
    climbing = in_air.copy()
    climbing[5] = 1.0  # going up at 1 m/s: it brakes
    assert rules.flown_target(None, climbing, ardupilot.GUIDED_NOGPS, params,
                              PERIOD_S).thrust_n < weight
    # On the ground, never commanded since arming: the motors stay at idle (no take-off).
    grounded = ArduCopterRules(MASS_KG, G, MAX_THRUST_N)
    assert grounded.flown_target(None, np.zeros(12), ardupilot.GUIDED_NOGPS, params,
                                 PERIOD_S).thrust_n == 0.0
