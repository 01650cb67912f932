"""Human-readable summaries of a flight and of the analysis (rich tables)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
from rich import box
from rich.console import Console
from rich.table import Table

from interfaces.types import ANGLES, VELOCITY
from sil.logs.metrics import (
    FORMATION_BAND_M,
    SETTLING_BANDS,
    TOO_WIDE_FRACTION,
    BoundMetrics,
    sampled_bound_metrics,
    settled_error,
    sustained_oscillation,
)
from sil.logs.uncertainty_report import print_uncertainty
from sil.simulation.timeliness import RunTimeliness
from sil.wire.results import FlightResult

__all__ = [
    "TIMELINESS_NOTE",
    "Column",
    "add_timeliness",
    "attitude_loop_samples",
    "bound_samples",
    "comparison_labels",
    "flight_metrics",
    "format_number",
    "formation_errors",
    "formation_note",
    "loss_notes",
    "losses",
    "make_console",
    "measured",
    "motor_bounds_left",
    "print_comparison",
    "print_flight_summary",
    "print_info",
    "print_phases",
    "print_timeliness",
    "print_uav_tables",
    "state_bound",
    "summary_groups",
    "timeliness_group",
]


def make_console() -> Console:
    """The console of every report: the terminal's width (80 columns when the output is not a
    terminal, or ``COLUMNS``); every table is laid out to fit in 80."""
    return Console()


def measured(result: FlightResult) -> np.ndarray:
    """Per tick and UAV (K, N): whether the log has its state there (a ``sil fly`` log has
    none of a UAV after its loss, :func:`sil.logs.summary.flight_from_contents`)."""
    return np.isfinite(result.states).all(axis=2)


def losses(result: FlightResult) -> dict[int, float]:
    """The UAVs (1-based) lost before the flight's end, each with the time of its last state."""
    known = measured(result)
    lost = {}
    for i in range(result.n_uavs):
        rows = np.flatnonzero(known[:, i])
        if len(rows) and rows[-1] < len(result.time_s) - 1:
            lost[i + 1] = float(result.time_s[rows[-1]])
    return lost


def formation_errors(result: FlightResult) -> np.ndarray:
    """:meth:`FlightResult.formation_error`, with a pair counted only at the ticks where both
    of its UAVs have a state (NaN for a UAV with no neighbour measured there, or no state)."""
    known = measured(result)
    if known.all():
        return result.formation_error()
    graph = result.scenario.formation(result.n_uavs)
    relative = result.states[:, :, 0:3] - graph.offsets_m
    diff = relative[:, :, None, :] - relative[:, None, :, :]
    squared = np.einsum("kijc,kijc->kij", diff, diff)
    linked = (graph.adjacency > 0)[None] & known[:, :, None] & known[:, None, :]
    counts = linked.sum(axis=2)
    total = np.where(linked, squared, 0.0).sum(axis=2)
    error = np.sqrt(np.divide(total, counts, out=np.full(total.shape, np.nan),
                              where=counts > 0))
    alone = (graph.adjacency > 0).sum(axis=1) == 0  # no neighbours at all: zero, as the graph's
    error[:, alone] = np.where(known[:, alone], 0.0, np.nan)
    return error


def _rows(mask: np.ndarray) -> slice | np.ndarray:
    """The rows of ``mask``: every row (the same arrays, the same figures) when all are in."""
    return slice(None) if mask.all() else mask


#: The state bounds of a flight: their columns of the states, of
#: :attr:`FlightResult.state_peaks` and of :attr:`FlightResult.bound_excess`.
_STATE_BOUNDS = {"speed": (VELOCITY, slice(0, 3), slice(0, 2)),
                 "roll_pitch_rate": (slice(9, 11), slice(3, 5), slice(2, 4))}


def attitude_loop_samples(result: FlightResult) -> bool:
    """Whether ``result``'s state bounds are measured over its attitude loop's samples (its
    log has their peaks and excess), not over its TS ticks."""
    return result.state_peaks is not None and result.bound_excess is not None


def bound_samples(result: FlightResult) -> str:
    """The samples ``result``'s state-bound figures are taken over, for a table's title."""
    if attitude_loop_samples(result):
        return f"the attitude loop's {1.0 / result.tuning.attitude_period_s:g} Hz samples"
    return f"the {1.0 / result.tuning.translational_period_s:g} Hz TS ticks"


def state_bound(result: FlightResult, i: int, name: str,
                rows: slice | np.ndarray = slice(None)) -> BoundMetrics:
    """:class:`BoundMetrics` of UAV ``i``'s bound ``name`` over the TS periods from ticks
    ``rows``, on one sample set (:func:`bound_samples`).

    Parameters
    ----------
    result : FlightResult
    i : int
        0-based UAV.
    name : {"speed", "roll_pitch_rate"}
        ``|v| <= v_max`` per axis, or ``|phi_dot|, |theta_dot| <=`` the rate bound (a sample
        counts with its worst component, as in :func:`sil.logs.metrics.bound_metrics`).
    rows : slice or ndarray
        The ticks (a mask or indices).

    Returns
    -------
    BoundMetrics
        Peak, time above and excess over the attitude loop's samples of those periods when
        the log has them, else all three over the ticks
        (:func:`~sil.logs.metrics.sampled_bound_metrics`).
    """
    columns, peak_columns, excess_columns = _STATE_BOUNDS[name]
    limits = result.scenario.limits
    bound = limits.velocity_max_m_s if name == "speed" else limits.roll_pitch_rate_max_rad_s
    peaks, excess = result.state_peaks, result.bound_excess
    return sampled_bound_metrics(
        result.states[rows, i, columns], result.tuning.translational_period_s, bound,
        None if peaks is None else peaks[rows, i, peak_columns],
        None if excess is None else excess[rows, i, excess_columns])


