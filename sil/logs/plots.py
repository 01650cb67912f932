"""Figures (matplotlib, Agg backend, PNG files)."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np

__all__ = ["COMPARISON_FIGURES", "FLIGHT_FIGURES", "plot_comparison", "plot_flight", "plot_poles"]


def plot_poles(report: dict[str, Any], path: Path) -> Path:
    """Figure 10: closed-loop poles of TS and RS, RMPC and IMPC, with the unit and beta circles."""
    fig, axes = plt.subplots(1, 2, figsize=(10, 5))
    circle = np.linspace(0.0, 2.0 * np.pi, 400)
    for ax, sub, title in zip(axes, ("ts", "rs"), ("TS", "RS"), strict=True):
        ax.plot(np.cos(circle), np.sin(circle), "k-", lw=1, label="unit circle")
        beta = report[sub]["impc"]["beta"]
        ax.plot(beta * np.cos(circle), beta * np.sin(circle), "g--", lw=1,
                label=f"beta = {beta:g}")
        for kind, marker, colour in (("rmpc", "x", "tab:red"), ("impc", "o", "tab:blue")):
            poles = np.array(report[sub][kind]["poles"])
            ax.scatter(poles.real, poles.imag, marker=marker, color=colour,
                       facecolors="none" if marker == "o" else colour,
                       label=f"{kind.upper()} (rho = {report[sub][kind]['spectral_radius']:.3f})")
        ax.set_aspect("equal")
        ax.set_xlim(-1.1, 1.1)
        ax.set_ylim(-1.1, 1.1)
        ax.set_xlabel("Re z")
        ax.set_ylabel("Im z")
        ax.set_title(f"{title} closed-loop poles (tuning {report['tuning']})")
        ax.grid(True, alpha=0.3)
        ax.legend(loc="lower left", fontsize=8)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


# ------------------------------------------------------------------------- flight figures
#: File names of :func:`plot_flight`, in order (one figure each).
FLIGHT_FIGURES = (
    "trajectories_3d.png", "tracking_xyz.png", "distances_xyz.png", "angles.png",
    "inputs.png", "tick_times.png", "state_bounds.png",
)
_AXES = ("x", "y", "z")
_MAX_PAIRS = 12


def _save(fig: Any, path: Path) -> Path:
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _colour(i: int) -> Any:
    return plt.get_cmap("tab10")(i % 10)


def _tracked_per_axis(
    t: np.ndarray, actual: np.ndarray, wanted: np.ndarray, ylabels: tuple[str, ...],
    wanted_name: str, title: str,
) -> Any:
    """One panel per axis: each UAV's ``actual[:, i, a]`` (solid) and ``wanted`` (dashed)."""
    n = actual.shape[1]
    fig, axes = plt.subplots(len(ylabels), 1, figsize=(10, 9), sharex=True)
    for a, ax in enumerate(axes):
        for i in range(n):
            ax.plot(t, actual[:, i, a], color=_colour(i), lw=1.2, label=f"UAV {i + 1}")
            ax.plot(t, wanted[:, i, a], color=_colour(i), lw=0.9, ls="--",
                    label=f"UAV {i + 1} {wanted_name}")
        ax.set_ylabel(ylabels[a])
        ax.grid(True, alpha=0.3)
    axes[0].set_title(title)
    axes[0].legend(fontsize=7, ncol=min(2 * n, 6))
    axes[-1].set_xlabel("time [s]")
    return fig


