"""One flight of a robustness study: a sample's uncertainty, one controller, its row of metrics.

Definition
----------
:func:`fly_sample` flies ``load_case(case).with_uncertainty(sample's spec)`` in one process with
:func:`~sil.simulation.closed_loop.fly_in_process`, no log, and reduces the
:class:`~sil.wire.results.FlightResult` to one row (:data:`COLUMNS`):

- **Who flies**: a vehicle counts from the start to the tick it crashed (included); after it
  its state is frozen (disarmed, out of the flight) and it counts no more.  Every error and the
  separation are taken over the vehicles flying at each tick.
- **After the transient**: ticks with ``t >= TRANSIENT_S`` (5 s).  Case 2 starts its vehicles
  0.1 m off their formation places; flown without uncertainty, each of IMPC, RMPC and SMC
  brings the formation error below 5 mm by 5 s (0.004 m at most after it, the SMC), so what
  remains after 5 s is the uncertainty's doing.  ``rms_tracking_m``, ``max_tracking_m``,
  ``rms_formation_m`` and ``max_formation_m`` are over those ticks and the flying vehicles
  (RMS: over ticks x vehicles); NaN when the flight ends before the transient does.
  ``rms_tracking_whole_m``, ``rms_formation_whole_m`` and ``max_formation_whole_m`` are the
  same over the whole flight.
- **Bounds** (worst vehicle): ``peak_speed_m_s`` the largest ``|vx|, |vy|, |vz|`` and
  ``peak_rate_rad_s`` the largest ``|phi_dot|, |theta_dot|`` at the attitude-loop rate
  (``state_peaks``); ``speed_time_above_s``, ``speed_excess_m``, ``rate_time_above_s`` and
  ``rate_excess_rad`` the largest over vehicles of each one's sum over the flight of
  ``bound_excess`` (time above the bound, integral of the excess); the bounds themselves are
  ``speed_bound_m_s`` and ``rate_bound_rad_s`` (the scenario's limits).
- **Counts** (sum over vehicles): ``softened_ticks`` (TS ticks whose velocity bounds were
  softened), ``qp_failures`` (TS QPs not solved), ``attitude_qp_failures``; ``crashed`` the
  vehicles lost.
- **Separation**: ``min_separation_m``, the smallest distance between the centres of two
  vehicles both flying, over every tick (NaN with one vehicle).
- **Success**: completed, no vehicle crashed, ``min_separation_m >= collision distance`` (two
  vehicle radii, :func:`sil.simulation.envelope.collision_distance_m`; not judged with one
  vehicle) and ``max_formation_m <= FORMATION_BOUND_M`` (not judged when the flight ends before the
  transient).

A crash is a result (a row).  An exception inside the flight (a bug, or a draw the flight
refuses) is a row too, ``stop_reason`` ``"error: ..."`` and ``success`` False: one sample never
stops a study.  ``spec`` (the sample's ``[uncertainty]`` table as JSON) with ``study.json`` is
what :func:`refly` needs to fly the sample again with a full log.
"""

from __future__ import annotations

import json
import math
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from sil.simulation.envelope import collision_distance_m
from sil.study.robustness_spec import StudyError, StudySpec, load_study

__all__ = ["COLUMNS", "FORMATION_BOUND_M", "TRANSIENT_S", "columns",
           "error_row", "flight_metrics", "fly_sample", "refly"]

#: The formation's transient [s]: Case 2's vehicles start 0.1 m off their places, and each
#: controller brings the formation error below 5 mm by then when flown without uncertainty.
TRANSIENT_S = 5.0
#: The largest formation error after the transient of a successful flight [m]: ArduCopter's
#: position-hold error on GPS (0.5 m, ``sil.mavlink.separation.HOLD_ERROR_M``): a formation
#: held as well as a GPS position hold holds a point.
FORMATION_BOUND_M = 0.5

#: Every column of a row but the ``vary.<KEY>`` ones (which follow ``seed``), with its type.
COLUMNS: dict[str, type] = {
    "sample": int, "controller": str, "seed": int,
    "completed": bool, "crashed": int, "stop_reason": str, "flown_s": float,
    "rms_tracking_m": float, "max_tracking_m": float,
    "rms_formation_m": float, "max_formation_m": float,
    "rms_tracking_whole_m": float, "rms_formation_whole_m": float,
    "max_formation_whole_m": float,
    "peak_speed_m_s": float, "speed_time_above_s": float, "speed_excess_m": float,
    "peak_rate_rad_s": float, "rate_time_above_s": float, "rate_excess_rad": float,
    "speed_bound_m_s": float, "rate_bound_rad_s": float,
    "softened_ticks": int, "qp_failures": int, "attitude_qp_failures": int,
    "min_separation_m": float, "success": bool, "spec": str,
}
_FIRST = ("sample", "controller", "seed")


