"""The consensus law of eq. (8) on double integrators, graph validation and formation shapes."""

from __future__ import annotations

import math

import numpy as np
import pytest

from controller.consensus import FormationGraph, adjacency, formation_offsets

GAINS = np.array([0.8, 1.0, 1.2])
N = 5


def simulate(graph: FormationGraph, damping: float, duration_s: float, dt: float, seed: int):
    """Unit-mass double integrators, ``p_ddot_i = u_c,i - damping v_i`` (semi-implicit Euler)."""
    rng = np.random.default_rng(seed)
    p = rng.uniform(-5.0, 5.0, (graph.size, 3))
    v = rng.uniform(-1.0, 1.0, (graph.size, 3))
    mean_p0, mean_v0 = p.mean(axis=0), v.mean(axis=0)
    for _ in range(round(duration_s / dt)):
        u = np.array([graph.consensus_force(i, p) for i in range(graph.size)])
        v = v + dt * (u - damping * v)
        p = p + dt * v
    return p, v, mean_p0, mean_v0


@pytest.mark.parametrize("topology", ["ring", "complete"])
def test_double_integrators_converge_to_the_formation(topology: str) -> None:
    offsets = formation_offsets("ring", N, 2.0)
    graph = FormationGraph(offsets, adjacency(topology, N), GAINS)
    damping, dt, duration = 1.5, 0.02, 40.0
    p, v, mean_p0, mean_v0 = simulate(graph, damping, duration, dt, seed=1)
    # Relative positions are the formation's: x_i - x_j -> p_i* - p_j*.
    for i in range(N):
        for j in range(N):
            np.testing.assert_allclose(p[i] - p[j], offsets[i] - offsets[j], atol=1e-6)
    assert graph.formation_error(p).max() < 1e-6
    np.testing.assert_allclose(v, 0.0, atol=1e-6)
    # Consensus forces sum to zero (symmetric graph), so the centroid moves as a damped free
    # particle: c -> c0 + v0 / damping (here the discrete sum of a geometric series, exactly).
    decay = 1.0 - damping * dt
    expected_centre = mean_p0 + dt * mean_v0 * decay * (1 - decay ** round(duration / dt)) / (
        1 - decay
    )
    np.testing.assert_allclose(p.mean(axis=0), expected_centre, atol=1e-9)


def test_consensus_force_is_eq8() -> None:
    offsets = formation_offsets("ring", N, 2.0)
    E = adjacency("ring", N)
    E[0, 1] = E[1, 0] = 2.5  # weighted edge
    graph = FormationGraph(offsets, E, GAINS)
    rng = np.random.default_rng(4)
    positions = rng.normal(size=(N, 3))
    total = np.zeros(3)
    for i in range(N):
        expected = np.zeros(3)
        for j in range(N):
            expected -= E[i, j] * GAINS * (positions[i] - positions[j] - (offsets[i] - offsets[j]))
        force = graph.consensus_force(i, positions)
        np.testing.assert_allclose(force, expected, rtol=1e-12, atol=1e-12)
        total += force
    np.testing.assert_allclose(total, 0.0, atol=1e-12)
    # In formation (any common translation) the force vanishes.
    np.testing.assert_allclose(
        [graph.consensus_force(i, offsets + np.array([3.0, -1.0, 2.0])) for i in range(N)],
        0.0,
        atol=1e-12,
    )
    assert graph.neighbours(0) == (1, 4)


def test_an_absent_vehicle_drops_out_of_eq8_and_its_state_is_never_read() -> None:
    """A crashed neighbour: the force is eq. (8) over the graph without its edges, whatever its
    row holds (NaN included)."""
    offsets = formation_offsets("ring", N, 2.0)
    graph = FormationGraph(offsets, adjacency("complete", N), GAINS)
    positions = np.random.default_rng(5).normal(size=(N, 3))
    positions[2] = np.nan
    absent = np.zeros(N, dtype=bool)
    absent[2] = True
    without = adjacency("complete", N)
    without[2, :] = without[:, 2] = 0.0
    for i in (0, 1, 3, 4):
        expected = -GAINS * sum(without[i, j] * (positions[i] - positions[j]
                                                 - (offsets[i] - offsets[j]))
                                for j in range(N) if j != 2)
        np.testing.assert_allclose(graph.consensus_force(i, positions, absent), expected,
                                   rtol=1e-12, atol=1e-12)
    # Nobody absent: the same bytes as without the argument.
    positions[2] = 0.0
    assert np.array_equal(graph.consensus_force(0, positions, np.zeros(N, dtype=bool)),
                          graph.consensus_force(0, positions))