def flight_metrics(result: FlightResult) -> list[dict[str, Any]]:
    """Per UAV: RMS tracking and formation errors, peak angles and inputs, the state bounds
    (speed per axis, roll/pitch rate: peak, time above, violation integral, with
    ``bound_samples`` the samples they are taken over, :func:`state_bound`), softened and
    failed QPs."""
    track = result.tracking_error()
    form = formation_errors(result)
    known = measured(result)
    failures = result.qp_failures()
    softened = result.softened_ticks()
    lost = losses(result)
    rows = []
    for i in range(result.n_uavs):
        own = _rows(known[:, i])  # a lost UAV: its ticks up to its loss
        paired = _rows(np.isfinite(form[:, i]))  # ... and a pair where both have a state
        angles = np.abs(result.states[own, i, ANGLES])
        peaks = [_known_peak(result.peak_inputs[:, i, a]) for a in range(4)]
        speed = state_bound(result, i, "speed", own)
        rate = state_bound(result, i, "roll_pitch_rate", own)
        if not isinstance(own, slice):
            failures[i] = sum(not d[i].solved for d, k in zip(result.diagnostics, own,
                                                              strict=True) if k)
            softened[i] = sum(bool(d[i].softened) for d, k in zip(result.diagnostics, own,
                                                                  strict=True) if k)
        # (and a tick with a state but no reference, a pilot's diagnostics lost: no tracking)
        tracked, formed = track[_rows(np.isfinite(track[:, i])), i], form[paired, i]
        rows.append(
            {
                "uav": i + 1,
                "rms_tracking_m": (float(np.sqrt(np.mean(tracked ** 2))) if len(tracked)
                                   else 0.0 if not len(track) else float("nan")),
                "rms_formation_m": float(np.sqrt(np.mean(formed ** 2))) if len(formed) else 0.0,
                "formation_settled": settled_error(result.time_s[paired], formed).as_dict(),
                "peak_roll_rad": float(angles[:, 0].max()) if len(angles) else 0.0,
                "peak_pitch_rad": float(angles[:, 1].max()) if len(angles) else 0.0,
                "peak_thrust_n": peaks[0],
                "peak_u2": peaks[1],
                "peak_u3": peaks[2],
                "peak_u4": peaks[3],
                "qp_failures": int(failures[i]),
                "softened_ticks": int(softened[i]),
                "attitude_softened_steps": (int(result.attitude_softened[:, i].sum())
                                            if result.attitude_softened is not None else 0),
                "speed": speed.as_dict(),
                "roll_pitch_rate": rate.as_dict(),
                "bound_samples": bound_samples(result),
                "oscillation": asdict(sustained_oscillation(
                    result.time_s[own], result.states[own, i, 6:8],
                    result.states[own, i, 0:2] - result.references[own, i, 0:2])),
                **({"measured_until_s": lost[i + 1]} if i + 1 in lost else {}),
            }
        )
    return rows


def loss_notes(result: FlightResult) -> list[str]:
    """One line per UAV lost before the flight's end: its figures stop at its last state, the
    others' go on (empty when none was lost)."""
    return [f"UAV {uav} was lost at t = {t:.2f} s (its last state): it is measured up to "
            "there, the others over their whole flight, the formation error of a pair only "
            "where both have a state" for uav, t in sorted(losses(result).items())]


def _known_peak(values: np.ndarray) -> float | None:
    """The largest of the finite ``values``; None when none is known (a ``sil fly`` log has
    no torques: the autopilot's are its own)."""
    finite = values[np.isfinite(values)]
    return float(finite.max()) if finite.size else (0.0 if not values.size else None)


def larger(*values: float | None) -> float | None:
    """The largest of the known ``values`` (None when none is)."""
    known = [v for v in values if v is not None]
    return max(known) if known else None


def bounds_left(result: FlightResult, rows: list[dict[str, Any]]) -> list[str]:
    """One line per UAV and bound its plant left (inputs: hard bounds; speed, rates: state
    bounds), empty when every bound held."""
    lim = result.scenario.limits
    lines = []
    for row in rows:
        who = f"UAV {row['uav']}"
        for name, key, unit in (("speed", "speed", "m/s"), ("roll/pitch rate",
                                                           "roll_pitch_rate", "rad/s")):
            m = row[key]
            if not m["held"]:
                lines.append(f"{who}: {name} {m['peak']:.3f} {unit} > {m['bound']:g} for "
                             f"{m['time_above_s']:.2f} s")
        for name, value, bound in (("U1", row["peak_thrust_n"], lim.thrust_max_n),
                                   ("|U2|,|U3|", larger(row["peak_u2"], row["peak_u3"]),
                                    lim.roll_pitch_input_max),
                                   ("|U4|", row["peak_u4"], lim.yaw_input_max)):
            if value is not None and value > bound * (1.0 + 1e-9):
                lines.append(f"{who}: input {name} {value:.3f} > {bound:g}")
    return lines


