"""Human-readable summaries of a flight and of the analysis (rich tables)."""

from __future__ import annotations

from typing import Any

import numpy as np
from rich.console import Console
from rich.table import Table

from interfaces.types import ANGLES
from sil.run.closed_loop import FlightResult

__all__ = [
    "flight_metrics",
    "format_number",
    "make_console",
    "print_analysis",
    "print_flight_summary",
]


def make_console() -> Console:
    """A console that is wide enough for the tables when output is not a terminal."""
    probe = Console()
    return probe if probe.is_terminal else Console(width=132)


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


def print_flight_summary(result: FlightResult, console: Console | None = None) -> None:
    """Print the per-UAV summary table of a flight."""
    console = console or make_console()
    lim = result.scenario.limits
    table = Table(
        title=f"{result.scenario.name} · {result.controller} · tuning {result.tuning.name} · "
        f"{len(result.time_s)} ticks"
    )
    for column in (
        "UAV", "track RMS m", "formation RMS m", "max |roll|/|pitch| rad",
        f"max U1 N (<={lim.thrust_max_n:g})",
        f"max |U2|,|U3| (<={lim.roll_pitch_input_max:g})",
        f"max |U4| (<={lim.yaw_input_max:g})", "TS QP infeasible",
    ):
        table.add_column(column, justify="right")
    for row in flight_metrics(result):
        table.add_row(
            str(row["uav"]),
            format_number(row["rms_tracking_m"], ".3f"),
            format_number(row["rms_formation_m"], ".3f"),
            f"{row['peak_roll_rad']:.3f} / {row['peak_pitch_rad']:.3f}",
            f"{row['peak_thrust_n']:.2f}",
            f"{max(row['peak_u2'], row['peak_u3']):.3f}",
            f"{row['peak_u4']:.4f}",
            str(row["qp_failures"]),
        )
    console.print(table)
    if result.completed:
        console.print(f"completed {result.time_s[-1] + result.tuning.translational_period_s:.2f} s")
    else:
        console.print(f"[bold red]stopped early:[/] {result.stop_reason}")


def format_number(value: float, spec: str) -> str:
    """``value`` formatted, or "-" when it is not a number (no reference: no tracking error)."""
    return "-" if value != value else format(value, spec)


def print_analysis(report: dict[str, Any], console: Console | None = None) -> None:
    """Print Table 1 (ours beside the paper's) and the pole radii."""
    console = console or Console()
    table = Table(title=f"Table 1 · tuning {report['tuning']}")
    for column in (
        "subsystem", "MPC", "cond(H) ours", "cond(H) paper", "rho receding", "rho DLQR",
        "beta", "inside beta",
    ):
        table.add_column(column, justify="right")
    for sub in ("ts", "rs"):
        for kind in ("rmpc", "impc"):
            e = report[sub][kind]
            paper = report["paper"][sub][kind]["condition_number"]
            if kind == "impc":
                dl = (
                    f"{e['dlqr_sigma_spectral_radius']:.4f} (eq. 34), "
                    f"{e['dlqr_tau_spectral_radius']:.4f} (eq. 29)"
                )
                beta = f"{e['beta']:g}"
                inside = (
                    f"{'yes' if e['receding_inside_beta'] else 'NO'} / "
                    f"{'yes' if e['dlqr_sigma_inside_beta'] else 'NO'}"
                )
            else:
                dl, beta, inside = f"{e['dlqr_spectral_radius']:.4f}", "-", "-"
            table.add_row(
                sub.upper(), kind.upper(), f"{e['condition_number']:.4g}", f"{paper:.5g}",
                f"{e['spectral_radius']:.4f}", dl, beta, inside,
            )
    console.print(table)
    console.print(
        "inside beta: receding-horizon loop / DLQR of eq. 34.  With Nc = 1 the TS Hessian is "
        "(3 x 3) a multiple of the identity, so its condition number is 1 whatever the "
        "weights: the paper's 3.46e3 and 51.56 cannot come from its stated settings."
    )
