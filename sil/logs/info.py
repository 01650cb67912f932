"""What a flight log says: run, channels, faults and metrics (``sil info``, ``sil compare``).

Metrics are computed from the recorded time series (:func:`sil.logs.summary.flight_from_log`), never
stored: the same log gives the same numbers with any later version of the formulas.

Settling after an impulse
    ``e(t)`` is the largest tracking error over the UAVs.  Its baseline is the median of
    ``e`` over the 2 s before the impulse starts, its peak the maximum over the window from
    the impulse start to 10 s later (or to the next impulse, or the end of the flight).  The
    settling time is the time from the impulse start until ``e``, after its peak, is first back
    within ``baseline + max(0.05 m, 10 % of (peak - baseline))`` (``None`` if not within the
    window).  First return rather than "stays within": the reference's own corners (Case 2
    turns 2 s after its 33 s impulse) would otherwise be counted as the impulse's.
Effort
    RMS over ticks and UAVs of ``U1 - m g`` [N] (thrust spent beyond hover), and RMS of the
    commanded tilt ``sqrt(phi_ref^2 + theta_ref^2)`` [rad].
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from sil.logs.reader import LogContents, read_log
from sil.logs.report import flight_metrics
from sil.logs.summary import flight_from_contents
from sil.run.closed_loop import FlightResult
from sil.run.messages import RunEvent, Timing
from sil.run.runspec import RunSpec

__all__ = ["LogSummary", "Settling", "run_metrics", "settling_times", "summarize_log"]

_BASELINE_S = 2.0
_WINDOW_S = 10.0
_BAND_M = 0.05
_BAND_FRACTION = 0.1
#: Events that are part of a normal flight, not faults.
_NORMAL_KINDS = {"end", "armed", "disarmed", "connected", "takeoff", "ready", "flying", "landing",
                 "link_back", "failsafe_exit"}


@dataclass(frozen=True)
class Settling:
    """The formation's response to one impulse."""

    start_s: float
    peak_error_m: float
    baseline_m: float
    settling_time_s: float | None  # None: not settled before the window ended


@dataclass
class LogSummary:
    """A log read back and summarised."""

    log: LogContents
    spec: RunSpec
    flight: FlightResult
    events: list[RunEvent]
    solve_times_us: list[np.ndarray]
    solve_ticks: list[np.ndarray]

    @property
    def faults(self) -> list[RunEvent]:
        """Recorded events that are not part of a normal flight (losses, refusals, failsafe)."""
        return [e for e in self.events if e.kind not in _NORMAL_KINDS]

    @property
    def duration_s(self) -> float:
        """Simulated time covered by the states."""
        t = self.flight.time_s
        return float(t[-1] + self.flight.tuning.translational_period_s) if len(t) else 0.0

    def uav_metrics(self) -> list[dict[str, float]]:
        """Per UAV: the ``sil run`` summary plus mean and p99 TS+companion solve time."""
        rows = flight_metrics(self.flight)
        for row, times in zip(rows, self.solve_times_us, strict=True):
            row["mean_solve_us"] = float(np.mean(times)) if len(times) else math.nan
            row["p99_solve_us"] = float(np.percentile(times, 99)) if len(times) else math.nan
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
    ticks: list[list[int]] = [[] for _ in range(n)]
    timing_topics = [f"uav/{i}/timing" for i in range(1, n + 1)]
    for message in log.messages(["event", *timing_topics]):
        if message.topic == "/event":
            events.append(RunEvent.FromString(message.data))
        else:
            timing = Timing.FromString(message.data)
            if 1 <= timing.uav <= n:
                times[timing.uav - 1].append(timing.solve_time_us)
                ticks[timing.uav - 1].append(timing.tick)
    return LogSummary(log, spec, flight, events, [np.array(t) for t in times],
                      [np.array(k, dtype=int) for k in ticks])


def settling_times(flight: FlightResult) -> list[Settling]:
    """The formation's settling after each of the scenario's impulses (module docstring)."""
    t = flight.time_s
    if not len(t):
        return []
    error = flight.tracking_error().max(axis=1)
    starts = sorted(impulse.start_s for impulse in flight.scenario.impulses)
    out = []
    for k, start in enumerate(starts):
        end = min(starts[k + 1] if k + 1 < len(starts) else math.inf, start + _WINDOW_S)
        window = (t >= start) & (t < end)
        if not window.any():
            continue
        before = (t >= start - _BASELINE_S) & (t < start)
        baseline = float(np.median(error[before])) if before.any() else 0.0
        e = error[window]
        peak = float(e.max())
        band = baseline + max(_BAND_M, _BAND_FRACTION * (peak - baseline))
        after_peak = np.flatnonzero(e[int(np.argmax(e)):] <= band)
        settled = (
            float(t[window][int(np.argmax(e)) + after_peak[0]] - start) if len(after_peak)
            else None
        )
        out.append(Settling(start, peak, baseline, settled))
    return out


def run_metrics(summary: LogSummary) -> dict[str, Any]:
    """One row of ``sil compare``: the formation's metrics over all its UAVs."""
    flight = summary.flight
    rows = summary.uav_metrics()
    hover = flight.scenario.plant.hover_thrust_n
    thrust = flight.targets[:, :, 6]
    tilt = np.hypot(flight.targets[:, :, 0], flight.targets[:, :, 1])
    all_times = np.concatenate(summary.solve_times_us) if summary.solve_times_us else np.array([])
    return {
        "log": str(summary.log.path),
        "controller": summary.spec.controller,
        "tuning": summary.spec.tuning,
        "scenario": flight.scenario.name,
        "uavs": summary.spec.n_uavs,
        "duration_s": summary.duration_s,
        "completed": flight.completed,
        "rms_tracking_m": _rms([r["rms_tracking_m"] for r in rows]),
        "max_tracking_m": float(flight.tracking_error().max()) if len(flight.time_s) else 0.0,
        "rms_formation_m": _rms([r["rms_formation_m"] for r in rows]),
        "peak_tilt_rad": max((max(r["peak_roll_rad"], r["peak_pitch_rad"]) for r in rows),
                             default=0.0),
        "peak_thrust_n": max((r["peak_thrust_n"] for r in rows), default=0.0),
        "peak_torque": max((max(r["peak_u2"], r["peak_u3"]) for r in rows), default=0.0),
        "rms_thrust_effort_n": float(np.sqrt(np.mean((thrust - hover) ** 2))) if thrust.size
        else 0.0,
        "rms_tilt_command_rad": float(np.sqrt(np.mean(tilt**2))) if tilt.size else 0.0,
        "qp_failures": int(sum(r["qp_failures"] for r in rows)),
        "mean_solve_us": float(np.mean(all_times)) if all_times.size else math.nan,
        "p99_solve_us": float(np.percentile(all_times, 99)) if all_times.size else math.nan,
        "settling": [
            {"impulse_s": s.start_s, "peak_error_m": s.peak_error_m,
             "settling_time_s": s.settling_time_s}
            for s in settling_times(flight)
        ],
        "faults": len(summary.faults),
    }


def _rms(values: list[float]) -> float:
    return float(np.sqrt(np.mean(np.square(values)))) if values else 0.0