@dataclass(frozen=True)
class Column:
    """One column of a per-UAV table: its header and how a metrics row becomes its cell."""

    header: str
    cell: Callable[[dict[str, Any]], str]


def summary_groups(limits: Any, samples: str = "") -> list[tuple[str, list[Column]]]:
    """The per-UAV tables of a flight summary (``sil run``, ``sil fly``, ``sil info``), each
    narrow enough for an 80-column terminal; ``samples``: what the state bounds are measured
    over (:func:`bound_samples`), in their table's title."""
    return [
        ("tracking", [
            Column("track RMS m", lambda r: format_number(r["rms_tracking_m"], ".3f")),
            Column("formation RMS m", lambda r: format_number(r["rms_formation_m"], ".3f")),
            Column("TS softened\nticks *", lambda r: str(r["softened_ticks"])),
            Column("RS softened\nsteps *", lambda r: str(r["attitude_softened_steps"])),
            Column("failed\nQPs", lambda r: str(r["qp_failures"])),
        ]),
        (f"formation after its start-up transient (settled: within {100 * FORMATION_BAND_M:g} cm "
         "to the end)", [
            Column("settled\nat s", lambda r: _settled_cell(r, "settled_s", ".2f")),
            Column("formation RMS\nafter m", lambda r: _settled_cell(r, "rms_m", ".4f")),
            Column("formation max\nafter m", lambda r: _settled_cell(r, "max_m", ".4f")),
        ]),
        ("state bounds" + (f" over {samples}" if samples else ""), [
            Column(f"|v| max m/s\n<= {limits.velocity_max_m_s:g}",
                   lambda r: _flagged(r["speed"], ".3f")),
            Column("above\ns", lambda r: f"{r['speed']['time_above_s']:.2f}"),
            Column("excess\nm", lambda r: f"{r['speed']['violation_integral']:.3f}"),
            Column(f"roll/pitch rate\nmax rad/s <= {limits.roll_pitch_rate_max_rad_s:g}",
                   lambda r: _flagged(r["roll_pitch_rate"], ".4f")),
            Column("above\ns", lambda r: f"{r['roll_pitch_rate']['time_above_s']:.2f}"),
        ]),
        ("peaks against their bounds", [
            Column("|roll| max\nrad", lambda r: f"{r['peak_roll_rad']:.3f}"),
            Column("|pitch| max\nrad", lambda r: f"{r['peak_pitch_rad']:.3f}"),
            Column(f"U1 max N\n<= {limits.thrust_max_n:g}",
                   lambda r: format_number(r["peak_thrust_n"], ".2f")),
            Column(f"|U2|,|U3| max N\n<= {limits.roll_pitch_input_max:g}",
                   lambda r: format_number(larger(r["peak_u2"], r["peak_u3"]), ".3f")),
            Column(f"|U4| max N m\n<= {limits.yaw_input_max:g}",
                   lambda r: format_number(r["peak_u4"], ".4f")),
        ]),
    ]


def _settled_cell(row: dict[str, Any], key: str, spec: str) -> str:
    """A cell of the settled-formation table (:func:`_settled_text` of the row's)."""
    return _settled_text(row["formation_settled"], key, spec)


def _settled_text(settled: dict[str, Any], key: str, spec: str) -> str:
    """One figure of a :class:`sil.logs.metrics.SettledError` (as a dict), ``not settled``
    when the error never stayed in its band."""
    return "not settled" if settled["settled_s"] is None else format(settled[key], spec)


def formation_note(scenario: Any) -> str:
    """Why the formation error may not tell controllers apart in ``scenario`` (``""``: it can).

    A disturbance or impulse that reaches every UAV alike moves the formation as a whole: the
    error between neighbours shows little of it, whatever the controller.
    """
    forced = bool(scenario.impulses) or bool(np.any(scenario.disturbance))
    if not forced or scenario.per_uav_impulses:
        return ""
    return ("note: every UAV meets the same disturbances and impulses here, so they move the "
            "formation as a whole and its error shows little of them; a scenario whose "
            "impulses reach only some UAVs tells controllers apart (--case 2-one-uav)")


#: The footnote of the softened columns.
SOFTENED_NOTE = ("* a softened tick (step) is one whose state bounds could not all be met: its "
                 "QP kept the input bounds and exceeded the state bounds by the least possible "
                 "(|v| is the speed per axis; excess = integral of max(0, |v| - bound) dt)")


def print_loss_notes(console: Console, result: FlightResult) -> None:
    """:func:`loss_notes`, each as a note."""
    for note in loss_notes(result):
        console.print(f"note: {note}")


def print_formation_note(console: Console, scenario: Any) -> None:
    """:func:`formation_note`, when there is one."""
    note = formation_note(scenario)
    if note:
        console.print(note)


