"""``sil fmu export-system``: a scenario's formation as an SSP system of FMUs (no Python inside).

The system (:func:`formation_system`) is what a run flies, as FMUs wired by the formation
graph:

- ``plant_uav<i>``: the plant FMU (FMI 2.0: what OSP libcosim runs), its parameters (the
  scenario's plant, the UAV's start position, the RK4 step ``min(1 ms, T_R)``, as
  :class:`~sil.simulation.world_core.WorldCore` sets them) in its ``.ssv``;
- ``controller_uav<i>``: UAV i's controller FMU (:func:`~sil.simulation.controller_export.
  controller_fmu_of`): its own plant's state, each neighbour's position and velocity from the
  neighbour's plant, its reference from the scenario; its U1..U4 to its plant;
- ``scenario``: the scenario FMU (:mod:`fmu.scenario_fmu`): each UAV's reference at every TS
  tick (the leader's trajectory plus the UAV's offset, ``t = k T_T``) and the disturbance of
  every attitude-loop step (``d1..d6`` with the impulses, at the step's middle, as
  :class:`~sil.simulation.fleet.Fleet` samples it), tables computed here.

What a run has that the system has not, said in docs/fmi.md: the MAVLink link (its float32
quantisation of the attitude target), the ground contact (a flight that starts in the air and
stays there never uses it), the world's crash rules, and the uncertainty models (a scenario
with any is refused).  ``resources/formation-sil.json`` carries the run's configuration
(:class:`~sil.wire.runspec.RunSpec`), so that ``sil fmu run-system`` logs it like a run.
"""

from __future__ import annotations

import math
import tempfile
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from controller.tunings import get_tuning
from fmu.build import build_fmu
from fmu.controller_fmu import STATE_NAMES, ControllerFmu, build_controller_fmu
from fmu.scenario_fmu import ScenarioFmu, build_scenario_fmu
from fmu.ssp import Component, Connection, Connector, SystemStructure, write_ssp
from sil.experiment.scenario import Scenario
from sil.simulation.controller_export import controller_fmu_of
from sil.simulation.fleet import CONTROL_INPUTS, DISTURBANCE_INPUTS
from sil.wire.runspec import RunSpec

__all__ = [
    "DEFAULT_SUBSTEPS",
    "MAX_SUBSTEPS",
    "PLANT_SOURCE",
    "SCENARIO_NAME",
    "SPEC_RESOURCE",
    "FormationSystem",
    "controller_name",
    "export_system",
    "formation_system",
    "plant_name",
    "scenario_tables",
]

#: The run's configuration inside the archive.
SPEC_RESOURCE = "resources/formation-sil.json"
#: The one plant FMU every plant component instantiates.
PLANT_SOURCE = "resources/Quadrotor.fmu"
SCENARIO_NAME = "scenario"
_SCENARIO_SOURCE = "resources/FormationScenario.fmu"
_STATE = tuple(name for name, _, _ in STATE_NAMES)
_REFERENCE = ("x_r", "y_r", "z_r", "vx_r", "vy_r", "vz_r", "psi_r")
_NEIGHBOUR = _STATE[:6]
#: The finest division of ``T_R`` the FMUs take (fmu/fmi_instance/instance.c).
MAX_SUBSTEPS = 1000
#: The system's communication step is ``T_R / 10`` (1 ms) by default: libcosim's Jacobi
#: algorithm feeds every command one step late, and a delay of ``T_R`` drives the attitude loop
#: into a limit cycle where one of ``T_R / 10`` costs a fraction of a millimetre (docs/fmi.md).
DEFAULT_SUBSTEPS = 10


def plant_name(uav: int) -> str:
    """The component of UAV ``uav``'s plant (1-based)."""
    return f"plant_uav{uav}"


def controller_name(uav: int) -> str:
    """The component of UAV ``uav``'s controller (1-based)."""
    return f"controller_uav{uav}"


@dataclass(frozen=True)
class FormationSystem:
    """The system of a run and the FMUs it is made of (not yet built).

    Attributes
    ----------
    spec : RunSpec
        The run it is (case, formation size, controller, tuning, duration).
    structure : SystemStructure
    controllers : tuple of ControllerFmu
        UAV 1's first.
    scenario : ScenarioFmu
    """

    spec: RunSpec
    structure: SystemStructure
    controllers: tuple[ControllerFmu, ...]
    scenario: ScenarioFmu


