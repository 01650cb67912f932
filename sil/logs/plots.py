"""Figures (matplotlib, Agg backend, PNG files).

A figure is written only in a format matplotlib writes (its file's suffix: ``.png``, ``.pdf``,
``.svg`` ...; checked before anything is drawn), never through a symbolic link and never into
what is not a regular file (a FIFO would block): each is an :class:`OSError` whose one-line
``strerror`` says why.
"""

from __future__ import annotations

import errno
import os
import stat
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.colors
import matplotlib.pyplot as plt
import numpy as np
from matplotlib.lines import Line2D
from matplotlib.ticker import FuncFormatter, LogLocator, NullFormatter

from sil.logs.metrics import FORMATION_BAND_M, settled_error

__all__ = [
    "COMPARISON_FIGURES", "ERROR_LOG_FLOOR_M", "ERROR_SPAN_FLOOR_M", "FLIGHT_FIGURES",
    "FORMATION_SNAPSHOTS", "formation_error_figure", "neighbour_pairs", "pair_errors",
    "plot_comparison", "plot_flight", "plot_poles", "save_figure", "series_colour",
    "trajectories_figure",
]


_FIGURE_FLAGS = os.O_WRONLY | os.O_CREAT | os.O_TRUNC | os.O_NOFOLLOW | os.O_NONBLOCK | os.O_CLOEXEC


def _figure_format(path: Path) -> str:
    """The format of the figure file ``path`` (its suffix; ``png`` without one).

    Raises
    ------
    OSError
        matplotlib does not write that format.
    """
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    fmt = path.suffix[1:].lower() or "png"
    supported = FigureCanvasAgg.get_supported_filetypes()
    if fmt not in supported:
        names = ", ".join(f".{name}" for name in sorted(supported))
        raise OSError(errno.EINVAL, f"a figure is written as one of {names}, not .{fmt}")
    return fmt


