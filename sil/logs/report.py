"""Human-readable summaries of a flight and of the analysis (rich tables)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from rich import box
from rich.console import Console
from rich.table import Table

from interfaces.types import ANGLES
from sil.run.closed_loop import FlightResult

__all__ = [
    "Column",
    "comparison_labels",
    "flight_metrics",
    "format_number",
    "make_console",
    "print_comparison",
    "print_flight_summary",
    "print_info",
    "print_uav_tables",
    "summary_groups",
]


def make_console() -> Console:
    """The console of every report: the terminal's width (80 columns when the output is not a
    terminal, or ``COLUMNS``); every table is laid out to fit in 80."""
    return Console()


def flight_metrics(result: FlightResult) -> list[dict[str, float]]:
    """Per UAV: RMS tracking and formation errors, peak angles and inputs, QP failures."""
    track = result.tracking_error()
    form = result.formation_error()
    failures = result.qp_failures()
    rows = []
    for i in range(result.n_uavs):
        angles = np.abs(result.states[:, i, ANGLES])
        peaks = result.peak_inputs[:, i].max(axis=0) if len(result.peak_inputs) else np.zeros(4)
        rows.append(
            {
                "uav": i + 1,
                "rms_tracking_m": float(np.sqrt(np.mean(track[:, i] ** 2))) if len(track) else 0.0,
                "rms_formation_m": float(np.sqrt(np.mean(form[:, i] ** 2))) if len(form) else 0.0,
                "peak_roll_rad": float(angles[:, 0].max()) if len(angles) else 0.0,
                "peak_pitch_rad": float(angles[:, 1].max()) if len(angles) else 0.0,
                "peak_thrust_n": float(peaks[0]),
                "peak_u2": float(peaks[1]),
                "peak_u3": float(peaks[2]),
                "peak_u4": float(peaks[3]),
                "qp_failures": int(failures[i]),
            }
        )
    return rows


@dataclass(frozen=True)
class Column:
    """One column of a per-UAV table: its header and how a metrics row becomes its cell."""

    header: str
    cell: Callable[[dict[str, Any]], str]


def summary_groups(limits: Any) -> list[tuple[str, list[Column]]]:
    """The per-UAV tables of a flight summary (``sil run``, ``sil fly``, ``sil info``), each
    narrow enough for an 80-column terminal."""
    return [
        ("tracking", [
            Column("track RMS m", lambda r: format_number(r["rms_tracking_m"], ".3f")),
            Column("formation RMS m", lambda r: format_number(r["rms_formation_m"], ".3f")),
            Column("TS QP infeasible ticks", lambda r: str(r["qp_failures"])),
        ]),
        ("peaks against their bounds", [
            Column("|roll| max\nrad", lambda r: f"{r['peak_roll_rad']:.3f}"),
            Column("|pitch| max\nrad", lambda r: f"{r['peak_pitch_rad']:.3f}"),
            Column(f"U1 max N\n<= {limits.thrust_max_n:g}",
                   lambda r: f"{r['peak_thrust_n']:.2f}"),
            Column(f"|U2|,|U3| max N\n<= {limits.roll_pitch_input_max:g}",
                   lambda r: f"{max(r['peak_u2'], r['peak_u3']):.3f}"),
            Column(f"|U4| max N m\n<= {limits.yaw_input_max:g}",
                   lambda r: f"{r['peak_u4']:.4f}"),
        ]),
    ]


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


def print_flight_summary(result: FlightResult, console: Console | None = None) -> None:
    """Print the per-UAV summary tables of a flight and how it ended."""
    console = console or make_console()
    title = (f"{result.scenario.name} · {result.controller} · tuning {result.tuning.name} · "
             f"{len(result.time_s)} ticks")
    console.print(f"[bold]{title}[/]")
    print_uav_tables(console, flight_metrics(result), summary_groups(result.scenario.limits))
    if result.completed:
        console.print(f"completed {result.time_s[-1] + result.tuning.translational_period_s:.2f} s")
    else:
        console.print(f"[bold red]stopped early:[/] {result.stop_reason}")


def format_number(value: float, spec: str) -> str:
    """``value`` formatted, or "-" when it is not a number (no reference: no tracking error)."""
    return "-" if value != value else format(value, spec)


def print_info(summary: Any, info: dict[str, Any], console: Console | None = None) -> None:
    """``sil info``: the run, its versions, its channels, its faults, the metrics per UAV."""
    console = console or make_console()
    state = "completed" if info["completed"] else f"stopped: {info['stop_reason']}"
    console.print(
        f"[bold]{info['log']}[/]{'  (truncated)' if info['truncated'] else ''}\n"
        f"run {info['run_id']} · {info['scenario']} · {info['controller']} · tuning "
        f"{info['tuning']} · solver {info['solver']} · {info['uavs']} UAVs · "
        f"{info['duration_s']:.2f} s · "
        + ("lockstep" if info["realtime_factor"] is None
           else f"realtime x{info['realtime_factor']:g}")
        + f" · {state}\ncommand: {info['command_line']}\ngit {info['git_revision']}"
    )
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
    groups = summary_groups(summary.flight.scenario.limits)
    groups.append(("controller tick", [
        Column("mean us\n(wall)", lambda r: format_number(r["mean_solve_us"], ".0f")),
        Column("p99 us\n(wall)", lambda r: format_number(r["p99_solve_us"], ".0f")),
    ]))
    console.print("[bold]metrics per UAV[/]")
    print_uav_tables(console, info["uavs_metrics"], groups)


def comparison_labels(rows: list[dict[str, Any]]) -> list[str]:
    labels = [f"{r['controller'].upper()} ({Path(r['log']).stem})" for r in rows]
    plain = [r["controller"].upper() for r in rows]
    return plain if len(set(plain)) == len(plain) else labels


def print_comparison(rows: list[dict[str, Any]], console: Console | None = None) -> None:
    """``sil compare``: one row per metric, one column per log (fits 80 columns for a few
    logs)."""
    labels = comparison_labels(rows)
    table = Table(title="comparison (formation: RMS over UAVs; peaks: max over UAVs)")
    table.add_column("metric", no_wrap=True)
    for label in labels:
        table.add_column(label, justify="right")

    def add(name: str, fmt: Callable[[dict[str, Any]], str]) -> None:
        table.add_row(name, *(fmt(r) for r in rows))

    add("scenario / UAVs", lambda r: f"{r['scenario']} / {r['uavs']}")
    add("tuning", lambda r: r["tuning"])
    add("flown s", lambda r: f"{r['duration_s']:.2f}" + ("" if r["completed"] else " (stopped)"))
    add("tracking RMS m", lambda r: f"{r['rms_tracking_m']:.3f}")
    add("tracking max m", lambda r: f"{r['max_tracking_m']:.3f}")
    add("formation RMS m", lambda r: f"{r['rms_formation_m']:.4f}")
    impulses = max((len(r["settling"]) for r in rows), default=0)
    for k in range(impulses):
        def settle(r: dict[str, Any], k: int = k) -> str:
            if k >= len(r["settling"]):
                return "-"
            time_s = r["settling"][k]["settling_time_s"]
            return f"{time_s:.2f}" if time_s is not None else "not settled"

        def peak(r: dict[str, Any], k: int = k) -> str:
            return f"{r['settling'][k]['peak_error_m']:.2f}" if k < len(r["settling"]) else "-"

        start = next(r["settling"][k]["impulse_s"] for r in rows if k < len(r["settling"]))
        table.add_row(f"impulse at {start:g} s: settling s", *(settle(r) for r in rows))
        table.add_row(f"impulse at {start:g} s: peak error m", *(peak(r) for r in rows))
    add("tilt max rad", lambda r: f"{r['peak_tilt_rad']:.3f}")
    add("U1 max N", lambda r: f"{r['peak_thrust_n']:.2f}")
    add("|U2|,|U3| max N", lambda r: f"{r['peak_torque']:.3f}")
    add("effort: RMS U1 - mg N", lambda r: f"{r['rms_thrust_effort_n']:.3f}")
    add("effort: RMS tilt command rad", lambda r: f"{r['rms_tilt_command_rad']:.3f}")
    add("TS QP infeasible ticks", lambda r: str(r["qp_failures"]))
    add("controller tick us mean/p99",
        lambda r: f"{r['mean_solve_us']:.0f}/{r['p99_solve_us']:.0f}")
    add("faults", lambda r: str(r["faults"]))
    (console or make_console()).print(table)
