"""A co-simulation master of ours for the controller FMU's tests: plant FMU + controller FMU in
FMPy, stepped as the library's world steps one vehicle (:mod:`sil.simulation.fleet`), the Python
controller (:class:`~sil.simulation.companion.Companion` and
:class:`~controller.attitude.AttitudeController`) fed the very inputs the FMU gets, side by side.

Each communication step ``n`` (``t = n T_R``): the plant's outputs go to the controller's own
state (and the reference at ``t``); the controller steps (a TS tick on every ``T_T / T_R``-th
step, the RS on every step); its U1..U4 and the scenario's disturbance at the middle of the
step (the ground's contact added while the vehicle touches it, as :class:`Fleet` does) go to
the plant, which steps.  Gauss-Seidel, controller first: the plant flies the command computed
from its state at ``t``, as in the library's loop.
"""

from __future__ import annotations

import shutil
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
from fmpy.fmi3 import FMU3Slave

from controller.attitude import AttitudeController
from controller.tunings import get_tuning
from fmu.build import build_fmu
from interfaces.types import AttitudeTarget
from sil.experiment.scenario_files import load_case
from sil.simulation.companion import Companion
from sil.simulation.fleet import CONTROL_INPUTS, DISTURBANCE_INPUTS
from sil.simulation.ground import Ground
from sil.simulation.loads import ExternalLoads

STATE = ("x", "y", "z", "vx", "vy", "vz", "phi", "theta", "psi", "phi_dot", "theta_dot",
         "psi_dot")
REFERENCE = ("x_r", "y_r", "z_r", "vx_r", "vy_r", "vz_r", "psi_r")
TARGET = ("target_roll", "target_pitch", "target_yaw", "target_roll_rate", "target_pitch_rate",
          "target_yaw_rate", "target_thrust")