def plot_flight(summary: Any, out_dir: Path) -> list[Path]:
    """The figures of one flight log (in the spirit of the paper's Figures 5-17), as PNGs.

    Parameters
    ----------
    summary : sil.logs.info.LogSummary
    out_dir : Path
        Created if needed; one file per name of :data:`FLIGHT_FIGURES`.

    Returns
    -------
    list of Path
        The files written, in :data:`FLIGHT_FIGURES` order.
    """
    flight = summary.flight
    title = (f"{flight.scenario.name} · {flight.controller.upper()} · tuning "
             f"{flight.tuning.name} · {flight.n_uavs} UAVs")
    t = flight.time_s
    n = flight.n_uavs
    written = []

    fig = plt.figure(figsize=(8, 7))
    ax = fig.add_subplot(projection="3d")
    for i in range(n):
        p, r = flight.states[:, i, :3], flight.references[:, i]
        ax.plot(p[:, 0], p[:, 1], p[:, 2], color=_colour(i), lw=1.5, label=f"UAV {i + 1}")
        ax.plot(r[:, 0], r[:, 1], r[:, 2], color=_colour(i), lw=1, ls="--",
                label=f"UAV {i + 1} reference")
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    ax.set_title(f"3-D trajectories and references\n{title}")
    ax.legend(fontsize=7, ncol=2 if n > 4 else 1)
    written.append(_save(fig, out_dir / FLIGHT_FIGURES[0]))

    written.append(_save(_tracked_per_axis(
        t, flight.states[:, :, :3], flight.references, ("x [m]", "y [m]", "z [m]"), "reference",
        f"Position tracking per axis\n{title}"), out_dir / FLIGHT_FIGURES[1]))

    graph = flight.scenario.formation(n)
    pairs = [(i, j) for i in range(n) for j in range(i + 1, n) if graph.adjacency[i, j] > 0]
    shown = pairs[:_MAX_PAIRS]
    fig, axes = plt.subplots(3, 1, figsize=(10, 9), sharex=True)
    for a, ax in enumerate(axes):
        for k, (i, j) in enumerate(shown):
            d = flight.states[:, j, a] - flight.states[:, i, a]
            want = graph.offsets_m[j, a] - graph.offsets_m[i, a]
            ax.plot(t, d, color=_colour(k), lw=1.2, label=f"UAV {j + 1} - UAV {i + 1}")
            ax.axhline(want, color=_colour(k), lw=0.8, ls=":")
        ax.set_ylabel(f"{_AXES[a]}_j - {_AXES[a]}_i [m]")
        ax.grid(True, alpha=0.3)
    more = f" (first {len(shown)} of {len(pairs)} linked pairs)" if len(pairs) > len(shown) else ""
    axes[0].set_title(f"Inter-UAV distances per axis, dotted: formation{more}\n{title}")
    axes[0].legend(fontsize=7, ncol=3)
    axes[-1].set_xlabel("time [s]")
    written.append(_save(fig, out_dir / FLIGHT_FIGURES[2]))

    written.append(_save(_tracked_per_axis(
        t, flight.states[:, :, 6:9], flight.targets[:, :, :3],
        ("roll phi [rad]", "pitch theta [rad]", "yaw psi [rad]"), "command",
        f"Rotational subsystem: angles and their commands\n{title}"), out_dir / FLIGHT_FIGURES[3]))

    lim = flight.scenario.limits
    bounds = (lim.thrust_max_n, lim.roll_pitch_input_max, lim.roll_pitch_input_max,
              lim.yaw_input_max)
    labels = ("U1 thrust [N]", "|U2| roll input [N]", "|U3| pitch input [N]",
              "|U4| yaw torque [N m]")
    fig, axes = plt.subplots(4, 1, figsize=(10, 10), sharex=True)
    for a, ax in enumerate(axes):
        for i in range(n):
            ax.plot(t, flight.peak_inputs[:, i, a], color=_colour(i), lw=1.0, label=f"UAV {i + 1}")
        ax.axhline(bounds[a], color="k", ls="--", lw=1, label="bound")
        ax.set_ylabel(labels[a])
        ax.grid(True, alpha=0.3)
    axes[0].set_title(f"Inputs (peak over each TS period) against their bounds\n{title}")
    axes[0].legend(fontsize=7, ncol=min(n + 1, 6))
    axes[-1].set_xlabel("time [s]")
    written.append(_save(fig, out_dir / FLIGHT_FIGURES[4]))

    fig, (ax_t, ax_h) = plt.subplots(1, 2, figsize=(12, 4.5),
                                     gridspec_kw={"width_ratios": [2, 1]})
    period = flight.tuning.translational_period_s
    qp_times = summary.qp_times_us or [np.array([])] * n
    for i, (ticks, us, qp) in enumerate(zip(summary.solve_ticks, summary.solve_times_us,
                                            qp_times, strict=True)):
        if len(us):
            ax_t.plot(ticks * period, us, color=_colour(i), lw=0.6, label=f"UAV {i + 1} tick")
            ax_h.hist(us, bins=50, histtype="step", color=_colour(i), label=f"UAV {i + 1} tick")
        solved = qp > 0.0 if len(qp) == len(ticks) else np.zeros(len(ticks), dtype=bool)
        if solved.any():
            ax_t.plot(ticks[solved] * period, qp[solved], ".", color=_colour(i), ms=2,
                      label=f"UAV {i + 1} QP solve")
            ax_h.hist(qp[solved], bins=50, histtype="step", ls=":", color=_colour(i),
                      label=f"UAV {i + 1} QP")
    ax_t.set_xlabel("time [s]")
    ax_t.set_ylabel("wall time [us]")
    ax_t.set_title("Controller tick per TS tick (line) and its QP solves (dots), wall clock")
    ax_t.grid(True, alpha=0.3)
    if ax_t.get_legend_handles_labels()[0]:  # a log without timing (damaged) has none
        ax_t.legend(fontsize=7, ncol=2)
    ax_h.set_xlabel("wall time [us]")
    ax_h.set_ylabel("ticks")
    ax_h.set_title("distribution (dotted: QP)")
    ax_h.set_yscale("log")
    fig.suptitle(title, fontsize=9)
    written.append(_save(fig, out_dir / FLIGHT_FIGURES[5]))

    written.append(_save(_state_bounds(flight, title), out_dir / FLIGHT_FIGURES[6]))
    return written


