"""Package a formation's scenario (reference trajectory and disturbances) as a co-simulation FMU.

The scenario FMU (model identifier ``FormationScenario``, FMI 2.0 or 3.0) has outputs only:
per UAV ``i`` (1-based) its reference ``uav<i>_x_r`` .. ``uav<i>_psi_r`` and its disturbance
``uav<i>_dist_roll`` .. ``uav<i>_dist_z``, so that an SSP system of plant and controller FMUs
runs a scenario with no Python in the importer.  Its tables are embedded in generated C
(``scenario_tables.c``) as hexadecimal literals, the very doubles of the arrays; the model
(``fmu/formation_scenario/model.c``) runs on the shared instance (:mod:`fmu.instance_fmu`).

The step (docs/fmi.md, "The scenario FMU"): the communication step is ``T_R``; at the
communication point ``t_n = t_start + n T_R`` (``n`` steps done; 0 at initialisation) the
outputs are the reference of TS tick ``floor(n / steps_per_tick)`` and disturbance row ``n``,
for the step ``[t_n, t_n+1]``: an importer, Jacobi or Gauss-Seidel alike, reads them at
``t_n`` and feeds them to the controllers and plants for that step.  A step beyond the last row
(the scenario's end, ``n_steps T_R`` after the start) and a step of another size are refused
with an error.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fmu.build import FmuBuildError
from fmu.controller_fmu import REFERENCE_NAMES
from fmu.instance_fmu import InstanceFmu, Variable, build_instance_fmu, instance_guid

__all__ = [
    "DISTURBANCE_NAMES",
    "MODEL_IDENTIFIER",
    "ScenarioFmu",
    "build_scenario_fmu",
    "scenario_instance",
    "scenario_tables_c",
    "scenario_variables",
]

MODEL_IDENTIFIER = "FormationScenario"
#: The disturbances, as the plant's inputs name them (per UAV, prefixed ``uav<i>_``).
DISTURBANCE_NAMES: tuple[tuple[str, str, str], ...] = (
    ("dist_roll", "rad/s2", "roll acceleration"), ("dist_pitch", "rad/s2", "pitch acceleration"),
    ("dist_yaw", "rad/s2", "yaw acceleration"), ("dist_x", "m/s2", "x acceleration"),
    ("dist_y", "m/s2", "y acceleration"), ("dist_z", "m/s2", "z acceleration"),
)
#: The model's C files (``fmu/formation_scenario``): the hooks and its header.
_OWN_FILES = ("model.c", "scenario.h")
_TABLES_C = "scenario_tables.c"
#: Plain IEEE double: the outputs are table entries copied, no arithmetic on them.
_CFLAGS = ("-std=c99", "-O2")
_LOG_CATEGORIES = (("logEvents", "Informational messages (enabled by loggingOn)"),
                   ("logStatusError", "Errors: a step past the scenario's end, a refused step "
                    "size, a misuse"))
_PER_LINE = 4


@dataclass(frozen=True, eq=False)
class ScenarioFmu:
    """What the scenario FMU of a formation is made of.

    Attributes
    ----------
    period_s : float
        ``T_R``: the fixed communication step.
    steps_per_tick : int
        ``T_T / T_R``.
    references : numpy.ndarray
        ``(n_uavs, n_ticks + 1, 7)``: per UAV, at TS tick ``k`` (``t = k T_T``): ``x_r, y_r,
        z_r, vx_r, vy_r, vz_r, psi_r``; ``n_ticks = n_steps // steps_per_tick``.
    disturbances : numpy.ndarray
        ``(n_uavs, n_steps + 1, 6)``: per UAV, over communication step ``n``: ``dist_roll,
        dist_pitch, dist_yaw, dist_x, dist_y, dist_z``.
    description : str
        What it is (the case, the formation), for ``modelDescription.xml``.

    Raises
    ------
    FmuBuildError
        At construction, one line: a period that is not positive and finite, ``steps_per_tick``
        below 1, tables of other shapes (no UAV, rows inconsistent with ``steps_per_tick``, not
        the same UAVs) or with a value that is not finite.
    """

    period_s: float
    steps_per_tick: int
    references: np.ndarray
    disturbances: np.ndarray
    description: str

    def __post_init__(self) -> None:
        if not (math.isfinite(self.period_s) and self.period_s > 0):
            raise FmuBuildError(f"the scenario's T_R = {self.period_s} s is not positive")
        if int(self.steps_per_tick) != self.steps_per_tick or self.steps_per_tick < 1:
            raise FmuBuildError(f"steps_per_tick = {self.steps_per_tick} is not a whole "
                                "number of at least 1")
        references = np.array(self.references, dtype=float)
        disturbances = np.array(self.disturbances, dtype=float)
        if references.ndim != 3 or references.shape[0] < 1 or references.shape[2] != 7:
            raise FmuBuildError(f"references of shape {references.shape}: expected "
                                "(n_uavs >= 1, n_ticks + 1, 7)")
        n_uavs = references.shape[0]
        if disturbances.ndim != 3 or disturbances.shape[0] != n_uavs or \
                disturbances.shape[1] < 2 or disturbances.shape[2] != 6:
            raise FmuBuildError(f"disturbances of shape {disturbances.shape}: expected "
                                f"({n_uavs}, n_steps + 1 >= 2, 6)")
        ticks = (disturbances.shape[1] - 1) // self.steps_per_tick + 1
        if references.shape[1] != ticks:
            raise FmuBuildError(f"references of {references.shape[1]} ticks: "
                                f"{disturbances.shape[1] - 1} steps of {self.steps_per_tick} "
                                f"per tick read {ticks} (n_steps // steps_per_tick + 1)")
        for name, table in (("references", references), ("disturbances", disturbances)):
            if not np.isfinite(table).all():
                where = tuple(int(i) for i in np.argwhere(~np.isfinite(table))[0])
                raise FmuBuildError(f"{name}{list(where)} is {table[where]}: every value of "
                                    "the scenario must be finite")
            table.setflags(write=False)
        object.__setattr__(self, "steps_per_tick", int(self.steps_per_tick))
        object.__setattr__(self, "references", references)
        object.__setattr__(self, "disturbances", disturbances)

    @property
    def n_uavs(self) -> int:
        """The formation's size."""
        return self.references.shape[0]

    @property
    def n_steps(self) -> int:
        """The communication steps of the scenario (its last row is read after the last)."""
        return self.disturbances.shape[1] - 1

    @property
    def n_ticks(self) -> int:
        """The TS ticks (``n_steps // steps_per_tick``; tick 0 included, ``n_ticks + 1`` rows)."""
        return self.references.shape[1] - 1

    @property
    def end_s(self) -> float:
        """``n_steps T_R``: how long after its start the scenario ends."""
        return self.n_steps * self.period_s

    @property
    def guid(self) -> str:
        """A GUID of the tables, the period and the model's C: the same scenario gives the
        same GUID."""
        digest = hashlib.sha256(repr((self.period_s, self.steps_per_tick, self.references.shape,
                                      self.disturbances.shape)).encode())
        digest.update(self.references.tobytes() + self.disturbances.tobytes())
        for name in _OWN_FILES:
            digest.update((_sources_dir() / name).read_bytes())
        return instance_guid(digest)


