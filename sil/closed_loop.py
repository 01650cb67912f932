"""The closed loop in one process: N plant FMUs, N companions, lockstep (`sil run --inprocess`).

Each TS tick ``k`` (``t = k T_T``): every companion computes its attitude target from the states at
``k`` (its own and its neighbours'), encodes it as a MAVLink SET_ATTITUDE_TARGET, and every
vehicle decodes it and tracks it for one TS period with its attitude loop at ``T_R``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from bridge.attitude_target import AttitudeTargetCodec
from controller.qp import SolverName
from controller.scenario import Scenario
from controller.tunings import Tuning
from controller.types import ANGLES, POSITION, AttitudeTarget
from fmu.plant import PlantError, open_fleet
from sil.uav import Companion, ControllerKind, TickDiagnostics, Vehicle

__all__ = ["FlightResult", "fly_in_process", "state_out_of_bounds"]

TARGET_FIELDS = (
    "roll_rad", "pitch_rad", "yaw_rad", "roll_rate_rad_s", "pitch_rate_rad_s", "yaw_rate_rad_s",
    "thrust_n",
)
#: Tilt beyond which a run is stopped: the model's Euler angles are singular at pi/2.
TILT_ENVELOPE_RAD = 0.5 * math.pi * 0.98
POSITION_ENVELOPE_M = 1000.0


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
        return np.array([graph.formation_error(s[:, POSITION]) for s in self.states])

    def qp_failures(self) -> np.ndarray:
        """Per UAV, the TS ticks whose QP was not solved."""
        return np.array(
            [sum(not d[i].solved for d in self.diagnostics) for i in range(self.n_uavs)]
        )


def state_out_of_bounds(state: np.ndarray) -> str:
    """A reason when a state has left the envelope the model is valid in, else ``""``."""
    if not np.all(np.isfinite(state)):
        return "non-finite state"
    tilt = np.max(np.abs(state[ANGLES][:2]))
    if tilt > TILT_ENVELOPE_RAD:
        return f"tilt {tilt:.2f} rad beyond {TILT_ENVELOPE_RAD:.2f} rad"
    if np.max(np.abs(state[POSITION])) > POSITION_ENVELOPE_M:
        return f"position beyond {POSITION_ENVELOPE_M:.0f} m"
    return ""


def _target_row(target: AttitudeTarget) -> list[float]:
    return [getattr(target, name) for name in TARGET_FIELDS]


def fly_in_process(
    scenario: Scenario,
    tuning: Tuning,
    n_uavs: int = 3,
    controller: ControllerKind = "impc",
    solver: SolverName = "osqp",
    fmu_path: Path | None = None,
    duration_s: float | None = None,
) -> FlightResult:
    """Fly a scenario with N plant FMUs and N controllers in this process.

    Parameters
    ----------
    scenario : Scenario
    tuning : Tuning
    n_uavs : int
        Formation size (followers beyond the scenario's get offsets from its shape).
    controller : {"impc", "rmpc", "smc"}
    solver : {"osqp", "hildreth"}
    fmu_path : Path, optional
        Plant FMU (built on first use when omitted).
    duration_s : float, optional
        Override the scenario's duration.

    Returns
    -------
    FlightResult
        ``completed`` is False (with ``stop_reason``) when a state left its envelope.
    """
    if n_uavs < 1:
        raise ValueError(f"a formation needs at least one UAV, got {n_uavs}")
    duration = scenario.duration_s if duration_s is None else duration_s
    period = tuning.translational_period_s
    n_ticks = math.floor(duration / period + 1e-9)
    initial = scenario.initial_positions(n_uavs)
    parameters = []
    for i in range(n_uavs):
        p = scenario.plant.fmu_parameters()
        p.update(x0=initial[i, 0], y0=initial[i, 1], z0=initial[i, 2])
        p["h_internal"] = min(1e-3, tuning.attitude_period_s)
        parameters.append(p)
    plants = open_fleet(n_uavs, fmu_path, parameters)
    try:
        companions = [
            Companion(i, n_uavs, scenario, tuning, controller, solver) for i in range(n_uavs)
        ]
        vehicles = [
            Vehicle(i, plants[i], scenario, tuning, controller, solver) for i in range(n_uavs)
        ]
        # Companion -> vehicle through the same MAVLink bytes as the distributed run.
        senders = [AttitudeTargetCodec(i + 1, scenario.nominal.max_thrust_n) for i in range(n_uavs)]
        receivers = [AttitudeTargetCodec(i + 1, scenario.plant.max_thrust_n) for i in range(n_uavs)]
        states = np.zeros((n_ticks, n_uavs, 12))
        refs = np.zeros((n_ticks, n_uavs, 3))
        targets = np.zeros((n_ticks, n_uavs, len(TARGET_FIELDS)))
        peaks = np.zeros((n_ticks, n_uavs, 4))
        diagnostics: list[list[TickDiagnostics]] = []
        reason = ""
        k_done = 0
        for k in range(n_ticks):
            t = k * period
            now = np.array([v.state for v in vehicles])
            reason = next(
                (f"UAV {i + 1}: {r}" for i, s in enumerate(now) if (r := state_out_of_bounds(s))),
                "",
            )
            if reason:
                reason = f"{reason} at t = {t:.2f} s"
                break
            positions = now[:, POSITION]
            row: list[TickDiagnostics] = []
            for i, companion in enumerate(companions):
                target, diag = companion.tick(k, now[i], positions)
                wire = senders[i].encode(target, i + 1, round(t * 1000.0))
                target = receivers[i].decode(wire).target
                states[k, i] = now[i]
                refs[k, i] = companion.reference(t)
                targets[k, i] = _target_row(target)
                row.append(diag)
                try:
                    peaks[k, i] = vehicles[i].fly(target, t)
                except PlantError as exc:
                    reason = f"UAV {i + 1}: plant error at t = {t:.2f} s: {exc}"
                    break
            diagnostics.append(row)
            k_done = k + 1
            if reason:
                break
        return FlightResult(
            scenario, tuning, controller,
            np.arange(k_done) * period, states[:k_done], refs[:k_done], targets[:k_done],
            peaks[:k_done], diagnostics, completed=not reason, stop_reason=reason,
            attitude_qp_failures=sum(v.attitude_failures for v in vehicles),
        )
    finally:
        for plant in plants:
            plant.close()
