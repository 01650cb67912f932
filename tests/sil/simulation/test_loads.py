"""The disturbance inputs of a plant FMU (sil.simulation.loads): one rule for both physics."""

from __future__ import annotations

import numpy as np
import pytest

from sil.simulation.ground import Ground
from sil.simulation.loads import ExternalLoads

GROUND = Ground(g=9.81)
PUSH = np.array([0.0, 0.0, 0.0, 0.5, 0.0, -0.2])  # a disturbance on x and z


def _state(z: float, vx: float = 0.0) -> np.ndarray:
    state = np.zeros(12)
    state[2], state[3] = z, vx
    return state


class Clock:
    """A disturbance whose clock starts at its first call (as a SITL vehicle's take-off)."""

    def __init__(self) -> None:
        self.calls = 0

    def __call__(self) -> np.ndarray:
        self.calls += 1
        return PUSH.copy()


@pytest.mark.parametrize("on_ground", [True, False])
def test_in_the_air_the_disturbance_alone(on_ground: bool) -> None:
    loads = ExternalLoads(GROUND, disturbed_on_ground=on_ground)
    inputs, touching = loads.inputs(_state(3.0), PUSH)
    assert inputs is PUSH and not touching
    clock = Clock()
    np.testing.assert_array_equal(loads.inputs(_state(3.0).tolist(), clock)[0], PUSH)
    assert clock.calls == 1


def test_a_world_adds_the_contact_to_the_disturbance() -> None:
    resting, sliding = _state(0.0), _state(0.0, vx=0.3)
    for state in (resting, sliding):
        inputs, on_ground = ExternalLoads(GROUND).inputs(state, PUSH)
        assert on_ground
        np.testing.assert_array_equal(inputs, PUSH + GROUND.contact(state))
    assert ExternalLoads(GROUND).inputs(sliding, PUSH)[0][3] < PUSH[3]  # friction


def test_sitl_physics_holds_the_disturbance_back_while_the_ground_pushes() -> None:
    loads, clock = ExternalLoads(GROUND, disturbed_on_ground=False), Clock()
    inputs, on_ground = loads.inputs(_state(0.0).tolist(), clock)
    assert on_ground and clock.calls == 0  # not airborne: its disturbances have not started
    np.testing.assert_array_equal(inputs, GROUND.contact(_state(0.0)))
    # Within the spring's reach but climbing away: the ground no longer pushes.
    leaving = _state(0.5 * GROUND.rest_depth_m)
    leaving[5] = 1.0
    inputs, on_ground = loads.inputs(leaving, clock)
    assert not on_ground and clock.calls == 1
    np.testing.assert_array_equal(inputs, PUSH)


def test_touching_is_within_the_springs_rest_depth() -> None:
    loads = ExternalLoads(GROUND)
    depth = GROUND.rest_depth_m
    states = np.array([_state(0.0), _state(depth), _state(0.999 * depth), _state(2.0)])
    np.testing.assert_array_equal(loads.touching(states), [True, False, True, False])
    inputs, on_ground = loads.inputs(_state(depth), PUSH)  # at the rest depth: no contact
    assert inputs is PUSH and not on_ground