def _flagged(metrics: dict[str, Any], spec: str) -> str:
    """A bound's peak, marked ``!`` when the bound was left."""
    return format(metrics["peak"], spec) + ("" if metrics["held"] else " !")


def report_bounds_left(console: Console, result: FlightResult,
                       rows: list[dict[str, Any]]) -> None:
    """Say which bounds the plant left (in red), or that every one held."""
    lines = bounds_left(result, rows)
    lost = sorted(result.crashed)
    until = ""
    if lost:  # their figures end at the crash: a bound held that long, no longer
        names = ", ".join(str(uav) for uav in lost)
        until = (f" up to the crash of UAV {names}" if len(lost) < result.n_uavs else
                 f" up to the crash of every UAV ({names})")
    if not lines:
        console.print(f"every input and state bound held{until}" if not lost else
                      f"[bold red]no bound left{until}, and the flight failed there[/]")
        return
    # Only our own plant is known to be forced: an external vehicle's physics may not apply
    # the scenario's disturbances (its log has no attitude-loop peaks).
    forced = (" (the scenario's impulses force the vehicles)"
              if result.scenario.impulses and result.state_peaks is not None else "")
    console.print(f"[bold red]bounds left{forced}{until}:[/]")
    for line in lines:
        console.print(f"  [red]{line}[/]")


def print_uav_tables(console: Console, rows: list[dict[str, Any]],
                     groups: list[tuple[str, list[Column]]], title: str = "") -> None:
    """One table per group, a row per UAV (the first column), titled ``title · group``."""
    for name, columns in groups:
        table = Table(title=f"{title} · {name}" if title else name)
        table.add_column("UAV", justify="right")
        for column in columns:
            table.add_column(column.header, justify="right")
        for row in rows:
            table.add_row(str(row["uav"]), *(column.cell(row) for column in columns))
        console.print(table)


def print_flight_summary(result: FlightResult, console: Console | None = None,
                         timeliness: RunTimeliness | None = None) -> None:
    """Print the per-UAV summary tables of a flight and how it ended; with ``timeliness`` (a
    realtime run) also its commands that were not on time and the world's overruns."""
    console = console or make_console()
    title = (f"{result.scenario.name} · {result.controller} · tuning {result.tuning.name} · "
             f"{len(result.time_s)} ticks")
    console.print(f"[bold]{title}[/]")
    if not len(result.time_s):
        console.print(f"[bold red]stopped early:[/] {result.stop_reason}")
        return
    rows = add_timeliness(flight_metrics(result), timeliness)
    print_uav_tables(console, rows, summary_groups(result.scenario.limits,
                                                   bound_samples(result)))
    console.print(SOFTENED_NOTE)
    print_loss_notes(console, result)
    print_formation_note(console, result.scenario)
    print_timeliness(console, rows, timeliness)
    report_bounds_left(console, result, rows)
    for uav, why in sorted(result.crashed.items()):
        console.print(f"[bold red]UAV {uav} crashed:[/] {why} (disarmed, out of the flight)")
    if result.completed:
        console.print(f"completed {result.time_s[-1] + result.tuning.translational_period_s:.2f} s"
                      + (f" with {len(result.crashed)} of {result.n_uavs} UAVs lost"
                         if result.crashed else ""))
    else:
        console.print(f"[bold red]stopped early:[/] {result.stop_reason}")


def add_timeliness(rows: list[dict[str, Any]],
                   timeliness: RunTimeliness | None) -> list[dict[str, Any]]:
    """``rows`` (per UAV, with ``"uav"``), each given ``"commands"``: its UAV's late, held and
    skipped counts (:class:`sil.simulation.timeliness.CommandCounts` as a dict), or None when
    they were not counted (a lockstep run: nothing is ever late there)."""
    for row in rows:
        counts = None if timeliness is None else timeliness.uavs.get(row["uav"])
        row["commands"] = None if counts is None else counts.as_dict()
    return rows


def timeliness_group() -> tuple[str, list[Column]]:
    """The per-UAV table of a realtime run's commands that were not flown on time."""
    def count(name: str) -> Callable[[dict[str, Any]], str]:
        return lambda r: "-" if r["commands"] is None else str(r["commands"][name])

    return ("commands not on time (realtime) †", [
        Column("late", count("late")),
        Column("held", count("held")),
        Column("skipped", count("skipped")),
        Column("failsafe\nticks", count("failsafe")),
        Column("most late\nticks", count("most_late_ticks")),
        Column("longest\nhold ticks", count("longest_hold_ticks")),
    ])


#: The footnote of the timeliness table.
TIMELINESS_NOTE = ("† late: ticks that flew a command computed for an earlier tick; held: ticks "
                   "with no command that flew the previous target again; skipped: commands "
                   "never flown (a newer one came first); failsafe: ticks with no command in "
                   "failsafe")