def test_graph_rejects_disconnected_adjacency() -> None:
    E = np.zeros((N, N))
    for i, j in ((0, 1), (2, 3), (3, 4)):  # {0, 1} and {2, 3, 4}
        E[i, j] = E[j, i] = 1.0
    with pytest.raises(ValueError, match="not connected"):
        FormationGraph(formation_offsets("ring", N), E, GAINS)


def test_graph_rejects_asymmetric_adjacency() -> None:
    E = adjacency("ring", N)
    E[0, 2] = 1.0  # 0 -> 2 but not 2 -> 0
    with pytest.raises(ValueError, match="symmetric"):
        FormationGraph(formation_offsets("ring", N), E, GAINS)


def test_graph_rejects_other_bad_data() -> None:
    offsets = formation_offsets("ring", N)
    E = adjacency("complete", N)
    with pytest.raises(ValueError, match="zero diagonal"):
        FormationGraph(offsets, E + np.eye(N), GAINS)
    with pytest.raises(ValueError, match="non-negative"):
        FormationGraph(offsets, -E, GAINS)
    with pytest.raises(ValueError, match="gains"):
        FormationGraph(offsets, E, np.array([1.0, 0.0, 1.0]))
    with pytest.raises(ValueError, match="offsets"):
        FormationGraph(offsets[:4], E, GAINS)
    # Valid: a connected graph is accepted.
    assert FormationGraph(offsets, E, GAINS).size == N


def test_formation_offsets() -> None:
    triangle = formation_offsets("triangle", 3, 2.0)
    assert triangle.shape == (3, 3)
    h = math.sqrt(3.0)
    np.testing.assert_allclose(triangle, [[2, 0, 0], [-1, h, 0], [-1, -h, 0]], atol=1e-12)
    np.testing.assert_allclose(triangle[1], [-1.0, 1.732, 0.0], atol=1e-3)
    sides = [np.linalg.norm(triangle[i] - triangle[(i + 1) % 3]) for i in range(3)]
    np.testing.assert_allclose(sides, 2.0 * h, rtol=1e-12)
    ring = formation_offsets("ring", 5, 2.0)
    assert ring.shape == (5, 3)
    np.testing.assert_allclose(np.linalg.norm(ring, axis=1), 2.0, rtol=1e-12)
    np.testing.assert_allclose(ring.mean(axis=0), 0.0, atol=1e-12)
    np.testing.assert_allclose(ring[:, 2], 0.0)
    line = formation_offsets("line", 4, 1.5)
    assert line.shape == (4, 3)
    np.testing.assert_allclose(line[:, 1], [2.25, 0.75, -0.75, -2.25])
    grid = formation_offsets("grid", 5, 1.0)
    assert grid.shape == (5, 3)
    assert len({tuple(row) for row in grid}) == 5
    assert formation_offsets("ring", 1).shape == (1, 3)
    with pytest.raises(ValueError, match="triangle"):
        formation_offsets("triangle", 4)
    with pytest.raises(ValueError):
        formation_offsets("ring", 0)


@pytest.mark.parametrize("topology", ["ring", "complete"])
def test_formation_error_is_the_rms_over_neighbours(topology: str) -> None:
    offsets = formation_offsets("ring", N, 2.0)
    graph = FormationGraph(offsets, adjacency(topology, N), GAINS)
    rng = np.random.default_rng(7)
    history = rng.uniform(-3.0, 3.0, (4, N, 3))
    expected = np.array([
        [
            math.sqrt(np.mean([
                np.sum((p[i] - p[j] - offsets[i] + offsets[j]) ** 2) for j in graph.neighbours(i)
            ]))
            for i in range(N)
        ]
        for p in history
    ])
    np.testing.assert_allclose(graph.formation_error(history), expected, rtol=1e-12)
    np.testing.assert_allclose(graph.formation_error(history[2]), expected[2], rtol=1e-12)
