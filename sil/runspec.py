"""What every process of a run must agree on, passed from the world to whoever joins."""

from __future__ import annotations

import json
import tomllib
from dataclasses import asdict, dataclass

from controller.scenario import Scenario
from controller.tunings import Tuning, get_tuning

__all__ = ["RunSpec"]


@dataclass(frozen=True)
class RunSpec:
    """The configuration of one run.

    Attributes
    ----------
    run_id : str
        Namespaces the key expressions, ``sil/<run_id>/...``.
    scenario_toml : str
        The scenario file's text (controllers elsewhere build the same scenario from it).
    scenario_source : str
        Where it came from (``case2`` or a path), for people.
    n_uavs : int
    controller : str
        ``impc``, ``rmpc`` or ``smc``.
    tuning : str
        ``default`` or ``paper``.
    solver : str
        ``osqp`` or ``hildreth``.
    duration_s : float or None
        Override of the scenario's duration.
    realtime_factor : float or None
        ``None`` for lockstep.
    """

    run_id: str
    scenario_toml: str
    scenario_source: str
    n_uavs: int
    controller: str
    tuning: str
    solver: str
    duration_s: float | None = None
    realtime_factor: float | None = None

    def scenario(self) -> Scenario:
        """The scenario, parsed and validated."""
        return Scenario.from_mapping(tomllib.loads(self.scenario_toml))

    def tuning_object(self) -> Tuning:
        """The tuning."""
        return get_tuning(self.tuning)

    def to_json(self) -> str:
        """Serialised form (sorted keys: the same spec gives the same bytes)."""
        return json.dumps(asdict(self), sort_keys=True)

    @classmethod
    def from_json(cls, text: str | bytes) -> RunSpec:
        """Parse :meth:`to_json` output."""
        return cls(**json.loads(text))