def print_timeliness(console: Console, rows: list[dict[str, Any]],
                     timeliness: RunTimeliness | None) -> None:
    """A realtime run's commands not on time per UAV and the world's overruns (nothing for a
    lockstep run); ``rows`` from :func:`add_timeliness`."""
    if timeliness is None:
        return
    print_uav_tables(console, rows, [timeliness_group()])
    console.print(TIMELINESS_NOTE)
    if timeliness.world is not None:
        world = timeliness.world
        style = "bold red" if world.overruns else ""
        text = (f"world overruns: {world.overruns} of {world.ticks} ticks (their states went "
                "out after their deadline: the world was a period or more behind the wall "
                f"clock; worst by {world.worst_behind_ms:.1f} ms)")
        console.print(f"[{style}]{text}[/]" if style else text)


def format_number(value: float | None, spec: str) -> str:
    """``value`` formatted, or "-" when it is not a number or not known (no reference: no
    tracking error; a ``sil fly`` log: no torques)."""
    return "-" if value is None or value != value else format(value, spec)


def print_info(summary: Any, info: dict[str, Any], console: Console | None = None) -> None:
    """``sil info``: the run, its versions, its channels, its faults, the metrics per UAV."""
    console = console or make_console()
    reason = info["stop_reason"]
    state = ("completed" if info["completed"] else reason
             if reason.startswith("incomplete:") else f"stopped: {reason}")
    controller = ("no controller" if info["controller"] is None else
                  f"{info['controller']} · tuning {info['tuning']} · solver {info['solver']}")
    console.print(
        f"[bold]{info['log']}[/]{'  (truncated)' if info['truncated'] else ''}\n"
        f"run {info['run_id']} · {info['scenario']} · {controller} · {info['uavs']} UAVs · "
        f"{info['duration_s']:.2f} s · "
        + info["flown"]
        + f" · {state}\ncommand: {info['command_line']}\ngit {info['git_revision']}"
    )
    for note in summary.flight.scenario.flight_notes(info["uavs"]):
        console.print(f"note: {note}")
    versions = info["versions"]
    console.print("versions: " + ", ".join(f"{k} {v}" for k, v in sorted(versions.items())))
    channels = Table(title="channels", box=box.SIMPLE_HEAD, pad_edge=False)
    for column in ("topic", "messages", "schema"):
        channels.add_column(column, justify="right" if column == "messages" else "left",
                            no_wrap=True)
    for c in info["channels"]:
        channels.add_row(c["topic"], str(c["count"]), c["schema"])
    console.print(channels)
    encodings: dict[str, list[str]] = {}
    for c in info["channels"]:
        encodings.setdefault(c["encoding"], []).append(c["schema"].split(".")[0])
    console.print("encodings: " + "; ".join(
        f"{encoding} ({', '.join(sorted(set(packages)))})"
        for encoding, packages in sorted(encodings.items())))
    if info["faults"]:
        console.print("[bold]faults recorded:[/]")
        for f in info["faults"]:
            who = f"UAV {f['uav']}: " if f["uav"] else ""
            console.print(f"  t = {f['time_s']:.2f} s  {f['kind']}  {who}{f['text']}")
    else:
        console.print("faults recorded: none")
    print_uncertainty(console, info.get("uncertainty"))
    if not len(summary.flight.time_s):
        console.print(f"metrics per UAV: none, {summary.flight.stop_reason}")
        return
    if info["controller"] is None:
        _print_uncontrolled(console, summary, info)
        return
    groups = summary_groups(summary.flight.scenario.limits, bound_samples(summary.flight))
    timed = any(r["qp_ticks"] is not None for r in info["uavs_metrics"])
    if timed:
        groups.append(("wall time of the controller", [
            Column("tick mean\nus", lambda r: format_number(r["mean_solve_us"], ".0f")),
            Column("tick p99\nus", lambda r: format_number(r["p99_solve_us"], ".0f")),
            Column("ticks with\na QP",
                   lambda r: "-" if r["qp_ticks"] is None else str(r["qp_ticks"])),
            Column("QP mean\nus", lambda r: format_number(r["mean_qp_us"], ".0f")),
            Column("QP p99\nus", lambda r: format_number(r["p99_qp_us"], ".0f")),
        ]))
    console.print("[bold]metrics per UAV[/]")
    print_uav_tables(console, info["uavs_metrics"], groups)
    if not timed:
        console.print("wall time of the controller: not in this log (its controllers did not "
                      "time themselves)")
    console.print(SOFTENED_NOTE)
    print_loss_notes(console, summary.flight)
    print_formation_note(console, summary.flight.scenario)
    print_timeliness(console, info["uavs_metrics"], summary.timeliness)
    report_bounds_left(console, summary.flight, info["uavs_metrics"])
    if info.get("motors"):
        print_motors(console, info["motors"], summary.flight.scenario.limits)
    if info.get("scenario_truth"):
        print_scenario_truth(console, info["scenario_truth"], summary.flight.scenario.limits)


#: What ``sil info`` says of a log without a controller.
NO_CONTROLLER_NOTE = ("no controller in this log (no uav/<i>/diag channels): its vehicles flew "
                      "their own autopilots; no tracking, formation or QP figures")


