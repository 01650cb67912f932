"""The closed loop in one process: N plant FMUs, N companions, lockstep (`sil run --inprocess`).

Each TS tick ``k`` (``t = k T_T``): every companion computes its attitude target from the states at
``k`` (its own and its neighbours'), encodes it as a MAVLink SET_ATTITUDE_TARGET, and every
vehicle decodes it and tracks it for one TS period with its attitude loop at ``T_R``.  The two
sides are the same :class:`~sil.simulation.world_core.WorldCore` and
:class:`~sil.simulation.controller_core.ControllerCore` as in the distributed run, wired by
function calls, so both runs produce the same bytes.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import numpy as np

from controller.contract import TickDiagnostics
from controller.qp_problem import SolverName
from controller.registry import ControllerKind
from controller.tunings import Tuning
from interfaces.types import AttitudeTarget
from sil.experiment.scenario import Scenario
from sil.simulation.controller_core import ControllerCore
from sil.simulation.world_core import WorldCore
from sil.wire.results import TARGET_FIELDS, FlightResult
from sil.wire.topics import Publication

__all__ = ["LogSink", "fly_in_process"]

#: Receives ``(tick, publications)`` of each tick, in the order the distributed run logs them.
LogSink = Callable[[int, list[Publication]], None]


def _target_row(target: AttitudeTarget) -> list[float]:
    return [getattr(target, name) for name in TARGET_FIELDS]


def fly_in_process(
    scenario: Scenario,
    tuning: Tuning,
    n_uavs: int = 3,
    controller: ControllerKind = "impc",
    solver: SolverName = "active-set",
    fmu_path: Path | None = None,
    duration_s: float | None = None,
    sink: LogSink | None = None,
    command_timeout_s: float = 3.0,
    fail_fast: bool = False,
) -> FlightResult:
    """Fly a scenario with N plant FMUs and N controllers in this process.

    Parameters
    ----------
    scenario : Scenario
    tuning : Tuning
    n_uavs : int
        Formation size (followers beyond the scenario's get offsets from its shape).
    controller : str
        A name of :data:`controller.registry.CONTROLLERS` (``"impc"``, ``"rmpc"``, ``"smc"``).
    solver : {"active-set", "osqp", "hildreth"}
    fmu_path : Path, optional
        Plant FMU (built on first use when omitted).
    duration_s : float, optional
        Override the scenario's duration.
    sink : callable, optional
        Receives every tick's publications (to log the run as the distributed one does).
    command_timeout_s : float
        As for :class:`~sil.simulation.world_core.WorldCore`.
    fail_fast : bool
        Stop at the first crash (otherwise a crashed vehicle is out and the others fly on).

    Returns
    -------
    FlightResult
        ``completed`` is False (with ``stop_reason``) when the run stopped early: every vehicle
        crashed, or one did with ``fail_fast``; ``crashed`` names the vehicles lost.
    """
    world = WorldCore(
        scenario, tuning, n_uavs, controller, solver, fmu_path, command_timeout_s, duration_s
    )
    try:
        controllers = [
            ControllerCore(i + 1, n_uavs, scenario, tuning, controller, solver)
            for i in range(n_uavs)
        ]
        n_ticks = world.n_ticks
        states = np.zeros((n_ticks, n_uavs, 12))
        refs = np.zeros((n_ticks, n_uavs, 3))
        targets = np.zeros((n_ticks, n_uavs, len(TARGET_FIELDS)))
        peaks = np.zeros((n_ticks, n_uavs, 4))
        state_peaks = np.zeros((n_ticks, n_uavs, 5))
        bound_excess = np.zeros((n_ticks, n_uavs, 4))
        softened = np.zeros((n_ticks, n_uavs), dtype=int)
        diagnostics: list[list[TickDiagnostics]] = []
        crashed: dict[int, str] = {}
        reason = ""
        while not world.finished:
            k = world.tick
            # the payloads only a sink reads are not made without one (none feeds the flight)
            publications = world.publish_tick() if sink is not None else []
            now = world.states()
            states[k] = now
            down = world.crashed_flags()
            commands: dict[int, bytes] = {}
            row: list[TickDiagnostics] = []
            for core in controllers:
                out = core.on_state_batch(k, now, down, publish=sink is not None)
                publications.extend(out)
                commands[core.uav] = out[-1].payload
                assert core.last_output is not None
                refs[k, core.uav - 1] = core.last_output.reference_m
                row.append(core.last_output.diagnostics)
            diagnostics.append(row)
            step = world.step(commands, report=sink is not None)
            publications.extend(step.publications)
            for i in range(n_uavs):
                targets[k, i] = _target_row(world.applied_target(i + 1))
                peaks[k, i] = world.last_peaks(i + 1)
                state_peaks[k, i] = world.last_state_peaks(i + 1)
                bound_excess[k, i] = world.last_bound_excess(i + 1)
                softened[k, i] = world.last_attitude_softened(i + 1)
            for uav in step.crashed:
                crashed[uav] = world.crash_reason(uav)
                if fail_fast and not step.stop_reason:
                    step.stop_reason = f"fail-fast: UAV {uav} crashed"
            if step.stop_reason:
                reason = step.stop_reason
                publications.append(world.event("stopped", reason))
            if sink is not None:
                sink(k, publications)
            if reason:
                break
        if sink is not None:  # as the distributed world ends a run
            sink(world.tick, [world.event("end", "stopped" if reason else "completed")])
        k_done = len(diagnostics)
        return FlightResult(
            scenario, tuning, controller,
            np.arange(k_done) * tuning.translational_period_s, states[:k_done], refs[:k_done],
            targets[:k_done], peaks[:k_done], diagnostics, completed=not reason,
            stop_reason=reason, attitude_qp_failures=world.attitude_qp_failures(),
            state_peaks=state_peaks[:k_done], attitude_softened=softened[:k_done],
            crashed=crashed, bound_excess=bound_excess[:k_done],
        )
    finally:
        world.close()
