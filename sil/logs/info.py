"""What a flight log says: run, channels, faults and metrics (``sil info``, ``sil compare``).

Metrics are computed from the recorded time series (:func:`sil.logs.summary.flight_from_log`), never
stored: the same log gives the same numbers with any later version of the formulas.

Impulses
    Isolated from the trajectory: the log's run minus the same run flown again without the
    impulse (:mod:`sil.logs.impulses`), for lockstep logs; settling by the last exit from the
    band (:mod:`sil.logs.metrics`).
Effort
    RMS over ticks and UAVs of ``U1 - m g`` [N] (thrust spent beyond hover), and RMS of the
    commanded tilt ``sqrt(phi_ref^2 + theta_ref^2)`` [rad].
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from sil.logs.impulses import isolated_impulses, worst_over_uavs
from sil.logs.metrics import SettledError, settled_error
from sil.logs.reader import LogContents, read_log
from sil.logs.report import flight_metrics, formation_errors, formation_note, larger, measured
from sil.logs.summary import flight_from_contents
from sil.simulation.timeliness import (
    ON_TIME,
    OVERRUN_END,
    OVERRUN_TOTALS,
    TOTALS,
    RunTimeliness,
    run_timeliness,
)
from sil.wire.messages import RunEvent, Timing
from sil.wire.results import FlightResult
from sil.wire.runspec import RunSpec

__all__ = ["LogSummary", "run_metrics", "summarize_log"]

#: Events that are part of a normal flight, not faults (the physics of an autopilot's: its
#: SITL's first frame, its frame rate's changes, the pilot's scenario marker, its frame counts,
#: shown with the motors).
_NORMAL_KINDS = {"end", "armed", "disarmed", "connected", "takeoff", "ready", "flying", "landing",
                 "link_back", "failsafe_exit", "landed", "land_mode", "touchdown",
                 "autopilot_connected", "frame_rate", "scenario_start", "scenario_end",
                 "frame_counts", "clock", ON_TIME, TOTALS, OVERRUN_END, OVERRUN_TOTALS}


@dataclass
class LogSummary:
    """A log read back and summarised."""

    log: LogContents
    spec: RunSpec
    flight: FlightResult
    events: list[RunEvent]
    solve_times_us: list[np.ndarray]
    solve_ticks: list[np.ndarray]
    qp_times_us: list[np.ndarray] = field(default_factory=list)

    @property
    def lockstep(self) -> bool:
        """Whether the log was flown in lockstep (so re-flying it gives the same run)."""
        flown_by = self.log.metadata.get("run", {}).get("flown_by", "")
        return self.spec.realtime_factor is None and not flown_by

    @property
    def flown(self) -> str:
        """How the log was flown: lockstep, realtime, or by ``sil fly`` on the wall clock."""
        flown_by = self.log.metadata.get("run", {}).get("flown_by", "")
        if flown_by == "sil fly":
            return "sil fly (external vehicles, wall clock)"
        if flown_by:
            return flown_by
        if self.spec.realtime_factor is None:
            return "lockstep"
        return f"realtime x{self.spec.realtime_factor:g}"

    @property
    def controlled(self) -> bool:
        """Whether the log holds a controller's ticks (``uav/<i>/diag`` channels): a log of
        ``sil world --autopilot-physics`` has none, its vehicles fly their own autopilots."""
        return any(topic.startswith("/uav/") and topic.endswith("/diag")
                   for topic in self.log.channels)

    @property
    def faults(self) -> list[RunEvent]:
        """Recorded events that are not part of a normal flight (losses, refusals, failsafe)."""
        return [e for e in self.events if e.kind not in _NORMAL_KINDS
                and not (e.kind == "phase" and " ok" in e.text.split(":", 1)[0])]

    @property
    def timeliness(self) -> RunTimeliness | None:
        """A realtime run's late, held and skipped commands and overruns (None: lockstep)."""
        return run_timeliness(self.events)

    @property
    def duration_s(self) -> float:
        """Simulated time covered by the states."""
        t = self.flight.time_s
        return float(t[-1] + self.flight.tuning.translational_period_s) if len(t) else 0.0

    def uav_metrics(self) -> list[dict[str, Any]]:
        """Per UAV: the ``sil run`` summary, the wall time of the controller's tick (mean, p99)
        and of its QP solves (mean and p99 over the ticks that solved one; ``qp_ticks`` None
        and the times NaN when the log has no timing of that UAV)."""
        rows = flight_metrics(self.flight)
        qp_times = self.qp_times_us or [np.array([])] * len(rows)
        for row, times, qp in zip(rows, self.solve_times_us, qp_times, strict=True):
            row["mean_solve_us"] = float(np.mean(times)) if len(times) else math.nan
            row["p99_solve_us"] = float(np.percentile(times, 99)) if len(times) else math.nan
            solved = qp[qp > 0.0]
            # none timed (a log without timing channel, e.g. FMUs'): unknown, not 0
            row["qp_ticks"] = int(solved.size) if len(times) else None
            row["mean_qp_us"] = float(np.mean(solved)) if solved.size else math.nan
            row["p99_qp_us"] = float(np.percentile(solved, 99)) if solved.size else math.nan
        return rows