def _print_uncontrolled(console: Console, summary: Any, info: dict[str, Any]) -> None:
    """``sil info`` of a log without a controller: the plant's truth only.  A physics log
    (``uav/<i>/motors``) over each vehicle's flight, from take-off to touchdown, else over
    the log; the truth over a ``sil fly`` log's scenario phase with ``--scenario-of``."""
    limits = summary.flight.scenario.limits
    hint = ("" if info.get("scenario_truth") or not info.get("motors") else
            " (with --scenario-of FLY.mcap: the truth over that sil fly log's scenario phase)")
    console.print(NO_CONTROLLER_NOTE + hint)
    if info.get("motors"):
        print_motors(console, info["motors"], limits)
    else:
        console.print("[bold]the plant per UAV, over the log[/]")
        print_uav_tables(console, info["uavs_metrics"],
                         summary_groups(limits, bound_samples(summary.flight))[2:])
        print_timeliness(console, info["uavs_metrics"], summary.timeliness)
        report_bounds_left(console, summary.flight, info["uavs_metrics"])
    if info.get("scenario_truth"):
        print_scenario_truth(console, info["scenario_truth"], limits)


def print_scenario_truth(console: Console, rows: list[dict[str, Any]], limits: Any) -> None:
    """The physics' truth over a ``sil fly`` log's scenario phase (``sil info --scenario-of``)."""
    groups = [
        ("the truth over the scenario phase (physics matched to the telemetry)", [
            ("match\nRMS m", lambda r: f"{r['match_rms_m']:.3f}"),
            ("track\nRMS m", lambda r: f"{r['rms_tracking_m']:.3f}"),
            ("formation\nRMS m", lambda r: f"{r['rms_formation_m']:.3f}"),
            (f"|v| max m/s\n<= {limits.velocity_max_m_s:g}",
             lambda r: f"{r['peak_speed_m_s']:.2f}"),
            (f"roll/pitch rate\nmax rad/s <= {limits.roll_pitch_rate_max_rad_s:g}",
             lambda r: f"{r['peak_rate_rad_s']:.2f}"),
        ]),
        ("the truth's peak inputs over the scenario phase", [
            (f"U1 max N\n<= {limits.thrust_max_n:g}", lambda r: f"{r['peak_thrust_n']:.2f}"),
            (f"|U2|,|U3| max N\n<= {limits.roll_pitch_input_max:g}",
             lambda r: f"{r['peak_u2_u3_n']:.3f}"),
            (f"|U4| max N m\n<= {limits.yaw_input_max:g}", lambda r: f"{r['peak_u4_nm']:.4f}"),
            ("PWM max us\nmotor 1..4", lambda r: " ".join(str(v) for v in r["peak_pwm_us"])),
        ]),
    ]
    for title, columns in groups:
        table = Table(title=title, box=box.HEAVY_HEAD)
        table.add_column("UAV", justify="right")
        for header, _ in columns:
            table.add_column(header, justify="right")
        for r in rows:
            table.add_row(str(r["uav"]), *(cell(r) for _, cell in columns))
        console.print(table)


def print_motors(console: Console, rows: list[dict[str, Any]], limits: Any) -> None:
    """The autopilots' motors (``sil world --autopilot-physics`` logs), take-off to touchdown."""
    table = Table(title="motors, from take-off to touchdown (on the physics' one clock)",
                  box=box.HEAVY_HEAD)
    for header in ("UAV", "flight\ns", f"U1 max N\n<= {limits.thrust_max_n:g}",
                   f"|U2|,|U3|\nmax N <= {limits.roll_pitch_input_max:g}",
                   f"|U4| max N m\n<= {limits.yaw_input_max:g}", "PWM max\nus",
                   "rotor max\nrad/s"):
        table.add_column(header, justify="right")
    for r in rows:
        table.add_row(
            str(r["uav"]), f"{r['flight_s']:.1f}", f"{r['peak_thrust_n']:.2f}",
            f"{r['peak_u2_u3_n']:.3f}", f"{r['peak_u4_nm']:.4f}",
            str(max(r["peak_pwm_us"])), f"{r['peak_rotor_speed_rad_s']:.0f}",
        )
    console.print(table)
    flight = Table(title="the physics' truth, from take-off to touchdown", box=box.HEAVY_HEAD)
    for header in ("UAV", "take-off\ns", "touchdown\ns",
                   f"|v| max m/s\n<= {limits.velocity_max_m_s:g}",
                   f"roll/pitch rate\nmax rad/s <= {limits.roll_pitch_rate_max_rad_s:g}"):
        flight.add_column(header, justify="right")
    for r in rows:
        flight.add_row(str(r["uav"]), format_number(r["takeoff_s"], ".2f"),
                       format_number(r["touchdown_s"], ".2f"), f"{r['peak_speed_m_s']:.3f}",
                       f"{r['peak_rate_rad_s']:.4f}")
    console.print(flight)
    left = motor_bounds_left(rows, limits)
    if left:
        console.print("[bold red]bounds left from take-off to touchdown:[/]")
        for line in left:
            console.print(f"  [red]{line}[/]")
    else:
        console.print("every input and state bound held from take-off to touchdown")
    for r in rows:
        changes, when = r.get("rate_changes", 0), r.get("rate_changes_s", [])
        ramp = "" if not changes else (
            f"; {changes} frame-rate change(s) reported, " + (
                f"t = {when[0]:.2f} s" if when[0] == when[1] else
                f"t = {when[0]:.2f} to {when[1]:.2f} s"))
        counts = r.get("final_counts") or (
            f"{r['frames']} frames at {r['frame_rate_hz']} Hz, {r['frames_lost']} lost, "
            f"{r['frames_duplicate']} duplicate, {r['resets']} SITL restarts")
        console.print(f"UAV {r['uav']}: {counts}{ramp}")


