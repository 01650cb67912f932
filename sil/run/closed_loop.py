"""The closed loop in one process: N plant FMUs, N companions, lockstep (`sil run --inprocess`).

Each TS tick ``k`` (``t = k T_T``): every companion computes its attitude target from the states at
``k`` (its own and its neighbours'), encodes it as a MAVLink SET_ATTITUDE_TARGET, and every
vehicle decodes it and tracks it for one TS period with its attitude loop at ``T_R``.  The two
sides are the same :class:`~sil.run.lockstep.WorldCore` and
:class:`~sil.run.lockstep.ControllerCore` as in the distributed run, wired by function calls, so
both runs produce the same bytes.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from controller.qp_problem import SolverName
from controller.scenario import Scenario
from controller.tunings import Tuning
from interfaces.types import POSITION, AttitudeTarget
from sil.run.lockstep import ControllerCore, Publication, WorldCore
from sil.run.uav import ControllerKind, TickDiagnostics

__all__ = ["FlightResult", "LogSink", "fly_in_process"]

#: Receives ``(tick, publications)`` of each tick, in the order the distributed run logs them.
LogSink = Callable[[int, list[Publication]], None]

TARGET_FIELDS = (
    "roll_rad", "pitch_rad", "yaw_rad", "roll_rate_rad_s", "pitch_rate_rad_s", "yaw_rate_rad_s",
    "thrust_n",
)


@dataclass
class FlightResult:
    """Time series of a formation flight (index ``[k, uav, ...]``, ``k`` the TS tick).

    Attributes
    ----------
    time_s : ndarray (K,)
    states : ndarray (K, N, 12)
        State at tick ``k`` (before the companions act).
    references : ndarray (K, N, 3)
    targets : ndarray (K, N, 7)
        ``TARGET_FIELDS`` of the attitude target sent at tick ``k``.
    peak_inputs : ndarray (K, N, 4)
        Peak ``|U1..U4|`` over the TS period after tick ``k``.
    diagnostics : list of list of TickDiagnostics
        ``[k][uav]`` of the TS controllers.
    completed : bool
        False when the run stopped early; ``stop_reason`` says why.
    crashed : dict of int to str
        The UAVs (1-based) that crashed, each with its ``crashed`` event's text (why and
        when); the others flew on.
    state_peaks : ndarray (K, N, 5), optional
        Peak ``|vx|, |vy|, |vz|, |phi_dot|, |theta_dot|`` over the TS period after tick ``k``
        at the attitude-loop rate (``None``: not recorded, e.g. an external vehicle's log).
    attitude_softened : ndarray (K, N), optional
        Attitude-loop steps of that period whose state bounds were softened.
    """

    scenario: Scenario
    tuning: Tuning
    controller: str
    time_s: np.ndarray
    states: np.ndarray
    references: np.ndarray
    targets: np.ndarray
    peak_inputs: np.ndarray
    diagnostics: list[list[TickDiagnostics]] = field(repr=False)
    completed: bool = True
    stop_reason: str = ""
    attitude_qp_failures: int = 0
    state_peaks: np.ndarray | None = field(default=None, repr=False)
    attitude_softened: np.ndarray | None = field(default=None, repr=False)
    crashed: dict[int, str] = field(default_factory=dict)

    @property
    def n_uavs(self) -> int:
        """Formation size."""
        return self.states.shape[1]

    def tracking_error(self) -> np.ndarray:
        """``|p - R|`` per tick and UAV [m]."""
        return np.linalg.norm(self.states[:, :, POSITION] - self.references, axis=2)

    def formation_error(self) -> np.ndarray:
        """Per tick and UAV, RMS over neighbours of ``|(x_i - x_j) - p_ij|`` [m]."""
        graph = self.scenario.formation(self.n_uavs)
        return graph.formation_error(self.states[:, :, POSITION])

    def qp_failures(self) -> np.ndarray:
        """Per UAV, the TS ticks whose QP was not solved."""
        return np.array(
            [sum(not d[i].solved for d in self.diagnostics) for i in range(self.n_uavs)]
        )

    def softened_ticks(self) -> np.ndarray:
        """Per UAV, the TS ticks whose velocity bounds had to be softened."""
        return np.array(
            [sum(bool(d[i].softened) for d in self.diagnostics) for i in range(self.n_uavs)]
        )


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
    controller : {"impc", "rmpc", "smc"}
    solver : {"active-set", "osqp", "hildreth"}
    fmu_path : Path, optional
        Plant FMU (built on first use when omitted).
    duration_s : float, optional
        Override the scenario's duration.
    sink : callable, optional
        Receives every tick's publications (to log the run as the distributed one does).
    command_timeout_s : float
        As for :class:`~sil.run.lockstep.WorldCore`.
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
        softened = np.zeros((n_ticks, n_uavs), dtype=int)
        diagnostics: list[list[TickDiagnostics]] = []
        crashed: dict[int, str] = {}
        reason = ""
        while not world.finished:
            k = world.tick
            publications = world.publish_tick()
            now = world.states()
            states[k] = now
            down = world.crashed_flags()
            commands: dict[int, bytes] = {}
            row: list[TickDiagnostics] = []
            for core in controllers:
                out = core.on_state_batch(k, now, down)
                publications.extend(out)
                commands[core.uav] = out[-1].payload
                assert core.last_output is not None
                refs[k, core.uav - 1] = core.last_output.reference_m
                row.append(core.last_output.diagnostics)
            diagnostics.append(row)
            step = world.step(commands)
            publications.extend(step.publications)
            for i in range(n_uavs):
                targets[k, i] = _target_row(world.applied_target(i + 1))
                peaks[k, i] = world.last_peaks(i + 1)
                state_peaks[k, i] = world.last_state_peaks(i + 1)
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
            crashed=crashed,
        )
    finally:
        world.close()