def scenario_tables(scenario: Scenario, n_uavs: int, tuning_name: str,
                    duration_s: float) -> ScenarioFmu:
    """The scenario FMU's tables: every UAV's reference and disturbance over ``duration_s``.

    Parameters
    ----------
    scenario : Scenario
    n_uavs : int
    tuning_name : str
        The tuning whose ``T_T`` and ``T_R`` the tables are sampled at.
    duration_s : float
        The flight's length (a whole number of TS ticks).

    Returns
    -------
    ScenarioFmu
        Rows ``k = 0..K`` of the references (``t = k T_T``; ``psi_r`` 0) and ``n = 0..K m``
        of the disturbances (``t = k T_T + j T_R + T_R / 2`` for ``n = k m + j``).
    """
    tuning = get_tuning(tuning_name)
    t_t, t_r, m = (tuning.translational_period_s, tuning.attitude_period_s,
                   tuning.attitude_steps_per_tick)
    n_ticks = math.floor(duration_s / t_t + 1e-9)
    graph = scenario.formation(n_uavs)
    references = np.zeros((n_uavs, n_ticks + 1, 7))
    disturbances = np.zeros((n_uavs, n_ticks * m + 1, 6))
    for i in range(n_uavs):
        offset = graph.reference_offset(i)
        for k in range(n_ticks + 1):
            sample = scenario.trajectory.sample(k * t_t, offset)
            references[i, k, :3] = sample.position_m
            references[i, k, 3:6] = sample.velocity_m_s
        for n in range(n_ticks * m + 1):
            k, j = divmod(n, m)
            t = k * t_t + j * t_r + 0.5 * t_r  # as Fleet.fly samples it
            disturbances[i, n] = scenario.disturbance_at(
                t, i + 1 if scenario.per_uav_impulses else None)
    return ScenarioFmu(
        period_s=t_r, steps_per_tick=m, references=references, disturbances=disturbances,
        description=(f"The references and disturbances of scenario {scenario.name} for "
                     f"{n_uavs} UAV(s) over {n_ticks * t_t:g} s; formation-sil"),
    )


def _plant_parameters(scenario: Scenario, n_uavs: int, t_r: float) -> list[dict[str, float]]:
    initial = scenario.initial_positions(n_uavs)
    out = []
    for i in range(n_uavs):
        p = {k: float(v) for k, v in
             scenario.uncertainty.plant(scenario.plant, i + 1).fmu_parameters().items()}
        p.update(x0=float(initial[i, 0]), y0=float(initial[i, 1]), z0=float(initial[i, 2]),
                 h_internal=min(1e-3, t_r))
        out.append(p)
    return out


