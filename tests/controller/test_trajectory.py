"""The reference trajectories of eq. (35) (Case 1) and eq. (36) (Case 2) from the case files."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from controller.trajectory import PiecewiseLinear
from sil.experiment.scenario import Scenario

# (t, position, velocity) of the leader, by hand from eq. (35):
# x = 3 (t <= 10), 3 + (t - 10);  y = 1.732 + t (t <= 10), 11.732;  z = 0.1 + t (t <= 10), 10.1.
EQ35 = [
    (0.0, (3.0, 1.732, 0.1), (0.0, 1.0, 1.0)),
    (5.0, (3.0, 6.732, 5.1), (0.0, 1.0, 1.0)),
    (10.0, (3.0, 11.732, 10.1), (0.0, 1.0, 1.0)),  # "t <= 10 s": still the first branch
    (15.0, (8.0, 11.732, 10.1), (1.0, 0.0, 0.0)),
]
# Eq. (36): x = 13 on (20, 25], 13 + (t - 25) on (25, 35], 33 + (t - 55) for t > 55;
# y = 11.732 - (t - 20) on (20, 25], 6.732 on (25, 35] and for t > 55;  z = 0.2 t.
EQ36 = [
    (22.0, (13.0, 9.732, 4.4), (0.0, -1.0, 0.2)),
    (30.0, (18.0, 6.732, 6.0), (1.0, 0.0, 0.2)),
    (57.0, (35.0, 6.732, 11.4), (1.0, 0.0, 0.2)),
]


@pytest.mark.parametrize(("t", "position", "velocity"), EQ35)
def test_eq35(case1_mapping: dict[str, Any], t: float, position: tuple, velocity: tuple) -> None:
    trajectory = Scenario.from_mapping(case1_mapping).trajectory
    sample = trajectory.sample(t)
    np.testing.assert_allclose(sample.position_m, position, atol=1e-12)
    np.testing.assert_allclose(sample.velocity_m_s, velocity, atol=1e-12)


@pytest.mark.parametrize(("t", "position", "velocity"), EQ36)
def test_eq36(case2_mapping: dict[str, Any], t: float, position: tuple, velocity: tuple) -> None:
    trajectory = Scenario.from_mapping(case2_mapping).trajectory
    sample = trajectory.sample(t)
    np.testing.assert_allclose(sample.position_m, position, atol=1e-12)
    np.testing.assert_allclose(sample.velocity_m_s, velocity, atol=1e-12)


def test_followers_are_offset_by_the_formation(case1_mapping: dict[str, Any]) -> None:
    scenario = Scenario.from_mapping(case1_mapping)
    graph = scenario.formation(3)
    for i in range(3):
        offset = graph.reference_offset(i)
        sample = scenario.trajectory.sample(5.0, offset)
        np.testing.assert_allclose(sample.position_m, np.array([3.0, 6.732, 5.1]) + offset)
    np.testing.assert_allclose(graph.reference_offset(1), [-3.0, np.sqrt(3.0), 0.0], atol=1e-12)


def test_trajectory_is_continuous_in_both_cases(
    case1_mapping: dict[str, Any], case2_mapping: dict[str, Any]
) -> None:
    for mapping in (case1_mapping, case2_mapping):
        trajectory = Scenario.from_mapping(mapping).trajectory
        for axis in (trajectory.x, trajectory.y, trajectory.z):
            for start, *_ in axis.segments[1:]:
                assert axis.value(start - 1e-9) == pytest.approx(axis.value(start + 1e-9), abs=1e-6)


def test_piecewise_linear_rejects_bad_segments() -> None:
    with pytest.raises(ValueError, match="t = 0"):
        PiecewiseLinear.from_rows([[1.0, 0.0, 0.0]])
    with pytest.raises(ValueError, match="increase"):
        PiecewiseLinear.from_rows([[0.0, 0.0, 0.0], [5.0, 1.0, 0.0], [5.0, 2.0, 0.0]])
    with pytest.raises(ValueError, match="segment"):
        PiecewiseLinear.from_rows([[0.0, 0.0]])
