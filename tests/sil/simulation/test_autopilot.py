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