def slave(path: Path, directory: Path, name: str) -> tuple[FMU2Slave | FMU3Slave, dict[str, int]]:
    """An instantiated, initialised co-simulation slave of the FMU at ``path`` (extracted into
    ``directory``) and its value references by name."""
    md = read_model_description(str(path))
    unzipped = extract(str(path), str(directory))
    cls = FMU3Slave if md.fmiVersion.startswith("3") else FMU2Slave
    fmu = cls(guid=md.guid, unzipDirectory=unzipped,
              modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
    fmu.instantiate()
    return fmu, {v.name: v.valueReference for v in md.modelVariables}


def start(fmu: FMU2Slave | FMU3Slave, parameters: dict[int, float] | None = None) -> None:
    """Set ``parameters`` (value reference -> value) and leave initialisation at t = 0."""
    if isinstance(fmu, FMU3Slave):
        fmu.enterInitializationMode(startTime=0.0)
        if parameters:
            fmu.setFloat64(list(parameters), list(parameters.values()))
    else:
        fmu.setupExperiment(startTime=0.0)
        if parameters:
            fmu.setReal(list(parameters), list(parameters.values()))
        fmu.enterInitializationMode()
    fmu.exitInitializationMode()


def get_real(fmu: FMU2Slave | FMU3Slave, refs: list[int]) -> np.ndarray:
    if isinstance(fmu, FMU3Slave):
        return np.array(fmu.getFloat64(refs))
    return np.array(fmu.getReal(refs))


def set_real(fmu: FMU2Slave | FMU3Slave, refs: list[int], values: np.ndarray) -> None:
    if isinstance(fmu, FMU3Slave):
        fmu.setFloat64(refs, [float(v) for v in values])
    else:
        fmu.setReal(refs, [float(v) for v in values])


def get_int(fmu: FMU2Slave | FMU3Slave, refs: list[int]) -> list[int]:
    return list(fmu.getInt32(refs) if isinstance(fmu, FMU3Slave) else fmu.getInteger(refs))


def set_int(fmu: FMU2Slave | FMU3Slave, refs: list[int], values: list[int]) -> None:
    if isinstance(fmu, FMU3Slave):
        fmu.setInt32(refs, values)
    else:
        fmu.setInteger(refs, values)


def target_row(target: AttitudeTarget) -> np.ndarray:
    return np.array([target.roll_rad, target.pitch_rad, target.yaw_rad, target.roll_rate_rad_s,
                     target.pitch_rate_rad_s, target.yaw_rate_rad_s, target.thrust_n])


@dataclass
class Flight:
    """What the master saw: the plant's state at every TS tick, and per step the FMU's and the
    Python twin's commands."""

    states: list[np.ndarray] = field(default_factory=list)  # at each TS tick
    fmu_targets: list[np.ndarray] = field(default_factory=list)  # per TS tick
    python_targets: list[np.ndarray] = field(default_factory=list)
    fmu_inputs: list[np.ndarray] = field(default_factory=list)  # U1..U4 per step
    python_inputs: list[np.ndarray] = field(default_factory=list)
    ts_status: list[int] = field(default_factory=list)
    rs_status: list[int] = field(default_factory=list)
    #: Per TS tick, the FMU's QP report and the Python TS's: (iterations, active rows, cost,
    #: the slacks of the constrained states in their order).
    fmu_reports: list[tuple] = field(default_factory=list)
    python_reports: list[tuple] = field(default_factory=list)


def fly_one_uav(controller_fmu: Path, workdir: Path, duration_s: float, fmi_version: int = 2,
                kind: str = "impc") -> Flight:
    """Fly Case 2, one UAV, with the plant FMU (of ``fmi_version``) and ``controller_fmu``."""
    scenario, tuning = load_case("2"), get_tuning("default")
    dt, steps = tuning.attitude_period_s, tuning.attitude_steps_per_tick
    plant, prefs = slave(build_fmu(fmi_version=fmi_version), workdir / "plant", "plant")
    ctl, crefs = slave(controller_fmu, workdir / "controller", "controller")
    try:
        parameters = scenario.uncertainty.plant(scenario.plant, 1).fmu_parameters()
        initial = scenario.initial_positions(1)[0]
        parameters.update(x0=initial[0], y0=initial[1], z0=initial[2],
                          h_internal=min(1e-3, dt))
        start(plant, {prefs[k]: float(v) for k, v in parameters.items()})
        start(ctl)
        companion = Companion(0, 1, scenario, tuning, kind, "active-set")  # type: ignore[arg-type]
        rs = AttitudeController(scenario.nominal, tuning.rotational(kind),  # type: ignore[arg-type]
                                scenario.limits.attitude_limits())
        loads = ExternalLoads(Ground(scenario.plant.g))
        state_in = [crefs[n] for n in STATE]
        ref_in = [crefs[n] for n in REFERENCE]
        target_out = [crefs[n] for n in TARGET]
        u_out = [crefs[n] for n in CONTROL_INPUTS]
        status_out = [crefs["ts_status"], crefs["rs_status"]]
        soft = companion.law.mpc.soft_state_names  # type: ignore[attr-defined]
        report_out = [crefs["ts_iterations"], crefs["ts_active_constraints"]]
        cost_out = [crefs["ts_cost"], *(crefs[f"ts_slack_{s}"] for s in soft)]
        plant_state = [prefs[n] for n in STATE]
        plant_in = [prefs[n] for n in (*CONTROL_INPUTS, *DISTURBANCE_INPUTS)]
        flight = Flight()
        target = None
        n_steps = round(duration_s / dt)
        for n in range(n_steps):
            t = n * dt
            state = get_real(plant, plant_state)
            k, j = divmod(n, steps)
            tick = j == 0
            reference = scenario.trajectory.sample(k * tuning.translational_period_s,
                                                   companion.offset_m)
            set_real(ctl, state_in, state)
            set_real(ctl, ref_in, np.concatenate((reference.position_m, reference.velocity_m_s,
                                                  [0.0])))
            ctl.doStep(currentCommunicationPoint=t, communicationStepSize=dt)
            commands = get_real(ctl, u_out)
            ts_status, rs_status = get_int(ctl, status_out)
            flight.rs_status.append(rs_status)
            if tick:
                flight.states.append(state)
                flight.fmu_targets.append(get_real(ctl, target_out))
                flight.ts_status.append(ts_status)
                output = companion.tick(k, state, state[None, :3])
                target = output.target
                flight.python_targets.append(target_row(target))
                d = output.diagnostics
                slack = dict(zip(d.softened, d.slack, strict=True))
                flight.python_reports.append((d.iterations, d.active_constraints, d.cost,
                                              *(slack.get(s, 0.0) for s in soft)))
                flight.fmu_reports.append((*get_int(ctl, report_out),
                                           *get_real(ctl, cost_out).tolist()))
            assert target is not None
            torques, _ = rs.step(state, target)
            flight.fmu_inputs.append(commands)
            flight.python_inputs.append(np.concatenate(([target.thrust_n], torques)))
            disturbance = scenario.disturbance_at(t + 0.5 * dt, None)
            if loads.touching(state):
                disturbance = loads.inputs(state, disturbance)[0]
            set_real(plant, plant_in, np.concatenate((commands, disturbance)))
            plant.doStep(currentCommunicationPoint=t, communicationStepSize=dt)
        return flight
    finally:
        for fmu in (ctl, plant):
            fmu.terminate()
            fmu.freeInstance()
        shutil.rmtree(workdir / "plant", ignore_errors=True)
        shutil.rmtree(workdir / "controller", ignore_errors=True)