def columns(study: StudySpec) -> dict[str, type]:
    """A study's columns in order, with their types (a varied integer key is an int)."""
    out = {name: COLUMNS[name] for name in _FIRST}
    out.update({v.column: int if v.integer else float for v in study.vary})
    out.update({k: t for k, t in COLUMNS.items() if k not in _FIRST})
    return out


def _head(study: StudySpec, sample: int, controller: str) -> dict[str, Any]:
    """The columns that say which flight a row is (valid even if the flight failed)."""
    table = study.sample_mapping(sample)
    return {"sample": sample, "controller": controller, "seed": table["seed"],
            **study.sample_draws(sample),
            "spec": json.dumps(table, sort_keys=True, separators=(",", ":"))}


def error_row(study: StudySpec, sample: int, controller: str, error: BaseException) -> dict:
    """The row of a flight that raised ``error``: no metrics, ``success`` False."""
    text = " ".join(f"{type(error).__name__}: {error}".split())[:300]
    row: dict[str, Any] = {name: math.nan for name, kind in COLUMNS.items() if kind is float}
    row.update({name: 0 for name, kind in COLUMNS.items() if kind is int})
    row.update(_head(study, sample, controller), completed=False, stop_reason=f"error: {text}",
               success=False, flown_s=0.0)
    return {name: row[name] for name in columns(study)}


def fly_sample(study: StudySpec, sample: int, controller: str,
               fmu_path: Path | None = None) -> dict[str, Any]:
    """Fly sample ``sample`` with ``controller``; its row (never raises for a flight's error).

    Parameters
    ----------
    study : StudySpec
    sample : int
        ``0 <= sample < study.samples``.
    controller : str
        One of ``study.controllers``.
    fmu_path : Path, optional
        The plant FMU (built on first use when omitted).

    Returns
    -------
    dict
        The row, keys in the order of :func:`columns`.
    """
    from controller.tunings import get_tuning
    from sil.experiment.scenario_files import load_case
    from sil.simulation.closed_loop import fly_in_process

    try:
        scenario = load_case(study.case).with_uncertainty(study.sample_spec(sample))
        result = fly_in_process(scenario, get_tuning(study.tuning), study.n_uavs,
                                controller,  # type: ignore[arg-type]
                                fmu_path=fmu_path, duration_s=study.duration_s)
        metrics = flight_metrics(result)
    except Exception as exc:  # a bug or a refused draw is a row, never the study's end
        return error_row(study, sample, controller, exc)
    row = {**_head(study, sample, controller), **metrics}
    return {name: row[name] for name in columns(study)}


def _flying(states: np.ndarray, crashed: Sequence[int]) -> np.ndarray:
    """``(K, N)``: whether each vehicle flies at each tick (a crashed one up to its frozen
    state's first tick, included)."""
    flying = np.ones(states.shape[:2], dtype=bool)
    for uav in crashed:
        i = uav - 1
        moving = np.flatnonzero(np.any(states[:, i] != states[-1, i], axis=1))
        frozen_from = int(moving[-1]) + 1 if moving.size else 0
        flying[frozen_from + 1:, i] = False
    return flying


def _rms(values: np.ndarray) -> float:
    return float(np.sqrt(np.mean(values**2))) if values.size else math.nan


def _max(values: np.ndarray) -> float:
    return float(values.max()) if values.size else math.nan


def _min_separation(positions: np.ndarray, flying: np.ndarray) -> float:
    n = positions.shape[1]
    if n < 2 or not len(positions):
        return math.nan
    i, j = np.triu_indices(n, 1)
    distance = np.linalg.norm(positions[:, i] - positions[:, j], axis=2)
    both = flying[:, i] & flying[:, j]
    return float(distance[both].min()) if both.any() else math.nan


