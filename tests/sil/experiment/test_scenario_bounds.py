"""A scenario file is untrusted input (issue 22, findings 5 and 8): its size, its counts and
every number in it are bounded, and each refusal is one line naming the key.

Real files: the scenario files are written to the test's directory; the FIFO is a real one.
"""

from __future__ import annotations

import copy
import os
import time
import tomllib
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from sil_processes import outcome_on_a_fifo

from sil.experiment import scenario as scenario_module
from sil.experiment.scenario import Scenario, ScenarioError
from sil.experiment.scenario_files import SCENARIO_DIR, load_scenario_file

CASE2 = SCENARIO_DIR / "case2.toml"


@pytest.fixture(scope="module")
def case2() -> dict[str, Any]:
    return tomllib.loads(CASE2.read_text())


def waypoints(n: int) -> str:
    """Case 2 with an x axis of ``n`` segments."""
    rows = ", ".join(f"[{k}.0, 0.0, 0.0]" for k in range(n))
    text = CASE2.read_text()
    start = text.index("x = [[")
    end = text.index("\ny = [[")
    return text[:start] + f"x = [{rows}]" + text[end:]


def refused(action: Callable[[], Any]) -> tuple[str, float]:
    """The one-line message of the ScenarioError ``action`` raised, and how long it took."""
    started = time.perf_counter()
    with pytest.raises(ScenarioError) as info:
        action()
    message = str(info.value)
    assert "\n" not in message, message
    return message, time.perf_counter() - started


def test_a_huge_scenario_is_refused_before_it_is_parsed(tmp_path: Path, case2: dict[str, Any]
                                                        ) -> None:
    """A scenario of 10^6 waypoints (17 MB) was parsed for 20 s and 400 MB before anything
    refused it; its size is now checked first, and the counts of what it lists are bounded
    too (what fits in the size bound but is no scenario); a FIFO is not waited on."""
    path = tmp_path / "million.toml"
    path.write_text(waypoints(10**6))
    message, elapsed = refused(lambda: load_scenario_file(path))
    assert message == (f"scenario {path} is larger than {scenario_module.MAX_FILE_BYTES} "
                       "bytes: not a scenario file")
    assert elapsed < 0.5, elapsed

    many = tmp_path / "many.toml"
    many.write_text(waypoints(scenario_module.MAX_SEGMENTS + 1))
    assert many.stat().st_size <= scenario_module.MAX_FILE_BYTES
    message, _ = refused(lambda: load_scenario_file(many))
    assert message == (f"scenario {many}: trajectory.x: at most "
                       f"{scenario_module.MAX_SEGMENTS} segments, got "
                       f"{scenario_module.MAX_SEGMENTS + 1}")
    assert load_scenario_file(CASE2).trajectory.x.segments  # the bound leaves real ones

    impulses = copy.deepcopy(case2)
    impulses["disturbance"]["impulse"] *= scenario_module.MAX_IMPULSES
    message, _ = refused(lambda: Scenario.from_mapping(impulses))
    assert message.startswith(f"disturbance.impulse: at most {scenario_module.MAX_IMPULSES}")
    starts = copy.deepcopy(case2)
    starts["initial"]["positions_m"] = [[0.0, 0.0, 0.0]] * 256
    message, _ = refused(lambda: Scenario.from_mapping(starts))
    assert message == "initial.positions_m: at most 255 rows (one per UAV), got 256"

    fifo = tmp_path / "fifo.toml"
    os.mkfifo(fifo)
    raised = outcome_on_a_fifo(load_scenario_file, fifo, "load_scenario_file")
    assert isinstance(raised, ScenarioError)
    assert str(raised) == f"cannot read scenario {fifo}: not a regular file (a FIFO)"


def _set(path: tuple[Any, ...], value: float) -> Callable[[dict[str, Any]], None]:
    def edit(data: dict[str, Any]) -> None:
        node = data
        for key in path[:-1]:
            node = node.setdefault(key, {}) if isinstance(key, str) else node[key]
        node[path[-1]] = value
    return edit


HUGE = 1e308
#: (what is set to 1e308, the key the one-line refusal names first).
BEYOND = [
    (("trajectory", "x", 1, 2), "trajectory.x[1] slope"),
    (("trajectory", "y", 0, 1), "trajectory.y[0] value"),
    (("trajectory", "x", 1, 0), "trajectory.x[1] start_s"),
    (("initial", "positions_m", 0, 0), "initial.positions_m[0]"),
    (("disturbance", "constant", 3), "disturbance.constant[3]"),
    (("disturbance", "impulse", 0, "acceleration_m_s2", 0),
     "disturbance.impulse[0].acceleration_m_s2[0]"),
    (("disturbance", "impulse", 0, "start_s"), "disturbance.impulse[0].start_s"),
    (("disturbance", "impulse", 2, "end_s"), "disturbance.impulse[2].end_s"),
    (("formation", "consensus_gain_n_per_m", 0), "formation.consensus_gain_n_per_m[0]"),
    (("limits", "velocity_max_m_s"), "limits.velocity_max_m_s"),
    (("limits", "yaw_max_rad"), "limits.yaw_max_rad"),
    (("limits", "yaw_rate_max_rad_s"), "limits.yaw_rate_max_rad_s"),
    (("limits", "thrust_max_n"), "limits.thrust_max_n"),
    (("limits", "yaw_input_max"), "limits.yaw_input_max"),
    (("plant", "mass_kg"), "plant.mass_kg"),
    (("plant", "izz"), "plant.izz"),
]


@pytest.mark.parametrize(("path", "key"), BEYOND, ids=[key for _, key in BEYOND])
def test_every_scenario_number_is_finite_and_physically_bounded(
        case2: dict[str, Any], path: tuple[Any, ...], key: str) -> None:
    """A trajectory slope of 1e308 m/s was accepted (finding 8), and so was every other number
    without an upper bound; each is now refused in one line naming it."""
    data = copy.deepcopy(case2)
    _set(path, HUGE)(data)
    message, _ = refused(lambda: Scenario.from_mapping(data))
    assert message.startswith(f"{key}: "), message
    assert "1e+308" in message and "<=" in message, message
