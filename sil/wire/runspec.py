"""What every process of a run must agree on, passed from the world to whoever joins."""

from __future__ import annotations

import datetime as _dt
import json
import math
import secrets
import tomllib
from dataclasses import asdict, dataclass, replace
from pathlib import Path
from typing import Any

from controller.tunings import Tuning, get_tuning
from sil.experiment.scenario import Scenario
from sil.experiment.scenario_files import SCENARIO_DIR, load_case, load_scenario_file

#: At most this many UAVs: each is a MAVLink system, and system ids are 1..255.
MAX_UAVS = 255
#: A scenario file larger than this is not one (a log or a peer that says so is refused).
MAX_SCENARIO_BYTES = 1 << 20
#: The largest ``uncertainty`` override, as JSON (every key of the table fits in 2 kB).
MAX_UNCERTAINTY_BYTES = 16_384
#: The longest flight, in simulated seconds: a day, some 50 times a quadrotor's endurance on a
#: battery (a soak test still fits).  A UAV's log grows about 15 kB per simulated second
#: (measured: 27.7 MB for 3 UAVs and 600 s of Case 1), 1.3 GB a day; the summary holds about
#: 40 kB per UAV-second in memory, which :func:`sil.processes.run_input.check_capacity` weighs
#: against the memory available for the formation size.
MAX_DURATION_S = 86400.0
#: The longest wait any option asks for: an hour (the defaults are 3 to 120 s); beyond it the
#: run is a hang by another name.
MAX_WAIT_S = 3600.0

__all__ = ["LIMITS", "MAX_DURATION_S", "MAX_UAVS", "MAX_WAIT_S", "Limit", "RunSpec"]


@dataclass(frozen=True)
class Limit:
    """The range of one number a run is given (``low`` 0: any positive number up to ``high``).

    Attributes
    ----------
    low, high : float
        The smallest and the largest accepted (0: positive, the bound itself refused).
    why : str
        What the range means, for the one-line error.
    """

    low: float
    high: float
    why: str

    def check(self, value: float) -> float:
        """``value``, if it is finite and in range.

        Raises
        ------
        ValueError
            Out of range (or NaN, infinite): the message says the range and why.
        """
        inside = value > 0.0 if self.low == 0.0 else value >= self.low
        if not (math.isfinite(value) and inside and value <= self.high):
            low = "0 <" if self.low == 0.0 else f"{self.low:g} <="
            raise ValueError(f"must be {low} value <= {self.high:g} ({self.why}), got {value:g}")
        return value


