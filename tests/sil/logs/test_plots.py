"""``sil plot``'s formation figures: did the formation hold, and what shape did it fly.

The logs come from real in-process runs of 8 s: Case 1 with four UAVs in a line (the formation
holds to about 1e-9 m, the near-constant signal that used to autoscale to 1e-12 m) and Case 2
with three (a 10 cm formation transient at the start).
"""

from __future__ import annotations

import dataclasses
import os
import subprocess
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import matplotlib.image
import matplotlib.pyplot as plt
import numpy as np
import pytest
from sil_processes import SIL, WORK_DIR

from sil.logs.info import summarize_log
from sil.logs.metrics import FORMATION_BAND_M
from sil.logs.plots import (
    ERROR_LOG_FLOOR_M,
    ERROR_SPAN_FLOOR_M,
    FLIGHT_FIGURES,
    FORMATION_SNAPSHOTS,
    formation_error_figure,
    neighbour_pairs,
    pair_errors,
    plot_flight,
    trajectories_figure,
)
from sil.wire.results import FlightResult

DURATION_S = 8.0
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"
RUNS = {
    "line4": ("--case", "1", "--uavs", "4", "--formation", "line"),
    "case2": ("--case", "2", "--uavs", "3"),
}


@pytest.fixture(scope="module")
def logs(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """One real in-process log per entry of :data:`RUNS`."""
    directory = tmp_path_factory.mktemp("plots")
    out = {}
    for name, args in RUNS.items():
        out[name] = directory / f"{name}.mcap"
        run = subprocess.run(
            [*SIL, "run", "--inprocess", *args, "--duration", str(DURATION_S), "--log",
             str(out[name])],
            cwd=WORK_DIR, capture_output=True, text=True, timeout=300, env=dict(os.environ))
        assert run.returncode == 0, run.stderr
    return out


@pytest.fixture(scope="module")
def flights(logs: dict[str, Path]) -> dict[str, FlightResult]:
    return {name: summarize_log(path).flight for name, path in logs.items()}


@pytest.fixture
def figures() -> Iterator[list[Any]]:
    """Figures a test made, closed at teardown."""
    made: list[Any] = []
    yield made
    for fig in made:
        plt.close(fig)


def drawn(figures: list[Any], fig: Any) -> Any:
    """``fig``, drawn (so that its tick labels and offset texts exist), closed at teardown."""
    figures.append(fig)
    fig.canvas.draw()
    return fig


# -------------------------------------------------------------------------------- the files
def test_plot_flight_writes_every_figure_as_a_png(logs: dict[str, Path], tmp_path: Path) -> None:
    paths = plot_flight(summarize_log(logs["line4"]), tmp_path / "figs")
    assert [p.name for p in paths] == list(FLIGHT_FIGURES)
    assert "distances_xyz.png" in FLIGHT_FIGURES and "trajectories_3d.png" in FLIGHT_FIGURES
    for path in paths:
        assert path.parent == tmp_path / "figs"
        assert path.read_bytes()[:8] == PNG_MAGIC
        height, width, _ = matplotlib.image.imread(path).shape
        assert width > 800 and height > 400


# ------------------------------------------------------------------- the formation error
def test_pair_errors_are_the_formation_error_that_sil_info_reports(
        flights: dict[str, FlightResult]) -> None:
    flight = flights["case2"]
    pairs = neighbour_pairs(flight)
    assert pairs == [(0, 1), (0, 2), (1, 2)]  # Case 2: a complete graph of three
    errors = pair_errors(flight, pairs)
    assert errors.shape == (len(flight.time_s), 3, 3)
    # Per vehicle, the RMS over its neighbours of |e_ij| is FlightResult.formation_error().
    squared = np.linalg.norm(errors, axis=2) ** 2
    per_uav = np.sqrt(np.stack([(squared[:, 0] + squared[:, 1]) / 2,
                                (squared[:, 0] + squared[:, 2]) / 2,
                                (squared[:, 1] + squared[:, 2]) / 2], axis=1))
    np.testing.assert_allclose(per_uav, flight.formation_error(), atol=1e-12)
    # And the sign: e_12 = (p_1 - p_2) - (p_1* - p_2*), at the first tick.
    offsets = flight.scenario.formation(3).offsets_m
    p = flight.states[0, :, :3]
    np.testing.assert_allclose(errors[0, 0], (p[0] - p[1]) - (offsets[0] - offsets[1]))
    assert np.linalg.norm(errors[0], axis=1).max() > 0.05  # Case 2 starts out of formation


def pair_texts(fig: Any) -> list[str]:
    """The legend entries of the formation-error figure that name a pair."""
    return [t.get_text() for t in fig.axes[0].get_legend().get_texts()
            if t.get_text().startswith("UAV ")]


def component_axes(fig: Any) -> list[Any]:
    """The x, y and z panels of the formation-error figure (the log panel is the first)."""
    return [ax for ax in fig.axes if ax.get_ylabel().startswith("e_ij along")]


@pytest.mark.parametrize("name", list(RUNS))
def test_the_error_axes_keep_a_meaningful_scale(flights: dict[str, FlightResult], name: str,
                                                figures: list[Any]) -> None:
    flight = flights[name]
    fig = drawn(figures, formation_error_figure(flight, "test"))
    errors = pair_errors(flight, neighbour_pairs(flight))
    panels = component_axes(fig)
    assert [ax.get_ylabel() for ax in panels] == [f"e_ij along {a} [m]" for a in "xyz"]
    for a, ax in enumerate(panels):
        low, high = ax.get_ylim()
        assert low == pytest.approx(-high)  # symmetric about the zero line
        assert high >= ERROR_SPAN_FLOOR_M
        assert high >= np.abs(errors[:, :, a]).max()  # every sample inside the axes
        assert ax.yaxis.get_offset_text().get_text() == ""
        labels = [label.get_text() for label in ax.get_yticklabels()]
        assert labels and not any("e" in text or "×" in text for text in labels), labels
        zero = [line for line in ax.lines if line.get_color() == "k"
                and np.all(np.asarray(line.get_ydata()) == 0.0)]
        assert len(zero) == 1
    log_panel = fig.axes[0]
    assert log_panel.get_yscale() == "log"
    low, high = log_panel.get_ylim()
    assert low < ERROR_LOG_FLOOR_M and high >= 0.1
    assert [t.get_text() for t in log_panel.get_yticklabels() if low <= t.get_position()[1]
            <= high] == ["1 mm", "1 cm", "10 cm"]
    pair_lines = [line for line in log_panel.lines if line.get_label().startswith("UAV ")]
    assert len(pair_lines) == len(neighbour_pairs(flight))
    for line in pair_lines:
        assert np.min(line.get_ydata()) >= ERROR_LOG_FLOOR_M  # the floor, never 1e-12


def test_a_formation_that_held_is_drawn_flat_on_the_floor(flights: dict[str, FlightResult],
                                                          figures: list[Any]) -> None:
    """The line of four holds to about 1e-9 m: the axes stay at +-1 cm, not +-1e-9."""
    flight = flights["line4"]
    assert np.linalg.norm(pair_errors(flight, neighbour_pairs(flight)), axis=2).max() < 1e-4
    fig = drawn(figures, formation_error_figure(flight, "test"))
    for ax in component_axes(fig):
        assert ax.get_ylim()[1] == pytest.approx(ERROR_SPAN_FLOOR_M)
    for line in fig.axes[0].lines:
        if line.get_label().startswith("UAV "):
            np.testing.assert_allclose(line.get_ydata(), ERROR_LOG_FLOOR_M)


def test_pairs_are_told_apart_by_colour_and_line_style(flights: dict[str, FlightResult],
                                                       figures: list[Any]) -> None:
    flight = flights["line4"]
    pairs = neighbour_pairs(flight)
    assert len(pairs) == 6  # four UAVs, a complete graph
    fig = drawn(figures, formation_error_figure(flight, "test"))
    legend = fig.axes[0].get_legend()
    texts = pair_texts(fig)
    assert [text.split(":")[0] for text in texts] == [f"UAV {i + 1}-{j + 1}" for i, j in pairs]
    assert all(text.endswith("< 0.1 mm · < 0.1 mm") for text in texts)
    # The legend is outside the plotting area, to its right.
    assert legend.get_window_extent().x0 >= fig.axes[0].get_window_extent().x1
    for ax in [fig.axes[0], *component_axes(fig)]:
        styles = {(str(line.get_color()), line.get_linestyle()) for line in ax.lines
                  if line.get_color() != "k"}  # not the zero line
        assert len(styles) == 6


def test_case_2_shows_its_transient_and_its_impulses(flights: dict[str, FlightResult],
                                                     figures: list[Any]) -> None:
    flight = flights["case2"]
    fig = drawn(figures, formation_error_figure(flight, "test"))
    peaks = [text.split(": ")[1].split(" · ")[0] for text in pair_texts(fig)]
    assert all(peak.endswith(" cm") and float(peak.split()[0]) >= 5 for peak in peaks), peaks
    # The 8 s flight holds no impulse (Case 2's first is at 13 s): none is marked.
    assert "impulses" not in fig.axes[0].get_title()
    assert not [line for line in fig.axes[0].lines if line.get_linestyle() == ":"
                and line.get_color() == "grey"]


def settling_lines(ax: Any) -> list[Any]:
    return [line for line in ax.lines if line.get_color() == "k" and line.get_linestyle() == "-."]


@pytest.mark.parametrize("name", list(RUNS))
def test_the_band_and_the_settling_are_those_of_the_flight_summary(
        logs: dict[str, Path], name: str, figures: list[Any]) -> None:
    summary = summarize_log(logs[name])
    fig = drawn(figures, formation_error_figure(summary.flight, "test"))
    log_panel = fig.axes[0]
    (band,) = [line for line in log_panel.lines if line.get_linestyle() == "--"
               and line.get_color() == "k"]
    assert list(band.get_ydata()) == [FORMATION_BAND_M, FORMATION_BAND_M]
    texts = [t.get_text() for t in log_panel.get_legend().get_texts()]
    assert "5 cm: the formation's band (sil run, sil info)" in texts
    # sil info's per-UAV "settled at": the formation settled when its last UAV did.
    settled = max(row["formation_settled"]["settled_s"] for row in summary.uav_metrics())
    if name == "line4":
        assert settled == 0.0 and "every UAV within 5 cm throughout" in texts
        assert not settling_lines(log_panel)
        return
    assert 0.5 < settled < 4.0  # Case 2 starts 10-14 cm out of formation
    assert f"settled at {settled:.2f} s: every UAV\nwithin 5 cm from then on" in texts
    for ax in fig.axes:
        (line,) = settling_lines(ax)
        assert list(line.get_xdata()) == [pytest.approx(settled)] * 2


# ---------------------------------------------------------------------- the 3-D figure
def snapshot_time(label: str) -> float:
    return float(label.removeprefix("formation at t = ").removesuffix(" s"))


@pytest.mark.parametrize("name", list(RUNS))
def test_trajectories_show_each_reference_and_the_formation_at_a_few_instants(
        flights: dict[str, FlightResult], name: str, figures: list[Any]) -> None:
    flight = flights[name]
    fig = drawn(figures, trajectories_figure(flight, "test"))
    (ax,) = [ax for ax in fig.axes if ax.name == "3d"]
    n = flight.n_uavs
    labels = [line.get_label() for line in ax.lines]
    for i in range(n):
        (path,) = [line for line in ax.lines if line.get_label() == f"UAV {i + 1}"]
        (reference,) = [line for line in ax.lines
                        if line.get_label() == f"UAV {i + 1} reference"]
        assert path.get_linestyle() == "-" and reference.get_linestyle() == "--"
        np.testing.assert_allclose(np.stack(reference.get_data_3d(), axis=1),
                                   flight.references[:, i])
        np.testing.assert_allclose(np.stack(path.get_data_3d(), axis=1), flight.states[:, i, :3])
    snapshots = [line for line in ax.lines if line.get_label().startswith("formation at t = ")]
    assert len(snapshots) == FORMATION_SNAPSHOTS
    assert len(labels) == 2 * n + FORMATION_SNAPSHOTS
    times = [snapshot_time(line.get_label()) for line in snapshots]
    assert times == [0.0, 2.0, 4.0, 6.0, pytest.approx(DURATION_S - 0.05)]
    pairs = neighbour_pairs(flight)
    for line, time_s in zip(snapshots, times, strict=True):
        tick = int(np.argmin(np.abs(flight.time_s - time_s)))
        points = np.stack(line.get_data_3d(), axis=1).reshape(len(pairs), 3, 3)
        for (i, j), segment in zip(pairs, points, strict=True):  # one segment per graph edge
            np.testing.assert_allclose(segment[0], flight.states[tick, i, :3])
            np.testing.assert_allclose(segment[1], flight.states[tick, j, :3])
            assert np.isnan(segment[2]).all()
    assert [t.get_text() for t in ax.texts] == [f"t = {t:.4g} s" for t in times]
    assert len(ax.collections) == FORMATION_SNAPSHOTS  # a marker per vehicle, per instant
    assert all(len(c.get_offsets()) == n for c in ax.collections)
    # Equal scale: the box's sides are in the ratio of the axes' spans.
    spans = np.array([np.ptp(ax.get_xlim()), np.ptp(ax.get_ylim()), np.ptp(ax.get_zlim())])
    aspect = np.asarray(ax.get_box_aspect())
    np.testing.assert_allclose(aspect / aspect[0], spans / spans[0], rtol=1e-6)
    # The legend (in its own axes) names every path, the references and every instant.
    (legend,) = [a.get_legend() for a in fig.axes if a.get_legend() is not None]
    assert [t.get_text() for t in legend.get_texts()] == labels


def test_a_flight_without_ticks_or_pairs_still_draws(flights: dict[str, FlightResult],
                                                     figures: list[Any]) -> None:
    """A damaged log can hold no tick, and a lone vehicle has no formation: both still draw."""
    flight = flights["case2"]
    empty = dataclasses.replace(
        flight, time_s=flight.time_s[:0], states=flight.states[:0],
        references=flight.references[:0], targets=flight.targets[:0],
        peak_inputs=flight.peak_inputs[:0], diagnostics=[], state_peaks=None,
        attitude_softened=None)
    lone = dataclasses.replace(
        flight, states=flight.states[:, :1], references=flight.references[:, :1],
        targets=flight.targets[:, :1], peak_inputs=flight.peak_inputs[:, :1],
        diagnostics=[row[:1] for row in flight.diagnostics], state_peaks=None,
        attitude_softened=None)
    for case in (empty, lone):
        fig = drawn(figures, formation_error_figure(case, "test"))
        assert all(ax.get_ylim()[1] >= ERROR_SPAN_FLOOR_M for ax in component_axes(fig))
        drawn(figures, trajectories_figure(case, "test"))
    texts = [t.get_text() for t in figures[2].axes[0].texts]
    assert "no linked pairs: the formation graph has no edge" in texts