def motor_bounds_left(rows: list[dict[str, Any]], limits: Any) -> list[str]:
    """One line per UAV and bound its flight left (:func:`sil.logs.motors.motor_summary`
    rows: inputs, speed per axis, roll/pitch rate), empty when every bound held."""
    lines = []
    for r in rows:
        for name, value, bound, unit in (
                ("speed", r["peak_speed_m_s"], limits.velocity_max_m_s, " m/s"),
                ("roll/pitch rate", r["peak_rate_rad_s"], limits.roll_pitch_rate_max_rad_s,
                 " rad/s"),
                ("input U1", r["peak_thrust_n"], limits.thrust_max_n, ""),
                ("input |U2|,|U3|", r["peak_u2_u3_n"], limits.roll_pitch_input_max, ""),
                ("input |U4|", r["peak_u4_nm"], limits.yaw_input_max, "")):
            if value > bound * (1.0 + 1e-9):
                lines.append(f"UAV {r['uav']}: {name} {value:.3f}{unit} > {bound:g}")
    return lines


def comparison_labels(rows: list[dict[str, Any]]) -> list[str]:
    labels = [f"{r['controller'].upper()} ({Path(r['log']).stem})" for r in rows]
    plain = [r["controller"].upper() for r in rows]
    return plain if len(set(plain)) == len(plain) else labels


def print_comparison(rows: list[dict[str, Any]], console: Console | None = None,
                     per_uav: bool = False) -> None:
    """``sil compare``: one row per metric, one column per log (fits 80 columns for a few
    logs); the isolated effect of each impulse (worst UAV; ``per_uav``: every UAV's too)."""
    console = console or make_console()
    labels = comparison_labels(rows)
    samples = "; ".join(dict.fromkeys(r.get("bound_samples") or "?" for r in rows))
    table = Table(title="comparison (formation: RMS over UAVs; peaks, times above and excess: "
                        f"max over UAVs, over {samples})")
    table.add_column("metric", no_wrap=True)
    for label in labels:
        table.add_column(label, justify="right")

    def add(name: str, fmt: Callable[[dict[str, Any]], str]) -> None:
        table.add_row(name, *(fmt(r) for r in rows))

    add("scenario / UAVs", lambda r: f"{r['scenario']} / {r['uavs']}")
    add("tuning", lambda r: r["tuning"])
    add("flown s", lambda r: f"{r['duration_s']:.2f}" + ("" if r["completed"] else " (stopped)"))
    add("tracking RMS/max m", lambda r: f"{r['rms_tracking_m']:.3f}/{r['max_tracking_m']:.3f}")
    add("formation RMS/max m",
        lambda r: f"{r['rms_formation_m']:.4f}/{r['max_formation_m']:.3f}")
    add(f"formation settled s (in {100 * FORMATION_BAND_M:g} cm)",
        lambda r: _settled_text(r["formation_settled"], "settled_s", ".2f"))
    add("  then RMS/max m", lambda r: "-" if r["formation_settled"]["settled_s"] is None else
        f"{r['formation_settled']['rms_m']:.4f}/{r['formation_settled']['max_m']:.3f}")
    add("|v| max m/s (per axis)", lambda r: f"{r['peak_speed_m_s']:.3f}")
    add("|v| above s/excess m",
        lambda r: f"{r['speed_time_above_s']:.2f}/{r['speed_excess_m']:.3f}")
    add("roll/pitch rate max/above s",
        lambda r: f"{r['peak_rate_rad_s']:.3f}/{r['rate_time_above_s']:.2f}")
    add("tilt max rad", lambda r: f"{r['peak_tilt_rad']:.3f}")
    add("U1 max N", lambda r: format_number(r["peak_thrust_n"], ".2f"))
    add("|U2|,|U3| max N", lambda r: format_number(r["peak_u2_u3_n"], ".3f"))
    add("effort: RMS U1 - mg N", lambda r: f"{r['rms_thrust_effort_n']:.3f}")
    add("effort: RMS tilt cmd rad", lambda r: f"{r['rms_tilt_command_rad']:.3f}")
    add("softened TS ticks/RS steps *",
        lambda r: f"{r['softened_ticks']}/{r['attitude_softened_steps']}")
    add("failed QPs", lambda r: str(r["qp_failures"]))
    add("controller tick us mean/p99", lambda r: f"{format_number(r['mean_solve_us'], '.0f')}/"
        f"{format_number(r['p99_solve_us'], '.0f')}")
    add("QP solve us mean/p99", lambda r: f"{format_number(r['mean_qp_us'], '.0f')}/"
        f"{format_number(r['p99_qp_us'], '.0f')}")
    add("faults", lambda r: str(r["faults"]))
    console.print(table)
    console.print(SOFTENED_NOTE)
    for note in dict.fromkeys(r["formation_note"] for r in rows if r["formation_note"]):
        console.print(note)
    if any(r["impulses"] for r in rows):
        print_impulses(console, rows, labels, per_uav)
    elif any(r["flown"] != "lockstep" for r in rows):
        console.print("impulses: not isolated (only a lockstep log can be flown again)")


