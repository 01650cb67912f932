"""Fly a formation's SSP system (``sil fmu export-system``) and record it as a run.

:func:`fly_system` steps the archive's FMUs with our master, :class:`fmu.ssp_master.
SystemMaster` (Gauss-Seidel in the element order: the library's loop; or Jacobi), or has OSP
libcosim run them (:class:`~sil.simulation.system_libcosim.LibcosimMaster`, Jacobi), and
records what a run records (:class:`~sil.wire.results.FlightResult`), from the FMUs' own
variables: at each TS tick every plant's state and its reference (the scenario FMU's), the
controller's attitude target, its QP's status, iterations, active rows, cost and slacks, and
over the period's attitude-loop steps the peak of what each plant flew (``|U1..U4|``), its
state peaks and bound excess (:func:`~sil.simulation.fleet.measure_bounds`) and the RS's
softened and failed steps.  Given a ``sink``, each tick's publications are the messages of a
run (clock, state, diag, heartbeat, attitude target, inputs: the payloads of
:mod:`sil.wire.protocol`) so that the log reads like one (``sil info``); no ``timing``
channel: the FMUs do not time themselves.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from controller.contract import TickDiagnostics
from controller.dense_qp import FAILED, SOFTENED
from fmu.controller_fmu import STATE_NAMES
from fmu.ssp import SystemStructure
from fmu.ssp_master import SystemMaster
from interfaces.types import AttitudeTarget
from sil.simulation.fleet import BOUNDED_STATES, CONTROL_INPUTS, measure_bounds, state_bounds
from sil.simulation.system_export import (
    SCENARIO_NAME,
    SPEC_RESOURCE,
    controller_name,
    plant_name,
)
from sil.simulation.system_libcosim import LibcosimMaster
from sil.wire.protocol import (
    CompanionLink,
    clock_payload,
    diagnostics_payload,
    event_payload,
    inputs_payload,
    state_payload,
)
from sil.wire.results import TARGET_FIELDS, CompanionOutput, FlightResult
from sil.wire.runspec import RunSpec
from sil.wire.topics import Publication, uav_topic

__all__ = ["SystemFlight", "flown_ticks", "fly_system", "read_system_spec", "status_name"]

_STATE = tuple(name for name, _, _ in STATE_NAMES)
_TARGET = ("target_roll", "target_pitch", "target_yaw", "target_roll_rate",
           "target_pitch_rate", "target_yaw_rate", "target_thrust")
_DIAG = ("ts_status", "ts_iterations", "ts_active_constraints", "ts_cost", "u_c_x", "u_c_y",
         "u_c_z")
#: The library's words for the statuses (controller/mpc.py, the active-set kernel's).
_STATUS = {0: "unconstrained", 1: "solved", 2: "softened",
           3: "failed: primal infeasible; saturated", -1: "failed: bad input; held"}

Sink = Callable[[int, list[Publication]], None]
#: What steps a system: our master or libcosim.
Master = SystemMaster | LibcosimMaster


def status_name(code: int) -> str:
    """The library's status word (:class:`~controller.contract.TickDiagnostics`) of a QP status
    output of the controller FMU."""
    return _STATUS.get(code, f"failed: status {code}")


def read_system_spec(path: Path) -> RunSpec:
    """The run configuration an exported system carries (``resources/formation-sil.json``).

    Raises
    ------
    ValueError
        The archive has none, or not a valid one (one line).
    """
    import zipfile

    try:
        with zipfile.ZipFile(path) as archive:
            text = archive.read(SPEC_RESOURCE).decode()
    except KeyError:
        raise ValueError(f"{path}: no {SPEC_RESOURCE}: not a system of sil fmu export-system"
                         ) from None
    except (OSError, zipfile.BadZipFile, UnicodeDecodeError) as exc:
        raise ValueError(f"{path}: not an SSP archive ({exc})") from None
    try:
        return RunSpec.from_json(text)
    except (TypeError, ValueError, KeyError, RecursionError) as exc:
        raise ValueError(f"{path}: {SPEC_RESOURCE} is not a run configuration "
                         f"({str(exc).splitlines()[0] if str(exc) else type(exc).__name__})"
                         ) from None


def flown_ticks(system: SystemStructure, period_s: float, duration_s: float | None) -> int:
    """The TS ticks a flight of ``duration_s`` (default: to the system's stop time) has.

    Raises
    ------
    ValueError
        A duration shorter than one TS period or longer than the system's (one line).
    """
    stop = system.stop_time_s if duration_s is None else duration_s
    if not period_s <= stop <= system.stop_time_s * (1 + 1e-12):
        raise ValueError(f"--duration {stop:g} s is not within one TS period ({period_s:g} s) "
                         f"and the system's {system.stop_time_s:g} s")
    return int(np.floor(stop / period_s + 1e-9))


@dataclass
class SystemFlight:
    """A flown system: the run's :class:`FlightResult` and every plant's state at every
    communication point (``(n_steps + 1, N, 12)``: the system's step, ``T_R`` or a fraction of
    it)."""

    result: FlightResult
    step_states: np.ndarray


def _slack_names(master: Master, uav: int) -> list[str]:
    """The controller FMU's slack outputs (one per constrained TS state)."""
    return [name for name in master.variable_names(controller_name(uav))
            if name.startswith("ts_slack_")]


def fly_system(path: Path, order: str = "gauss-seidel", sink: Sink | None = None,
               duration_s: float | None = None, substeps: int | None = None,
               engine: str = "fmpy") -> SystemFlight:
    """Fly the exported system at ``path`` and record it as a run.

    Parameters
    ----------
    path : Path
        An ``.ssp`` of ``sil fmu export-system``.
    order : {"gauss-seidel", "jacobi"}
        :mod:`fmu.ssp_master`.
    sink : callable, optional
        ``sink(tick, publications)`` after each TS tick, then once with the ``end`` event.
    duration_s : float, optional
        Shorter than the system's stop time (default: all of it).
    substeps : int, optional
        Communication steps per ``T_R`` (default: the system's step).  Gauss-Seidel flies the
        same bits at every division (the plants fly each command for the whole period, their
        RK4 steps are the same); Jacobi's delay is one communication step.
    engine : {"fmpy", "libcosim"}
        Our master (:class:`fmu.ssp_master.SystemMaster`) or OSP libcosim
        (:class:`~sil.simulation.system_libcosim.LibcosimMaster`: Jacobi only).

    Returns
    -------
    SystemFlight

    Raises
    ------
    ValueError
        Not a system of ``sil fmu export-system`` (:func:`read_system_spec`), an unknown
        engine, or libcosim asked for Gauss-Seidel.
    fmu.ssp.SspError, fmu.ssp_master.SystemRunError
        An unreadable archive, an FMU that fails.
    """
    spec = read_system_spec(path)
    scenario, tuning = spec.scenario(), spec.tuning_object()
    n, m = spec.n_uavs, tuning.attitude_steps_per_tick
    t_t, t_r = tuning.translational_period_s, tuning.attitude_period_s
    step = None if substeps is None else t_r / substeps
    with _master(path, order, step, engine) as master:
        n_ticks = flown_ticks(master.system, t_t, duration_s)
        k_sub = round(t_r / master.step_size_s)  # communication steps per period T_R
        states = np.zeros((n_ticks, n, 12))
        step_states = np.zeros((n_ticks * m * k_sub + 1, n, 12))
        refs = np.zeros((n_ticks, n, 3))
        targets = np.zeros((n_ticks, n, len(TARGET_FIELDS)))
        peaks = np.zeros((n_ticks, n, 4))
        state_peaks = np.zeros((n_ticks, n, 5))
        bound_excess = np.zeros((n_ticks, n, 4))
        softened = np.zeros((n_ticks, n), dtype=int)
        failures = np.zeros(n, dtype=int)
        diagnostics: list[list[TickDiagnostics]] = []
        links = [CompanionLink(i, scenario.nominal.max_thrust_n, t_t) for i in range(1, n + 1)]
        bounds, per_state = state_bounds(scenario.limits)
        slack_names = [_slack_names(master, i) for i in range(1, n + 1)]
        samples = np.zeros((m, n, len(BOUNDED_STATES)))
        flown = np.zeros((m * k_sub, n, 4))  # what each plant flew, per communication step
        for i in range(n):
            step_states[0, i] = master.get(plant_name(i + 1), _STATE)
        for k in range(n_ticks):
            t = k * t_t
            first = k * m * k_sub
            states[k] = step_states[first]
            publications = [Publication("clock", clock_payload(k, t))]
            publications += [Publication(uav_topic(i + 1, "state"), state_payload(
                k, t, i + 1, states[k, i], False, False)) for i in range(n)]
            for i in range(n):
                refs[k, i] = master.get(SCENARIO_NAME, [f"uav{i + 1}_{a}_r" for a in "xyz"])
            row: list[TickDiagnostics] = []
            for j in range(m * k_sub):
                master.step()
                for i in range(n):
                    step_states[first + j + 1, i] = master.get(plant_name(i + 1), _STATE)
                    flown[j, i] = master.fed(plant_name(i + 1), CONTROL_INPUTS)
                    if j == 0:  # the TS ticked in this step: its outputs hold until the next
                        row.append(_tick_outputs(master, i + 1, k, t, slack_names[i], refs[k, i],
                                                 targets[k, i], links[i], publications,
                                                 sink is not None,
                                                 scenario.nominal.max_thrust_n))
                if (j + 1) % k_sub == 0:  # the end of an attitude-loop period: its sample
                    for i in range(n):
                        rs = int(master.get(controller_name(i + 1), ["rs_status"])[0])
                        softened[k, i] += rs == SOFTENED
                        failures[i] += rs == FAILED
                    samples[j // k_sub] = np.abs(step_states[first + j + 1][:, BOUNDED_STATES])
            diagnostics.append(row)
            peaks[k] = np.abs(flown).max(axis=0)
            measure_bounds(samples, bounds, per_state, t_r, state_peaks[k], bound_excess[k])
            if sink is not None:
                publications += [Publication(uav_topic(i + 1, "inputs"), inputs_payload(
                    k, i + 1, peaks[k, i], int(failures[i]), False, int(softened[k, i]), {},
                    state_peaks[k, i], bound_excess[k, i], m)) for i in range(n)]
                sink(k, publications)
        if sink is not None:
            sink(n_ticks, [Publication("event", event_payload(n_ticks * t_t, "end",
                                                              "completed"))])
    result = FlightResult(
        scenario, tuning, spec.controller, np.arange(n_ticks) * t_t, states, refs, targets,
        peaks, diagnostics, attitude_qp_failures=int(failures.sum()), state_peaks=state_peaks,
        attitude_softened=softened, bound_excess=bound_excess,
    )
    return SystemFlight(result, step_states)


def _master(path: Path, order: str, step_size_s: float | None,
            engine: str) -> Master:
    if engine == "fmpy":
        return SystemMaster(path, order, step_size_s)
    if engine != "libcosim":
        raise ValueError(f"engine {engine!r}: choose fmpy or libcosim")
    if order != "jacobi":
        raise ValueError("libcosim's fixed-step algorithm is Jacobi: --order jacobi")
    return LibcosimMaster(path, step_size_s)


def _tick_outputs(master: Master, uav: int, k: int, t: float, slack_names: list[str],
                  reference: np.ndarray, target_row: np.ndarray, link: CompanionLink,
                  publications: list[Publication], publish: bool,
                  max_thrust_n: float) -> TickDiagnostics:
    """Read UAV ``uav``'s TS tick from its controller FMU (into ``target_row``); with
    ``publish``, append its diag, heartbeat and attitude-target messages."""
    name = controller_name(uav)
    target_row[:] = master.get(name, _TARGET)
    status, iterations, active, cost, *u_c = master.get(name, _DIAG)
    slacks = master.get(name, slack_names)
    soft = [(s.removeprefix("ts_slack_"), v) for s, v in zip(slack_names, slacks, strict=True)
            if v > 0.0]
    code = int(status)
    diagnostics = TickDiagnostics(status_name(code), code in (0, 1, 2), int(iterations),
                                  int(active), cost, tuple(s for s, _ in soft),
                                  tuple(v for _, v in soft))
    if publish:
        target = AttitudeTarget(*(float(v) for v in target_row), max_thrust_n=max_thrust_n)
        output = CompanionOutput(target, diagnostics, reference, np.array(u_c))
        publications.append(Publication(uav_topic(uav, "diag"),
                                        diagnostics_payload(k, uav, output)))
        heartbeat = link.heartbeat(k)
        if heartbeat is not None:
            publications.append(Publication(uav_topic(uav, "heartbeat"), heartbeat))
        publications.append(Publication(uav_topic(uav, "attitude_target"),
                                        link.attitude_target(k, t, target)))
    return diagnostics