def _write_figure(fig: Any, path: Path, dpi: int) -> None:
    """Write ``fig`` to ``path`` in the format its suffix names, creating its directory.

    Raises
    ------
    OSError
        The format is not one matplotlib writes, ``path`` is a symbolic link or not a regular
        file, or it cannot be written.
    """
    fmt = _figure_format(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    if os.path.lexists(path):
        mode = os.lstat(path).st_mode
        if stat.S_ISLNK(mode):
            raise OSError(errno.ELOOP, "it is a symbolic link (a figure is never written "
                                       "through one)")
        if not stat.S_ISREG(mode):
            raise OSError(errno.EINVAL, "not a regular file")
    fd = os.open(path, _FIGURE_FLAGS, 0o666)  # a FIFO put there since: ENXIO, not a wait
    with os.fdopen(fd, "wb") as stream:
        if not stat.S_ISREG(os.fstat(fd).st_mode):
            raise OSError(errno.EINVAL, "not a regular file")
        os.set_blocking(fd, True)
        fig.savefig(stream, dpi=dpi, format=fmt)


def plot_poles(report: dict[str, Any], path: Path) -> Path:
    """Figure 10: closed-loop poles of TS and RS, RMPC and IMPC, with the unit and beta circles.

    Raises
    ------
    OSError
        ``path`` cannot be written as a figure (:func:`_write_figure`; its format is checked
        before anything is drawn).
    """
    _figure_format(path)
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
    try:
        _write_figure(fig, path, 120)
    finally:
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


def save_figure(fig: Any, path: Path) -> Path:
    """Lay ``fig`` out, write it to ``path`` and close it (even when writing fails).

    Parameters
    ----------
    fig : matplotlib.figure.Figure
    path : Path
        Its suffix names the format (``.png``, ``.svg``, ``.pdf``); a symbolic link or
        anything but a regular file there is refused, never written through.

    Returns
    -------
    Path
        ``path``.
    """
    try:
        fig.tight_layout()
        _write_figure(fig, path, 110)
    finally:
        plt.close(fig)
    return path


def series_colour(i: int) -> Any:
    """The colour of the ``i``-th series (a UAV, a pair, a controller): matplotlib's
    ``tab10``, cycled."""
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
            ax.plot(t, actual[:, i, a], color=series_colour(i), lw=1.2, label=f"UAV {i + 1}")
            ax.plot(t, wanted[:, i, a], color=series_colour(i), lw=0.9, ls="--",
                    label=f"UAV {i + 1} {wanted_name}")
        ax.set_ylabel(ylabels[a])
        ax.grid(True, alpha=0.3)
    axes[0].set_title(title)
    axes[0].legend(fontsize=7, ncol=min(2 * n, 6))
    axes[-1].set_xlabel("time [s]")
    return fig


# ---------------------------------------------------------------------- formation figures
#: The per-axis formation-error panels span at least +-1 cm: a near-constant error is drawn
#: flat at zero, never autoscaled to its 1e-12 m rounding noise.
ERROR_SPAN_FLOOR_M = 0.01
#: The floor of the log panel of ``|e_ij|``: an error below 1 mm is drawn at 1 mm.
ERROR_LOG_FLOOR_M = 1e-3
#: Instants at which :func:`trajectories_figure` draws the formation (start to end, evenly).
FORMATION_SNAPSHOTS = 5
_LINESTYLES = ("-", "--", "-.", ":")


def neighbour_pairs(flight: Any) -> list[tuple[int, int]]:
    """The edges ``(i, j)``, ``i < j``, of the flight's formation graph (0-based UAVs).

    Parameters
    ----------
    flight : sil.simulation.closed_loop.FlightResult

    Returns
    -------
    list of (int, int)
    """
    n = flight.n_uavs
    adjacency = flight.scenario.formation(n).adjacency
    return [(i, j) for i in range(n) for j in range(i + 1, n) if adjacency[i, j] > 0]


def pair_errors(flight: Any, pairs: list[tuple[int, int]]) -> np.ndarray:
    """The formation error of each pair: ``e_ij = (p_i - p_j) - (p_i* - p_j*)`` [m].

    The error the consensus law (paper eq. 8) drives to zero; ``sil info``'s formation RMS is
    the RMS of its norm over each vehicle's neighbours.

    Parameters
    ----------
    flight : sil.simulation.closed_loop.FlightResult
    pairs : list of (int, int)
        0-based UAV pairs, as :func:`neighbour_pairs`.

    Returns
    -------
    ndarray of shape (K, len(pairs), 3)
        Per tick and pair, the error along x, y and z.
    """
    offsets = flight.scenario.formation(flight.n_uavs).offsets_m
    i, j = np.array(pairs, dtype=int).reshape(-1, 2).T
    p = flight.states[:, :, :3]
    return (p[:, i] - p[:, j]) - (offsets[i] - offsets[j])


def _length(metres: float, spec: str = ".2g") -> str:
    """A length in the unit that reads best: mm, cm or m."""
    if metres < 0.01:
        return f"{metres * 1e3:{spec}} mm"
    if metres < 1.0:
        return f"{metres * 1e2:{spec}} cm"
    return f"{metres:{spec}} m"


def _mark_impulses(axes: Any, flight: Any) -> str:
    """A dotted vertical line on every axes at each impulse within the flight; the title's
    note (empty without one)."""
    end = flight.time_s[-1] if len(flight.time_s) else -np.inf
    starts = [impulse.start_s for impulse in flight.scenario.impulses if impulse.start_s <= end]
    for start in starts:
        for ax in axes:
            ax.axvline(start, color="grey", ls=":", lw=1)
    return ", dotted: impulses" if starts else ""


def _mark_settled(axes: Any, flight: Any) -> str:
    """The formation's settling, as the flight summary has it (:func:`settled_error` of every
    UAV's formation error, band :data:`FORMATION_BAND_M`): a vertical line on every axes when
    it settled after the start; returns the legend's words for it."""
    band = _length(FORMATION_BAND_M, "g")
    t = flight.time_s
    settled = settled_error(t, flight.formation_error()).settled_s if len(t) else None
    if settled is None:
        return f"not settled: some UAV outside {band} at the end"
    if settled == 0.0:
        return f"every UAV within {band} throughout"
    for ax in axes:
        ax.axvline(t[0] + settled, color="k", ls="-.", lw=1)
    return f"settled at {t[0] + settled:.2f} s: every UAV\nwithin {band} from then on"


def _pair_style(k: int) -> dict[str, Any]:
    """Colour and line style of the ``k``-th pair: distinct for up to 20 pairs."""
    return {"color": series_colour(k), "ls": _LINESTYLES[k % len(_LINESTYLES)]}


def _worst_pairs(magnitude: np.ndarray) -> list[int]:
    """Indices of at most ``_MAX_PAIRS`` pairs: those with the largest peak, in pair order."""
    peaks = np.nan_to_num(magnitude, nan=0.0).max(axis=0, initial=0.0)
    return sorted(int(k) for k in np.argsort(-peaks, kind="stable")[:_MAX_PAIRS])


def _pair_label(pair: tuple[int, int], magnitude: np.ndarray) -> str:
    """``UAV i-j``, its peak ``|e_ij|`` and its largest over the last 10 % of the flight."""
    def said(values: np.ndarray) -> str:
        peak = float(np.nan_to_num(values, nan=0.0).max(initial=0.0))
        return "< 0.1 mm" if peak < 1e-4 else _length(peak)

    tail = magnitude[len(magnitude) - max(len(magnitude) // 10, 1):]
    return f"UAV {pair[0] + 1}-{pair[1] + 1}: {said(magnitude)} · {said(tail)}"


def _symmetric_ylim(ax: Any, values: np.ndarray, floor: float) -> None:
    """Limits ``+-max(floor, 1.1 max|values|)`` and plain tick labels (no offset, no 1e-12)."""
    finite = np.abs(values[np.isfinite(values)])
    half = max(floor, 1.1 * float(finite.max(initial=0.0)))
    ax.set_ylim(-half, half)
    ax.ticklabel_format(axis="y", style="plain", useOffset=False)


def _log_error_axis(ax: Any, top: float) -> None:
    """A log axis of ``|e_ij|`` from below the floor to ``top``, labelled in mm, cm and m, with
    the formation's band (:data:`FORMATION_BAND_M`) dashed and shaded."""
    ax.set_yscale("log")
    ax.set_ylim(ERROR_LOG_FLOOR_M / 2.0, top)
    ax.axhspan(ERROR_LOG_FLOOR_M, FORMATION_BAND_M, color="tab:green", alpha=0.07, lw=0)
    ax.axhline(FORMATION_BAND_M, color="k", ls="--", lw=1,
               label=f"{_length(FORMATION_BAND_M, 'g')}: the formation's band (sil run, "
                     "sil info)")
    ax.axhspan(ERROR_LOG_FLOOR_M / 2.0, ERROR_LOG_FLOOR_M, color="grey", alpha=0.15, lw=0)
    ax.text(0.005, 0.02, f"below {_length(ERROR_LOG_FLOOR_M, 'g')}: drawn at "
            f"{_length(ERROR_LOG_FLOOR_M, 'g')}", transform=ax.transAxes, fontsize=7,
            color="dimgrey", va="bottom")
    ax.yaxis.set_major_locator(LogLocator(base=10.0))
    ax.yaxis.set_major_formatter(FuncFormatter(lambda v, _: _length(v, "g")))
    ax.yaxis.set_minor_formatter(NullFormatter())


def formation_error_figure(flight: Any, title: str) -> Any:
    """Did the formation hold: each neighbour pair's formation error against time.

    The top panel is ``|e_ij|`` on a log axis (the transient and the hold after it, in mm, cm
    and m; below :data:`ERROR_LOG_FLOOR_M` drawn at the floor, shaded); the three below are its
    x, y and z components about a zero line, on symmetric axes of at least
    :data:`ERROR_SPAN_FLOOR_M`.  With more than 12 pairs, the 12 with the largest peak.

    Parameters
    ----------
    flight : sil.simulation.closed_loop.FlightResult
    title : str
        The run, for the second line of the title.

    Returns
    -------
    matplotlib.figure.Figure
    """
    pairs = neighbour_pairs(flight)
    errors = pair_errors(flight, pairs)
    magnitude = np.linalg.norm(errors, axis=2)
    shown = _worst_pairs(magnitude)
    t = flight.time_s
    fig, axes = plt.subplots(4, 1, figsize=(11, 10.5), sharex=True,
                             gridspec_kw={"height_ratios": [1.6, 1, 1, 1]})
    for k, column in enumerate(shown):
        axes[0].plot(t, np.maximum(magnitude[:, column], ERROR_LOG_FLOOR_M), lw=1.2,
                     label=_pair_label(pairs[column], magnitude[:, column]), **_pair_style(k))
        for a, ax in enumerate(axes[1:]):
            ax.plot(t, errors[:, column, a], lw=1.1, **_pair_style(k))
    peak = float(np.nan_to_num(magnitude[:, shown], nan=0.0).max(initial=0.0))
    _log_error_axis(axes[0], max(0.1, 2.0 * peak))
    axes[0].set_ylabel("|e_ij| (log)")
    for a, ax in enumerate(axes[1:]):
        ax.axhline(0.0, color="k", lw=0.8, zorder=1)
        _symmetric_ylim(ax, errors[:, shown, a], ERROR_SPAN_FLOOR_M)
        ax.set_ylabel(f"e_ij along {_AXES[a]} [m]")
    for ax in axes:
        ax.grid(True, alpha=0.3)
    settling = _mark_settled(axes, flight)
    notes = (f", the {len(shown)} of {len(pairs)} linked pairs with the largest peak"
             if len(pairs) > len(shown) else "") + _mark_impulses(axes, flight)
    notes = f"\n({notes.removeprefix(', ')})" if notes else ""
    axes[0].set_title("Formation error per linked pair: e_ij = (p_i - p_j) - (p_i* - p_j*)"
                      f"{notes}\n{title}")
    if not pairs:
        axes[0].text(0.5, 0.5, "no linked pairs: the formation graph has no edge",
                     transform=axes[0].transAxes, ha="center", color="dimgrey")
    handles, labels = axes[0].get_legend_handles_labels()
    handles.append(Line2D([], [], color="k", lw=1, ls="-." if "settled at" in settling
                          else "none"))
    axes[0].legend(handles, [*labels, settling], loc="upper left", bbox_to_anchor=(1.01, 1.0),
                   fontsize=7, title="UAV pair: peak |e_ij| ·\nmax over the last 10 %",
                   title_fontsize=7, alignment="left")
    axes[-1].set_xlabel("time [s]")
    return fig


def _snapshot_ticks(ticks: int) -> list[int]:
    """:data:`FORMATION_SNAPSHOTS` ticks from the first to the last, evenly spaced."""
    if ticks == 0:
        return []
    evenly = np.linspace(0, ticks, FORMATION_SNAPSHOTS).round().astype(int)
    return sorted({min(int(k), ticks - 1) for k in evenly})


def _draw_formation(ax: Any, positions: np.ndarray, pairs: list[tuple[int, int]],
                    shade: Any, time_s: float, lift_m: float) -> None:
    """The formation at one instant: its graph's edges (one line), a marker per vehicle in its
    colour, and the time ``lift_m`` above its centre."""
    edges = np.full((3 * len(pairs), 3), np.nan)  # a NaN row between segments breaks the line
    for e, (i, j) in enumerate(pairs):
        edges[3 * e], edges[3 * e + 1] = positions[i], positions[j]
    ax.plot(edges[:, 0], edges[:, 1], edges[:, 2], color=shade, lw=1.4,
            label=f"formation at t = {time_s:.4g} s")
    ax.scatter(positions[:, 0], positions[:, 1], positions[:, 2], s=22, depthshade=False,
               c=[series_colour(i) for i in range(len(positions))], edgecolors=[shade])
    centre = positions.mean(axis=0)
    ax.text(centre[0], centre[1], positions[:, 2].max() + lift_m, f"t = {time_s:.4g} s",
            color=shade, fontsize=8, ha="center", va="bottom",
            bbox={"facecolor": "white", "alpha": 0.75, "edgecolor": "none", "pad": 1.0})


def _equal_aspect_3d(ax: Any, points: np.ndarray) -> float:
    """Equal scale on x, y and z around ``points``; a flat axis keeps a fifth of the largest
    span (at least 1 m) so that the box keeps some depth.  Returns the z span [m]."""
    finite = points[np.isfinite(points).all(axis=1)]
    if not len(finite):
        return 1.0
    low, high = finite.min(axis=0), finite.max(axis=0)
    span = high - low
    span = 1.08 * np.maximum(span, max(0.2 * float(span.max()), 1.0))
    centre = (low + high) / 2.0
    ax.set_xlim(centre[0] - span[0] / 2, centre[0] + span[0] / 2)
    ax.set_ylim(centre[1] - span[1] / 2, centre[1] + span[1] / 2)
    ax.set_zlim(centre[2] - span[2] / 2, centre[2] + span[2] / 2)
    ax.set_box_aspect(tuple(span))
    return float(span[2])


def _darker(colour: Any) -> tuple[float, float, float]:
    """``colour`` halfway to black: a reference drawn over its own path stays visible."""
    r, g, b = matplotlib.colors.to_rgb(colour)
    return (r / 2.0, g / 2.0, b / 2.0)


def trajectories_figure(flight: Any, title: str) -> Any:
    """Each UAV's flown path (solid) and reference (dashed) in 3-D, and the formation's shape
    (its graph's edges, a marker per vehicle) at :data:`FORMATION_SNAPSHOTS` instants.

    Parameters
    ----------
    flight : sil.simulation.closed_loop.FlightResult
    title : str
        The run, for the second line of the title.

    Returns
    -------
    matplotlib.figure.Figure
        A 3-D axes, equal scale on x, y and z, and beside it an axes holding only the legend.
    """
    fig = plt.figure(figsize=(12, 7))
    grid = fig.add_gridspec(1, 2, width_ratios=[4.2, 1])
    ax = fig.add_subplot(grid[0], projection="3d")
    n = flight.n_uavs
    for i in range(n):
        p, r = flight.states[:, i, :3], flight.references[:, i]
        ax.plot(p[:, 0], p[:, 1], p[:, 2], color=series_colour(i), lw=2.4, alpha=0.75,
                label=f"UAV {i + 1}")
        ax.plot(r[:, 0], r[:, 1], r[:, 2], color=_darker(series_colour(i)), lw=1, ls="--",
                label=f"UAV {i + 1} reference")
    z_span = _equal_aspect_3d(ax, np.concatenate([flight.states[:, :, :3].reshape(-1, 3),
                                                  flight.references.reshape(-1, 3)]))
    pairs = neighbour_pairs(flight)
    ticks = _snapshot_ticks(len(flight.time_s))
    shades = plt.get_cmap("Greys")(np.linspace(0.5, 1.0, max(len(ticks), 1)))
    for k, shade in zip(ticks, shades, strict=False):
        _draw_formation(ax, flight.states[k, :, :3], pairs, shade, float(flight.time_s[k]),
                        0.12 * z_span)
    ax.set_xlabel("x [m]")
    ax.set_ylabel("y [m]")
    ax.set_zlabel("z [m]")
    ax.set_title(f"3-D trajectories (solid), references (dashed), the formation at "
                 f"{len(ticks)} instants (equal scale)\n{title}")
    legend = fig.add_subplot(grid[1])
    legend.axis("off")
    legend.legend(handles=list(ax.lines), loc="center left", fontsize=7,
                  ncol=2 if n > 12 else 1)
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

    written.append(save_figure(trajectories_figure(flight, title), out_dir / FLIGHT_FIGURES[0]))

    written.append(save_figure(_tracked_per_axis(
        t, flight.states[:, :, :3], flight.references, ("x [m]", "y [m]", "z [m]"), "reference",
        f"Position tracking per axis\n{title}"), out_dir / FLIGHT_FIGURES[1]))

    written.append(save_figure(formation_error_figure(flight, title), out_dir / FLIGHT_FIGURES[2]))

    written.append(save_figure(_tracked_per_axis(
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
            ax.plot(t, flight.peak_inputs[:, i, a], color=series_colour(i), lw=1.0,
                    label=f"UAV {i + 1}")
        ax.axhline(bounds[a], color="k", ls="--", lw=1, label="bound")
        ax.set_ylabel(labels[a])
        ax.grid(True, alpha=0.3)
    axes[0].set_title(f"Inputs (peak over each TS period) against their bounds\n{title}")
    axes[0].legend(fontsize=7, ncol=min(n + 1, 6))
    axes[-1].set_xlabel("time [s]")
    written.append(save_figure(fig, out_dir / FLIGHT_FIGURES[4]))

    fig, (ax_t, ax_h) = plt.subplots(1, 2, figsize=(12, 4.5),
                                     gridspec_kw={"width_ratios": [2, 1]})
    period = flight.tuning.translational_period_s
    qp_times = summary.qp_times_us or [np.array([])] * n
    for i, (ticks, us, qp) in enumerate(zip(summary.solve_ticks, summary.solve_times_us,
                                            qp_times, strict=True)):
        if len(us):
            ax_t.plot(ticks * period, us, color=series_colour(i), lw=0.6, label=f"UAV {i + 1} tick")
            ax_h.hist(us, bins=50, histtype="step", color=series_colour(i),
                      label=f"UAV {i + 1} tick")
        solved = qp > 0.0 if len(qp) == len(ticks) else np.zeros(len(ticks), dtype=bool)
        if solved.any():
            ax_t.plot(ticks[solved] * period, qp[solved], ".", color=series_colour(i), ms=2,
                      label=f"UAV {i + 1} QP solve")
            ax_h.hist(qp[solved], bins=50, histtype="step", ls=":", color=series_colour(i),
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
    written.append(save_figure(fig, out_dir / FLIGHT_FIGURES[5]))

    written.append(save_figure(_state_bounds(flight, title), out_dir / FLIGHT_FIGURES[6]))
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
        axes[0].plot(t, speed, color=series_colour(i), lw=1.0, label=f"UAV {i + 1}")
        axes[1].plot(t, rate, color=series_colour(i), lw=1.0, label=f"UAV {i + 1}")
        softened = np.array([bool(row[i].softened) for row in flight.diagnostics], dtype=bool)
        if softened.any():
            axes[0].plot(t[softened], speed[softened], "x", color=series_colour(i), ms=3,
                         label=f"UAV {i + 1} softened tick")
    axes[0].axhline(lim.velocity_max_m_s, color="k", ls="--", lw=1, label="bound")
    axes[1].axhline(lim.roll_pitch_rate_max_rad_s, color="k", ls="--", lw=1, label="bound")
    marks = _mark_impulses(axes, flight)
    axes[0].set_ylabel("max(|vx|, |vy|, |vz|) [m/s]")
    axes[1].set_ylabel("max(|phi_dot|, |theta_dot|) [rad/s]")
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
        ax.plot(summary.flight.time_s, series(summary.flight), color=series_colour(k), lw=1.2,
                label=label)
    for mark in marks:
        ax.axvline(mark, color="grey", ls=":", lw=1)
    ax.set_xlabel("time [s]")
    ax.set_ylabel(ylabel)
    ax.set_title(title)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    return save_figure(fig, path)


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
            ax.plot(s.flight.time_s, s.flight.states[:, 0, a], color=series_colour(k), lw=1.2,
                    label=label)
        ax.set_ylabel(f"UAV 1 {_AXES[a]} [m]")
        ax.grid(True, alpha=0.3)
    axes[0].set_title(f"UAV 1 position per axis\n{runs}")
    axes[0].legend(fontsize=8)
    axes[-1].set_xlabel("time [s]")
    written.append(save_figure(fig, out_dir / COMPARISON_FIGURES[2]))
    return written
