"""Loading scenario files: the packaged cases (``--case 1``, ``--case 2``) or a user's TOML."""

from __future__ import annotations

import tomllib
from pathlib import Path

from sil.experiment.scenario import Scenario, ScenarioError

__all__ = ["SCENARIO_DIR", "available_cases", "load_case", "load_scenario_file"]

SCENARIO_DIR = Path(__file__).parent / "scenarios"


def load_scenario_file(path: str | Path) -> Scenario:
    """Read and validate a scenario TOML file.

    Raises
    ------
    ScenarioError
        When the file cannot be read or parsed, or its content is invalid (naming the key).
    """
    path = Path(path)
    try:
        with path.open("rb") as handle:
            data = tomllib.load(handle)
    except OSError as exc:
        raise ScenarioError(f"cannot read scenario {path}: {exc.strerror or exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"scenario {path} is not valid TOML: {exc}") from None
    except UnicodeDecodeError:
        raise ScenarioError(f"scenario {path} is not UTF-8 text") from None
    except RecursionError:
        raise ScenarioError(f"scenario {path} is nested too deeply to be a scenario") from None
    try:
        return Scenario.from_mapping(data)
    except ScenarioError as exc:
        raise ScenarioError(f"scenario {path}: {exc}") from None


def available_cases() -> list[str]:
    """The packaged cases: the paper's ``1`` and ``2``, and ``2-one-uav`` (Case 2 with its
    impulses on UAV 1 only)."""
    return sorted(p.stem.removeprefix("case") for p in SCENARIO_DIR.glob("case*.toml"))


def load_case(case: int | str) -> Scenario:
    """A packaged case (:func:`available_cases`): the paper's Case 1 or Case 2, or a variant."""
    path = SCENARIO_DIR / f"case{case}.toml"
    if not path.is_file():
        available = ", ".join(str(c) for c in available_cases())
        raise ScenarioError(f"no case {case}: available cases are {available}")
    return load_scenario_file(path)