def _state_bounds(flight: Any, title: str) -> Any:
    """|v| per axis and the roll and pitch rates against their bounds, softened TS ticks
    marked."""
    lim = flight.scenario.limits
    t, n = flight.time_s, flight.n_uavs
    fig, axes = plt.subplots(2, 1, figsize=(10, 7), sharex=True)
    peaks = flight.state_peaks
    for i in range(n):
        speed = (peaks[:, i, :3].max(axis=1) if peaks is not None
                 else np.abs(flight.states[:, i, 3:6]).max(axis=1))
        rate = (peaks[:, i, 3:5].max(axis=1) if peaks is not None
                else np.abs(flight.states[:, i, 9:11]).max(axis=1))
        axes[0].plot(t, speed, color=_colour(i), lw=1.0, label=f"UAV {i + 1}")
        axes[1].plot(t, rate, color=_colour(i), lw=1.0, label=f"UAV {i + 1}")
        softened = np.array([bool(row[i].softened) for row in flight.diagnostics], dtype=bool)
        if softened.any():
            axes[0].plot(t[softened], speed[softened], "x", color=_colour(i), ms=3,
                         label=f"UAV {i + 1} softened tick")
    axes[0].axhline(lim.velocity_max_m_s, color="k", ls="--", lw=1, label="bound")
    axes[1].axhline(lim.roll_pitch_rate_max_rad_s, color="k", ls="--", lw=1, label="bound")
    for impulse in flight.scenario.impulses:
        for ax in axes:
            ax.axvline(impulse.start_s, color="grey", ls=":", lw=1)
    axes[0].set_ylabel("max(|vx|, |vy|, |vz|) [m/s]")
    axes[1].set_ylabel("max(|phi_dot|, |theta_dot|) [rad/s]")
    marks = ", dotted: impulses" if flight.scenario.impulses else ""
    axes[0].set_title(f"State bounds (peak over each TS period; x: softened ticks{marks})"
                      f"\n{title}")
    axes[0].legend(fontsize=7, ncol=min(2 * n + 1, 6))
    for ax in axes:
        ax.grid(True, alpha=0.3)
    axes[-1].set_xlabel("time [s]")
    return fig


#: File names of :func:`plot_comparison`.
COMPARISON_FIGURES = ("compare_tracking.png", "compare_formation.png", "compare_xyz.png")


def _overlay(summaries: list[tuple[str, Any]], series: Any, ylabel: str, title: str,
             marks: list[float], path: Path) -> Path:
    """One panel: ``series(flight)`` of every run against time, dotted lines at ``marks``."""
    fig, ax = plt.subplots(figsize=(10, 4.5))
    for k, (label, summary) in enumerate(summaries):
        ax.plot(summary.flight.time_s, series(summary.flight), color=_colour(k), lw=1.2,
                label=label)
    for mark in marks:
        ax.axvline(mark, color="grey", ls=":", lw=1)
    ax.set_xlabel("time [s]")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    return _save(fig, path)


def comparison_title(summaries: list[tuple[str, Any]]) -> str:
    """What the compared runs flew: their cases and tunings, said once when shared."""
    def one(summary: Any) -> str:
        return f"{summary.flight.scenario.name}, tuning {summary.spec.tuning}"

    flown = [one(s) for _, s in summaries]
    if len(set(flown)) == 1:
        return f"{flown[0]}: " + " vs ".join(label for label, _ in summaries)
    return " vs ".join(f"{label} ({what})" for (label, _), what in
                       zip(summaries, flown, strict=True))


def plot_comparison(summaries: list[tuple[str, Any]], out_dir: Path) -> list[Path]:
    """Overlaid figures of several flights (``sil compare --plot``).

    Parameters
    ----------
    summaries : list of (label, sil.logs.info.LogSummary)
    out_dir : Path
    """
    impulses = sorted({impulse.start_s for _, s in summaries
                       for impulse in s.flight.scenario.impulses})
    runs = comparison_title(summaries)
    marks = " (dotted: impulses)" if impulses else ""
    written = [
        _overlay(summaries, lambda f: f.tracking_error().max(axis=1),
                 "max over UAVs of |p - R| [m]", f"Tracking error{marks}\n{runs}", impulses,
                 out_dir / COMPARISON_FIGURES[0]),
        _overlay(summaries, lambda f: f.formation_error().max(axis=1),
                 "max over UAVs of formation error [m]",
                 f"Formation error: RMS over neighbours of |(x_i - x_j) - p_ij|\n{runs}", [],
                 out_dir / COMPARISON_FIGURES[1]),
    ]
    fig, axes = plt.subplots(3, 1, figsize=(10, 9), sharex=True)
    for a, ax in enumerate(axes):
        ref = summaries[0][1].flight
        ax.plot(ref.time_s, ref.references[:, 0, a], color="k", ls="--", lw=1,
                label="UAV 1 reference")
        for k, (label, s) in enumerate(summaries):
            ax.plot(s.flight.time_s, s.flight.states[:, 0, a], color=_colour(k), lw=1.2,
                    label=label)
        ax.set_ylabel(f"UAV 1 {_AXES[a]} [m]")
        ax.grid(True, alpha=0.3)
    axes[0].set_title(f"UAV 1 position per axis\n{runs}")
    axes[0].legend(fontsize=8)
    axes[-1].set_xlabel("time [s]")
    written.append(_save(fig, out_dir / COMPARISON_FIGURES[2]))
    return written