def flight_metrics(result: Any) -> dict[str, Any]:
    """The metrics of a :class:`~sil.wire.results.FlightResult` (the module's definitions)."""
    limits = result.scenario.limits
    states = result.states
    flying = _flying(states, sorted(result.crashed))
    after = flying & (result.time_s >= TRANSIENT_S)[:, None]
    tracking, formation = result.tracking_error(), result.formation_error()
    peaks = result.state_peaks if result.state_peaks is not None else np.zeros((0, 1, 5))
    excess = result.bound_excess if result.bound_excess is not None else np.zeros((0, 1, 4))
    per_uav = excess.sum(axis=0) if len(excess) else np.zeros((1, 4))
    separation = _min_separation(states[:, :, :3], flying)
    max_formation = _max(formation[after])
    crashed = len(result.crashed)
    success = (result.completed and crashed == 0
               and (math.isnan(separation)
                    or separation >= collision_distance_m(result.scenario.plant))
               and (math.isnan(max_formation) or max_formation <= FORMATION_BOUND_M))
    return {
        "completed": bool(result.completed), "crashed": crashed,
        "stop_reason": " ".join(result.stop_reason.split()),
        "flown_s": float(len(result.time_s) * result.tuning.translational_period_s),
        "rms_tracking_m": _rms(tracking[after]), "max_tracking_m": _max(tracking[after]),
        "rms_formation_m": _rms(formation[after]), "max_formation_m": max_formation,
        "rms_tracking_whole_m": _rms(tracking[flying]),
        "rms_formation_whole_m": _rms(formation[flying]),
        "max_formation_whole_m": _max(formation[flying]),
        "peak_speed_m_s": float(peaks[..., :3].max()) if peaks.size else math.nan,
        "speed_time_above_s": float(per_uav[:, 0].max()),
        "speed_excess_m": float(per_uav[:, 1].max()),
        "peak_rate_rad_s": float(peaks[..., 3:5].max()) if peaks.size else math.nan,
        "rate_time_above_s": float(per_uav[:, 2].max()),
        "rate_excess_rad": float(per_uav[:, 3].max()),
        "speed_bound_m_s": float(limits.velocity_max_m_s),
        "rate_bound_rad_s": float(limits.roll_pitch_rate_max_rad_s),
        "softened_ticks": int(result.softened_ticks().sum()),
        "qp_failures": int(result.qp_failures().sum()),
        "attitude_qp_failures": int(result.attitude_qp_failures),
        "min_separation_m": separation, "success": bool(success),
    }


# ---------------------------------------------------------------- refly
def refly(directory: Path, sample: int, controller: str, log_path: Path,
          command_line: Sequence[str] = ()) -> int:
    """Fly a study's sample again in one process with a full MCAP log (as ``sil run
    --inprocess`` logs: :func:`sil.processes.runs.run_inprocess`), print its summary and where
    the log is.

    The log's run spec holds the sample's ``[uncertainty]`` table (``sil info`` shows it).

    Parameters
    ----------
    directory : Path
        The study's directory (its ``study.json``).
    sample : int
    controller : str
    log_path : Path
        Where to write the log (checked by the caller).
    command_line : sequence of str
        Recorded in the log's metadata.

    Returns
    -------
    int
        The summary's status (0: completed without a crash).

    Raises
    ------
    StudyError
        Not a study directory, or a sample or controller the study does not have.
    """
    from sil.logs.metadata import run_metadata
    from sil.processes.runs import RunOptions, run_inprocess
    from sil.wire.runspec import RunSpec

    study, _ = load_study(directory)
    if not 0 <= sample < study.samples:
        raise StudyError(f"sample {sample}: the study has samples 0 .. {study.samples - 1}")
    if controller not in study.controllers:
        raise StudyError(f"controller {controller!r}: the study flies "
                         f"{', '.join(study.controllers)}")
    spec = RunSpec.create(case=study.case, n_uavs=study.n_uavs, controller=controller,
                          tuning=study.tuning, solver="active-set",
                          run_id=f"study-sample{sample}-{controller}",
                          duration_s=study.duration_s,
                          uncertainty=study.sample_mapping(sample))
    metadata = run_metadata(list(command_line) or ["sil", "study", "refly", str(directory),
                                                   str(sample), controller])
    metadata["study"] = {"directory": str(directory), "sample": str(sample),
                         "controller": controller,
                         "spec": json.dumps(study.sample_mapping(sample), sort_keys=True)}
    status = run_inprocess(spec, log_path, metadata, RunOptions())
    print(f"sil study refly: sample {sample} {controller} logged to {log_path}", file=sys.stderr)
    return status