#: Every number of a run's command line that sizes a loop, an allocation or a wait, by option
#: name (a command's own where it differs): ``sil run``, ``sil world``, ``sil replay`` and
#: ``sil sitl`` take their bounds here
#: (:func:`sil.cli.common.bounded`), and :class:`RunSpec` checks its own against the same.
LIMITS: dict[str, Limit] = {
    "--duration": Limit(0.0, MAX_DURATION_S, "24 h of simulated flight"),
    "--realtime": Limit(0.01, 1000.0, "times faster than real time"),
    "--speed": Limit(0.01, 1000.0, "times faster than real time"),
    "--command-timeout": Limit(0.0, MAX_WAIT_S, "simulated seconds, at most an hour"),
    "--tick-timeout": Limit(0.0, MAX_WAIT_S, "wall seconds, at most an hour"),
    "--startup-timeout": Limit(0.0, MAX_WAIT_S, "wall seconds, at most an hour"),
    "--wait": Limit(0.0, MAX_WAIT_S, "wall seconds, at most an hour"),
    "--gcs-rate": Limit(0.01, 1000.0, "messages per second"),
    "sitl --duration": Limit(0.0, MAX_DURATION_S, "wall seconds, at most a day"),
}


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
        ``active-set``, ``osqp`` or ``hildreth`` (``interfaces.types.SOLVER_NAMES``).
    duration_s : float or None
        Override of the scenario's duration: up to :data:`MAX_DURATION_S`, or ``inf`` (until
        stopped: MAVLink vehicles flown from outside).
    realtime_factor : float or None
        ``None`` for lockstep, else in ``LIMITS["--realtime"]``.
    formation_shape, formation_size_m, topology : optional
        Overrides of the scenario's formation (``--formation``, ``--formation-size``,
        ``--topology``).
    uncertainty : dict or None
        Keys of the scenario's ``[uncertainty]`` table replaced (``--seed``, ``--mismatch``,
        ``--wind``, ``--noise``, ``--link-delay``, ``--link-loss``;
        :meth:`~sil.experiment.uncertainty.spec.UncertaintySpec.overridden`).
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
    formation_shape: str | None = None
    formation_size_m: float | None = None
    topology: str | None = None
    uncertainty: dict[str, Any] | None = None

    def __post_init__(self) -> None:
        # What arrives in a log or a grant is checked before anything is sized by it.
        if not (isinstance(self.n_uavs, int) and not isinstance(self.n_uavs, bool)
                and 1 <= self.n_uavs <= MAX_UAVS):
            raise ValueError(f"n_uavs must be an integer in 1..{MAX_UAVS}, got {self.n_uavs!r}")
        for name in ("run_id", "scenario_toml", "scenario_source", "controller", "tuning",
                     "solver"):
            if not isinstance(getattr(self, name), str):
                raise ValueError(f"{name} must be a string")
        if len(self.scenario_toml) > MAX_SCENARIO_BYTES:
            raise ValueError(f"the scenario is larger than {MAX_SCENARIO_BYTES} bytes")
        if self.uncertainty is not None:  # its keys and values are checked with the scenario
            if not isinstance(self.uncertainty, dict):
                raise ValueError("uncertainty must be a table of the [uncertainty] keys")
            if len(json.dumps(self.uncertainty)) > MAX_UNCERTAINTY_BYTES:
                raise ValueError(f"uncertainty is larger than {MAX_UNCERTAINTY_BYTES} bytes")
        for name in ("duration_s", "realtime_factor", "formation_size_m"):
            value = getattr(self, name)
            if value is not None and not (isinstance(value, int | float)
                                          and not isinstance(value, bool) and value > 0):
                raise ValueError(f"{name} must be a positive number, got {value!r}")
        # inf: until stopped (MAVLink vehicles flown from outside, on the wall clock)
        for name, option in (("duration_s", "--duration"), ("realtime_factor", "--realtime")):
            value = getattr(self, name)
            if value is not None and not (name == "duration_s" and value == math.inf):
                try:
                    LIMITS[option].check(value)
                except ValueError as exc:
                    raise ValueError(f"{name} {exc}") from None

    @classmethod
    def create(
        cls,
        *,
        n_uavs: int | None,
        controller: str,
        tuning: str,
        solver: str,
        case: int | str = 2,
        scenario_path: Path | None = None,
        run_id: str | None = None,
        **overrides: object,
    ) -> RunSpec:
        """A new run of the packaged ``case`` or of the scenario file ``scenario_path``.

        The scenario is read and validated here and the formation is checked for ``n_uavs``
        (``None``: as many UAVs as the scenario lists start points);
        ``overrides`` are the optional fields (``duration_s``, ``realtime_factor``,
        ``formation_shape``, ``formation_size_m``, ``topology``, ``uncertainty``).  Without
        ``run_id`` one is made of the scenario, the controller, the time and a random suffix.

        Raises
        ------
        sil.experiment.scenario.ScenarioError
            An unreadable or invalid scenario (the message names the key).
        ValueError
            A formation that cannot hold ``n_uavs``.
        """
        if scenario_path is not None:
            scenario = load_scenario_file(scenario_path)  # validates, naming the key
            text, source = scenario_path.read_text(), str(scenario_path)
        else:
            scenario = load_case(case)
            text, source = (SCENARIO_DIR / f"case{case}.toml").read_text(), f"case{case}"
        if n_uavs is None:
            n_uavs = scenario.n_start_points
        if run_id is None:
            stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
            run_id = f"{Path(source).stem}-{controller}-{stamp}-{secrets.token_hex(2)}"
        spec = cls(run_id=run_id, scenario_toml=text, scenario_source=source, n_uavs=n_uavs,
                   controller=controller, tuning=tuning, solver=solver,
                   **overrides)  # type: ignore[arg-type]
        spec.scenario().formation(spec.n_uavs)
        return spec

    def scenario(self) -> Scenario:
        """The scenario, parsed and validated, with the formation and uncertainty overrides
        applied.

        Raises
        ------
        sil.experiment.scenario.ScenarioError
            Naming the key, the override's too.
        """
        scenario = Scenario.from_mapping(tomllib.loads(self.scenario_toml))
        if self.uncertainty is not None:
            scenario = scenario.with_uncertainty(
                scenario.uncertainty.overridden(self.uncertainty))
        overrides: dict[str, object] = {}
        if self.formation_shape is not None:
            overrides["shape"] = self.formation_shape
        if self.formation_size_m is not None:
            overrides["size_m"] = self.formation_size_m
        if self.topology is not None:
            overrides["topology"] = self.topology
        return replace(scenario, **overrides) if overrides else scenario

    def tuning_object(self) -> Tuning:
        """The tuning."""
        return get_tuning(self.tuning)

    def to_json(self) -> str:
        """Serialised form (sorted keys: the same spec gives the same bytes)."""
        return json.dumps(asdict(self), sort_keys=True)

    @classmethod
    def from_json(cls, text: str | bytes) -> RunSpec:
        """Parse :meth:`to_json` output.

        Raises
        ------
        ValueError
            Not a run configuration: not JSON, unknown or missing fields, values out of range.
        """
        try:
            fields = json.loads(text)
        except (ValueError, RecursionError) as exc:
            raise ValueError(f"not a run configuration: {exc}") from None
        if not isinstance(fields, dict):
            raise ValueError("not a run configuration: not a JSON object")
        try:
            return cls(**fields)
        except TypeError as exc:
            raise ValueError(f"not a run configuration: {exc}") from None