def formation_system(case: str, n_uavs: int | None, controller: str, tuning: str,
                     duration_s: float | None = None,
                     substeps: int = DEFAULT_SUBSTEPS) -> FormationSystem:
    """The SSP system of a packaged case's formation (:mod:`this module <sil.simulation.
    system_export>`).

    Parameters
    ----------
    case : str
        A packaged case.
    n_uavs : int, optional
        The formation size (default: the scenario's start points).
    controller : {"impc", "rmpc"}
    tuning : {"default", "paper"}
    duration_s : float, optional
        Shorter than the scenario's (default: the scenario's).
    substeps : int
        The system's communication step is ``T_R / substeps`` (1..1000).  A Jacobi master
        (libcosim) feeds every command one communication step late: a finer step makes that
        delay smaller (docs/fmi.md, "The one-step delay of a Jacobi master").

    Returns
    -------
    FormationSystem

    Raises
    ------
    ValueError
        A controller that does not export, a scenario with uncertainty models, a duration
        that is not positive or longer than the scenario's, or ``substeps`` outside 1..1000.
    """
    if not 1 <= substeps <= MAX_SUBSTEPS:
        raise ValueError(f"--substeps {substeps}: choose 1..{MAX_SUBSTEPS}")
    spec = RunSpec.create(case=case, scenario_path=None, n_uavs=n_uavs, controller=controller,
                          tuning=tuning, solver="active-set", duration_s=duration_s,
                          run_id=f"system-{case}-{n_uavs}-{controller}-{tuning}")
    scenario, chosen = spec.scenario(), spec.tuning_object()
    if not scenario.uncertainty.is_none:
        raise ValueError(f"case {case} has uncertainty models: the SSP system carries none "
                         "(fly it with sil run)")
    duration = scenario.duration_s if duration_s is None else duration_s
    if not (math.isfinite(duration) and chosen.translational_period_s <= duration
            <= scenario.duration_s):
        raise ValueError(f"--duration {duration:g} s is not within one TS period and the "
                         f"scenario's {scenario.duration_s:g} s")
    n = spec.n_uavs
    controllers = tuple(controller_fmu_of(case, i, controller, tuning, n)
                        for i in range(1, n + 1))
    tables = scenario_tables(scenario, n, tuning, duration)
    controller_components, plants = [], []
    connections: list[Connection] = []
    for i, (fmu, parameters) in enumerate(
            zip(controllers, _plant_parameters(scenario, n, chosen.attitude_period_s),
                strict=True), start=1):
        plant, ctl = plant_name(i), controller_name(i)
        plants.append(Component(
            plant, PLANT_SOURCE,
            (*(Connector(s, "output") for s in _STATE),
             *(Connector(u, "input") for u in (*CONTROL_INPUTS, *DISTURBANCE_INPUTS))),
            parameters))
        neighbour_inputs = [f"uav{j}_{s}" for j in fmu.neighbours for s in _NEIGHBOUR]
        controller_components.append(Component(
            ctl, f"resources/{fmu.model_identifier}.fmu",
            (*(Connector(s, "input") for s in (*_STATE, *neighbour_inputs, *_REFERENCE)),
             *(Connector(u, "output") for u in CONTROL_INPUTS))))
        connections += [Connection(plant, s, ctl, s) for s in _STATE]
        connections += [Connection(plant_name(j), s, ctl, f"uav{j}_{s}")
                        for j in fmu.neighbours for s in _NEIGHBOUR]
        connections += [Connection(SCENARIO_NAME, f"uav{i}_{r}", ctl, r) for r in _REFERENCE]
        connections += [Connection(ctl, u, plant, u) for u in CONTROL_INPUTS]
        connections += [Connection(SCENARIO_NAME, f"uav{i}_{d}", plant, d)
                        for d in DISTURBANCE_INPUTS]
    # the element order is a Gauss-Seidel master's (fmu.ssp_master): the controllers step on
    # the plants' states at t_n, the plants on those commands, the scenario last
    signals = Component(SCENARIO_NAME, _SCENARIO_SOURCE, tuple(
        Connector(f"uav{i}_{name}", "output")
        for i in range(1, n + 1) for name in (*_REFERENCE, *DISTURBANCE_INPUTS)))
    components = (*controller_components, *plants, signals)
    n_ticks = math.floor(duration / chosen.translational_period_s + 1e-9)
    structure = SystemStructure(
        name=f"formation_{scenario.name}_{n}uavs_{controller}",
        description=(f"Case {case}: {n} UAV(s), the {controller.upper()} formation controller "
                     f"(tuning {tuning}); formation-sil"),
        components=components, connections=tuple(connections),
        step_size_s=chosen.attitude_period_s / substeps,
        stop_time_s=n_ticks * chosen.translational_period_s,
    )
    structure.check()
    return FormationSystem(spec, structure, controllers, tables)


def export_system(case: str, n_uavs: int | None, controller: str, tuning: str, out: Path,
                  duration_s: float | None = None, substeps: int = DEFAULT_SUBSTEPS) -> Path:
    """Build every FMU of :func:`formation_system` (FMI 2.0) and write the ``.ssp``.

    Parameters
    ----------
    case, n_uavs, controller, tuning, duration_s, substeps
        As for :func:`formation_system`.
    out : Path
        The ``.ssp`` file.

    Returns
    -------
    Path
        ``out``.

    Raises
    ------
    ValueError
        As :func:`formation_system`.
    fmu.build.FmuBuildError
        No compiler, or a compile error.
    """
    system = formation_system(case, n_uavs, controller, tuning, duration_s, substeps)
    out = Path(out)
    with tempfile.TemporaryDirectory(prefix=".system-", dir=out.parent) as tmp:
        stage = Path(tmp)
        spec_file = stage / "formation-sil.json"
        spec_file.write_text(system.spec.to_json())
        resources = {PLANT_SOURCE: build_fmu(fmi_version=2), SPEC_RESOURCE: spec_file,
                     _SCENARIO_SOURCE: build_scenario_fmu(system.scenario,
                                                          stage / "FormationScenario.fmu")}
        for fmu in system.controllers:
            name = f"resources/{fmu.model_identifier}.fmu"
            resources[name] = build_controller_fmu(fmu, stage / f"{fmu.model_identifier}.fmu")
        write_ssp(system.structure, resources, out)
    return out