def _sources_dir() -> Path:
    return Path(__file__).resolve().parent / "formation_scenario"


def scenario_variables(fmu: ScenarioFmu) -> list[Variable]:
    """The FMU's variables in value-reference order: outputs only.

    Parameters
    ----------
    fmu : ScenarioFmu

    Returns
    -------
    list of Variable
        Per UAV ``i`` (1-based), 13 outputs: its reference ``uav<i>_x_r`` .. ``uav<i>_psi_r``
        (m, m/s, rad) and its disturbance ``uav<i>_dist_roll`` .. ``uav<i>_dist_z`` (rad/s2,
        m/s2); each starts at the table's first row.
    """
    out: list[Variable] = []
    for i in range(fmu.n_uavs):
        out += [Variable(f"uav{i + 1}_{name}", "output", unit,
                         f"UAV {i + 1}: {text.lower()} of the current TS tick",
                         float(fmu.references[i, 0, k]))
                for k, (name, unit, text) in enumerate(REFERENCE_NAMES)]
        out += [Variable(f"uav{i + 1}_{name}", "output", unit,
                         f"UAV {i + 1}: additive disturbance on {text} over the next step",
                         float(fmu.disturbances[i, 0, k]))
                for k, (name, unit, text) in enumerate(DISTURBANCE_NAMES)]
    return out


