"""Shared helpers for the controller tests: repo root on sys.path, scenario mappings, flights."""

from __future__ import annotations

import copy
import sys
import tomllib
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

_REPO_ROOT = Path(__file__).resolve().parents[2]
if str(_REPO_ROOT) not in sys.path:  # allow running without an installed package
    sys.path.insert(0, str(_REPO_ROOT))

from controller.tunings import get_tuning  # noqa: E402
from sil.experiment.scenario import Scenario  # noqa: E402

SCENARIO_DIR = _REPO_ROOT / "sil" / "experiment" / "scenarios"


def case_mapping(name: str) -> dict[str, Any]:
    """A fresh (deep-copied, mutable) mapping of ``sil/experiment/scenarios/<name>.toml``."""
    with open(SCENARIO_DIR / f"{name}.toml", "rb") as fh:
        return copy.deepcopy(tomllib.load(fh))


@pytest.fixture
def case1_mapping() -> dict[str, Any]:
    """Case 1 as a mutable mapping."""
    return case_mapping("case1")


@pytest.fixture
def case2_mapping() -> dict[str, Any]:
    """Case 2 as a mutable mapping."""
    return case_mapping("case2")


@pytest.fixture(scope="session")
def flights() -> Callable[..., Any]:
    """Memoised ``fly_in_process(case, tuning, n, controller, solver, duration)``.

    Closed-loop runs are the expensive part of this suite; tests that look at the same run share
    it through this cache.
    """
    from sil.simulation.closed_loop import fly_in_process

    cache: dict[tuple[Any, ...], Any] = {}

    def fly(
        case: str,
        controller: str,
        solver: str = "osqp",
        n_uavs: int = 3,
        duration_s: float | None = None,
        tuning: str = "default",
    ) -> Any:
        key = (case, controller, solver, n_uavs, duration_s, tuning)
        if key not in cache:
            scenario = Scenario.from_mapping(case_mapping(case))
            cache[key] = fly_in_process(
                scenario,
                get_tuning(tuning),
                n_uavs=n_uavs,
                controller=controller,
                solver=solver,
                duration_s=duration_s,
            )
        return cache[key]

    return fly