def _settling_text(settling: dict[str, Any]) -> str:
    """One band's settling time, "not settled", and "(wide)" for a band too wide for the
    peak."""
    time = settling["settling_s"]
    text = "not settled" if time is None else f"{time:.2f}"
    return f"{text} (wide)" if settling["too_wide"] else text


#: The footnote of a "-" in the impulse tables.
NOT_REACHED_NOTE = ("-: not in that log: not reached (the log ends before the impulse), or not "
                    "isolated (not a lockstep log, or its scenario has no such impulse)")


def print_impulses(console: Console, rows: list[dict[str, Any]], labels: list[str],
                   per_uav: bool) -> None:
    """Each impulse's isolated effect: the log's run minus the same run without it.

    A log without an entry for an impulse (one that ends before it, for one) has "-" in that
    impulse's rows, explained by :data:`NOT_REACHED_NOTE`.
    """
    from sil.logs.impulses import WINDOW_S

    starts = sorted({entry["start_s"] for r in rows for entry in r["impulses"]})
    if not starts:
        return
    table = Table(title="impulses, isolated (run minus the same run without it; worst UAV)")
    table.add_column("impulse: metric", no_wrap=True)
    for label in labels:
        table.add_column(label, justify="right")
    settling_rows = tuple(
        (f"settling s, {label} band **", lambda w, b=b: _settling_text(w["settling"][b]))
        for b, (label, _, _) in enumerate(SETTLING_BANDS))
    metrics = (
        ("peak deviation m", lambda w: f"{w['peak_m']:.3f}"),
        *settling_rows,
        ("overshoot %", lambda w: f"{100 * w['overshoot']:.1f}"),
        ("IAE m s/ISE m2 s", lambda w: f"{w['iae_m_s']:.3f}/{w['ise_m2_s']:.3f}"),
        ("|v| max m/s", lambda w: f"{w['peak_speed_m_s']:.3f}"),
        ("|v| above s/excess m", lambda w: f"{w['time_above_s']:.2f}/{w['excess_m']:.3f}"),
    )
    missing = False
    for start in starts:
        entries = [next((e for e in r["impulses"] if e["start_s"] == start), None)
                   for r in rows]
        missing = missing or None in entries
        for name, fmt in metrics:
            table.add_row(f"{start:g} s: {name}",
                          *(fmt(e["worst"]) if e else "-" for e in entries))
    console.print(table)
    console.print(f"** settling: the last time the deviation is outside the band (% of its "
                  f"peak, or absolute); window {WINDOW_S:g} s after the impulse's start or to "
                  f"the flight's end; (wide): the band is wider than {TOO_WIDE_FRACTION:.0%} "
                  "of the peak, so its time says little")
    if per_uav:
        detail = Table(title=f"impulses per UAV: peak m / settling s ({SETTLING_BANDS[0][0]} "
                             "band) / |v| max m/s / above s")
        detail.add_column("impulse, UAV", no_wrap=True)
        for label in labels:
            detail.add_column(label, justify="right")
        n = max(len(e["uavs"]) for r in rows for e in r["impulses"])
        for start in starts:
            entries = [next((e for e in r["impulses"] if e["start_s"] == start), None)
                       for r in rows]
            for i in range(n):
                def cell(entry: dict[str, Any] | None, i: int = i) -> str:
                    if entry is None or i >= len(entry["uavs"]):
                        return "-"
                    u = entry["uavs"][i]
                    s = u["response"]["settling"][0]["settling_s"]
                    return (f"{u['response']['peak_m']:.2f} / "
                            f"{'-' if s is None else f'{s:.2f}'} / "
                            f"{u['speed']['peak']:.2f} / {u['speed']['time_above_s']:.2f}")
                detail.add_row(f"{start:g} s, UAV {i + 1}", *(cell(e) for e in entries))
        console.print(detail)
    if missing:
        console.print(NOT_REACHED_NOTE)


def print_phases(console: Console, phases: dict[int, dict[str, str]],
                 names: tuple[str, ...]) -> None:
    """A ``sil fly`` flight's phases: one row per UAV, ``ok`` or ``FAILED`` per phase, then
    each failure's reason."""
    table = Table(title="phases", box=box.SIMPLE_HEAD, padding=(0, 1), pad_edge=False)
    table.add_column("UAV", justify="right")
    for name in names:
        table.add_column(name)
    for uav, outcome in sorted(phases.items()):
        table.add_row(str(uav), *(
            "-" if name not in outcome else
            ("ok" if outcome[name].startswith("ok") else "[bold red]FAILED[/]")
            for name in names))
    console.print(table)
    for uav, outcome in sorted(phases.items()):
        for name, text in outcome.items():
            if not text.startswith("ok"):
                console.print(f"UAV {uav} {name} {text}")