def summarize_log(path: str | Path, scenario_only: bool = True) -> LogSummary:
    """Read a flight log and everything :class:`LogSummary` needs.

    ``scenario_only``: for a ``sil fly`` log, the scenario phase only (see
    :func:`sil.logs.summary.flight_from_contents`).

    Raises
    ------
    sil.logs.reader.LogError
        Not a readable formation-sil flight log.
    """
    log = read_log(path)
    flight, _ = flight_from_contents(log, scenario_only)
    spec = RunSpec.from_json(log.metadata["spec"]["json"])
    n = spec.n_uavs
    events: list[RunEvent] = []
    times: list[list[float]] = [[] for _ in range(n)]
    qp_times: list[list[float]] = [[] for _ in range(n)]
    ticks: list[list[int]] = [[] for _ in range(n)]
    timing_topics = [f"uav/{i}/timing" for i in range(1, n + 1)]
    for message in log.messages(["event", *timing_topics]):
        if message.topic == "/event":
            events.append(RunEvent.FromString(message.data))
        else:
            timing = Timing.FromString(message.data)
            if 1 <= timing.uav <= n:
                times[timing.uav - 1].append(timing.solve_time_us)
                qp_times[timing.uav - 1].append(timing.qp_time_us)
                ticks[timing.uav - 1].append(timing.tick)
    return LogSummary(log, spec, flight, events, [np.array(t) for t in times],
                      [np.array(k, dtype=int) for k in ticks], [np.array(q) for q in qp_times])


def run_metrics(summary: LogSummary, isolate: bool = True) -> dict[str, Any]:
    """One column of ``sil compare``: the formation's metrics over all its UAVs, and, with
    ``isolate`` and a lockstep log, every impulse's isolated effect (:mod:`sil.logs.impulses`:
    the scenario is flown again without each impulse)."""
    flight = summary.flight
    rows = summary.uav_metrics()
    hover = flight.scenario.plant.hover_thrust_n
    known = measured(flight)  # a lost UAV's ticks after its loss are not counted
    own = slice(None) if known.all() else known
    thrust = flight.targets[:, :, 6][own]
    tilt = np.hypot(flight.targets[:, :, 0], flight.targets[:, :, 1])[own]
    formation = formation_errors(flight)
    all_times = np.concatenate(summary.solve_times_us) if summary.solve_times_us else np.array([])
    qp = (np.concatenate(summary.qp_times_us) if summary.qp_times_us else np.array([]))
    qp = qp[qp > 0.0]
    impulses: list[dict[str, Any]] = []
    if isolate and summary.lockstep and flight.completed:
        impulses = [{**entry, "worst": worst_over_uavs(entry)}
                    for entry in isolated_impulses(flight, summary.spec)]
    return {
        "log": str(summary.log.path),
        "controller": summary.spec.controller,
        "tuning": summary.spec.tuning,
        "scenario": flight.scenario.name,
        "uavs": summary.spec.n_uavs,
        "flown": summary.flown,
        "duration_s": summary.duration_s,
        "completed": flight.completed,
        "rms_tracking_m": _rms([r["rms_tracking_m"] for r in rows]),
        "max_tracking_m": _largest(flight.tracking_error()),
        "rms_formation_m": _rms([r["rms_formation_m"] for r in rows]),
        "max_formation_m": _largest(formation),
        "formation_settled": _formation_settled(flight.time_s, formation).as_dict(),
        "formation_note": formation_note(flight.scenario),
        "peak_tilt_rad": max((max(r["peak_roll_rad"], r["peak_pitch_rad"]) for r in rows),
                             default=0.0),
        "peak_thrust_n": larger(*(r["peak_thrust_n"] for r in rows)),
        "peak_u2_u3_n": larger(*(v for r in rows for v in (r["peak_u2"], r["peak_u3"]))),
        "rms_thrust_effort_n": float(np.sqrt(np.mean((thrust - hover) ** 2))) if thrust.size
        else 0.0,
        "rms_tilt_command_rad": float(np.sqrt(np.mean(tilt**2))) if tilt.size else 0.0,
        "peak_speed_m_s": max((r["speed"]["peak"] for r in rows), default=0.0),
        "speed_time_above_s": max((r["speed"]["time_above_s"] for r in rows), default=0.0),
        "bound_samples": rows[0]["bound_samples"] if rows else "",
        "speed_excess_m": max((r["speed"]["violation_integral"] for r in rows), default=0.0),
        "peak_rate_rad_s": max((r["roll_pitch_rate"]["peak"] for r in rows), default=0.0),
        "rate_time_above_s": max((r["roll_pitch_rate"]["time_above_s"] for r in rows),
                                 default=0.0),
        "softened_ticks": int(sum(r["softened_ticks"] for r in rows)),
        "attitude_softened_steps": int(sum(r["attitude_softened_steps"] for r in rows)),
        "qp_failures": int(sum(r["qp_failures"] for r in rows)),
        "mean_solve_us": float(np.mean(all_times)) if all_times.size else math.nan,
        "p99_solve_us": float(np.percentile(all_times, 99)) if all_times.size else math.nan,
        "mean_qp_us": float(np.mean(qp)) if qp.size else math.nan,
        "p99_qp_us": float(np.percentile(qp, 99)) if qp.size else math.nan,
        "impulses": impulses,
        "faults": len(summary.faults),
    }


def _formation_settled(time_s: np.ndarray, formation: np.ndarray) -> SettledError:
    """The formation's :func:`settled_error` over its UAVs, after a loss over those measured to
    the end (with none of them, over the ticks where every one was)."""
    known = np.isfinite(formation)
    if known.all():
        return settled_error(time_s, formation)
    kept = known.all(axis=0)
    if kept.any():
        return settled_error(time_s, formation[:, kept])
    whole = known.all(axis=1)
    return settled_error(time_s[whole], formation[whole])


def _largest(values: np.ndarray) -> float:
    """The largest known (not NaN) of ``values``; 0 for none, NaN when none is known."""
    if not values.size:
        return 0.0
    known = values[~np.isnan(values)]
    return float(known.max()) if known.size else math.nan


def _rms(values: list[float]) -> float:
    return float(np.sqrt(np.mean(np.square(values)))) if values else 0.0