def _c_table(name: str, values: np.ndarray) -> str:
    items = [float.hex(v) for v in values.ravel().tolist()]
    lines = (", ".join(items[i:i + _PER_LINE]) for i in range(0, len(items), _PER_LINE))
    return f"const double {name}[{len(items)}] = {{\n    " + ",\n    ".join(lines) + "\n};\n"


def scenario_tables_c(fmu: ScenarioFmu) -> str:
    """The generated translation unit ``scenario_tables.c``: ``scn_period_s`` and the tables
    ``scn_references`` and ``scn_disturbances`` (``scenario.h``) in C order, every value a
    hexadecimal literal of its exact double.

    Parameters
    ----------
    fmu : ScenarioFmu

    Returns
    -------
    str
        The C source.
    """
    return (
        f"/* {_TABLES_C}: the scenario's tables, generated by fmu/scenario_fmu.py:\n"
        f" * {fmu.n_uavs} UAVs, {fmu.n_steps} steps of T_R, {fmu.n_ticks} TS ticks. */\n"
        '#include "scenario.h"\n\n'
        f"const double scn_period_s = {float.hex(float(fmu.period_s))};\n"
        + _c_table("scn_references", fmu.references)
        + _c_table("scn_disturbances", fmu.disturbances)
    )


def scenario_instance(fmu: ScenarioFmu) -> InstanceFmu:
    """The scenario FMU as a model on the shared instance (:mod:`fmu.instance_fmu`).

    Parameters
    ----------
    fmu : ScenarioFmu

    Returns
    -------
    InstanceFmu
        Its variables (:func:`scenario_variables`); ``variables.h`` includes ``scenario.h``
        and defines ``SCN_N_UAVS``, ``SCN_N_TICKS``, ``SCN_N_STEPS`` and
        ``SCN_STEPS_PER_TICK``; the sources: ``model.c``, ``scenario.h`` and the generated
        ``scenario_tables.c``.
    """
    sources = {name: (_sources_dir() / name).read_bytes() for name in _OWN_FILES}
    sources[_TABLES_C] = scenario_tables_c(fmu).encode()
    macros = (("SCN_N_UAVS", str(fmu.n_uavs)), ("SCN_N_TICKS", str(fmu.n_ticks)),
              ("SCN_N_STEPS", str(fmu.n_steps)),
              ("SCN_STEPS_PER_TICK", f"{fmu.steps_per_tick} /* T_T / T_R */"))
    return InstanceFmu(
        model_identifier=MODEL_IDENTIFIER, guid=fmu.guid, description=fmu.description,
        generator="fmu/scenario_fmu.py", period_s=float(fmu.period_s),
        variables=tuple(scenario_variables(fmu)), model_header="scenario.h",
        model_state="scn_state_t", macros=macros, sources=sources,
        units=("model.c", _TABLES_C), cflags=_CFLAGS, log_categories=_LOG_CATEGORIES)


def build_scenario_fmu(fmu: ScenarioFmu, out: Path, fmi_version: int = 2) -> Path:
    """Compile and zip the scenario FMU (:func:`fmu.instance_fmu.build_instance_fmu`).

    Parameters
    ----------
    fmu : ScenarioFmu
    out : Path
        The ``.fmu`` to write (replaced atomically).
    fmi_version : {2, 3}

    Returns
    -------
    Path
        ``out``.

    Raises
    ------
    FmuBuildError
        A version other than 2 and 3, no C compiler, or a compile error.
    """
    return build_instance_fmu(scenario_instance(fmu), out, fmi_version)
