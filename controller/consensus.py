"""Formation geometry, communication graph and the consensus law (paper eq. 8).

The undirected graph ``Lambda = {Delta, epsilon}`` is an adjacency matrix ``e_ij`` (symmetric,
zero diagonal).  The offsets ``p_ij`` of eq. (8) are *signed* position offsets taken from a
formation geometry ``p_i*`` (DESIGN.md section 3): ``p_ij = p_i* - p_j*``, so that::

    u_c,i = - sum_j e_ij k (x_i - x_j - p_ij)          k = diag(k_x, k_y, k_z) > 0, in N/m
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

__all__ = [
    "FormationGraph",
    "FormationShape",
    "Topology",
    "adjacency",
    "formation_offsets",
]

FormationShape = Literal["triangle", "ring", "line", "grid"]
Topology = Literal["complete", "ring"]


def formation_offsets(shape: FormationShape, n: int, size_m: float = 2.0) -> np.ndarray:
    """Positions ``p_i*`` of ``n`` vehicles in a horizontal formation, relative to its centre.

    Parameters
    ----------
    shape : {"triangle", "ring", "line", "grid"}
        ``"ring"``: ``n`` vertices of a regular polygon of circumradius ``size_m``, the first on
        the +x axis (``"triangle"`` is the ring of 3, the paper's Figure 4 with ``r1 = 2 m``).
        ``"line"``: along y with spacing ``size_m``.  ``"grid"``: rows of ``ceil(sqrt(n))``
        with spacing ``size_m``.
    n : int
        Number of vehicles (>= 1).
    size_m : float
        Circumradius or spacing [m].

    Returns
    -------
    ndarray of shape (n, 3)
    """
    if n < 1:
        raise ValueError(f"a formation needs at least one vehicle, got {n}")
    if not size_m > 0.0:
        raise ValueError(f"formation size must be > 0 m, got {size_m}")
    out = np.zeros((n, 3))
    if shape == "triangle" and n != 3:
        raise ValueError(f"the triangle formation has 3 vehicles, got {n}: use 'ring'")
    if shape in ("triangle", "ring"):
        if n == 1:
            return out
        angles = 2.0 * math.pi * np.arange(n) / n
        out[:, 0] = size_m * np.cos(angles)
        out[:, 1] = size_m * np.sin(angles)
    elif shape == "line":
        out[:, 1] = -size_m * (np.arange(n) - (n - 1) / 2.0)
    elif shape == "grid":
        cols = math.ceil(math.sqrt(n))
        rows = math.ceil(n / cols)
        idx = np.arange(n)
        out[:, 0] = -size_m * (idx // cols - (rows - 1) / 2.0)
        out[:, 1] = -size_m * (idx % cols - (cols - 1) / 2.0)
    else:
        raise ValueError(f"unknown formation shape {shape!r}: use triangle, ring, line or grid")
    return out


def adjacency(topology: Topology, n: int) -> np.ndarray:
    """Adjacency ``e_ij`` of a complete graph or a ring (each vehicle talks to two neighbours)."""
    if n < 1:
        raise ValueError(f"a graph needs at least one vehicle, got {n}")
    if topology == "complete":
        return np.ones((n, n)) - np.eye(n)
    if topology == "ring":
        E = np.zeros((n, n))
        if n == 1:
            return E
        for i in range(n):
            E[i, (i + 1) % n] = E[(i + 1) % n, i] = 1.0
        return E
    raise ValueError(f"unknown topology {topology!r}: use 'complete' or 'ring'")


@dataclass(frozen=True)
class FormationGraph:
    """The formation: geometry ``p_i*``, graph ``e_ij`` and consensus gains ``k``.

    Parameters
    ----------
    offsets_m : ndarray of shape (n, 3)
        Formation positions ``p_i*``.
    adjacency : ndarray of shape (n, n)
        Symmetric, non-negative, zero diagonal; the graph must be connected.
    gains_n_per_m : ndarray of shape (3,)
        ``(k_x, k_y, k_z)`` > 0.
    """

    offsets_m: np.ndarray
    adjacency: np.ndarray
    gains_n_per_m: np.ndarray

    def __post_init__(self) -> None:
        E, P = np.asarray(self.adjacency, float), np.asarray(self.offsets_m, float)
        n = P.shape[0]
        if P.shape != (n, 3) or E.shape != (n, n):
            raise ValueError(
                f"offsets must be (n, 3) and adjacency (n, n); got {P.shape}, {E.shape}"
            )
        if not np.allclose(E, E.T) or np.any(E < 0) or np.any(np.diag(E) != 0):
            raise ValueError("adjacency must be symmetric, non-negative, with a zero diagonal")
        if np.any(np.asarray(self.gains_n_per_m) <= 0):
            raise ValueError("consensus gains k_x, k_y, k_z must be > 0")
        if n > 1 and not _connected(E):
            raise ValueError("the formation graph is not connected: some vehicles hear nobody")
        # deg_i p_i* - sum_j e_ij p_j*, the constant part of eq. (8) for every vehicle.
        anchor = E.sum(axis=1)[:, None] * P - E @ P
        object.__setattr__(self, "_anchor", anchor)
        object.__setattr__(self, "_degrees", tuple(float(row.sum()) for row in self.adjacency))

    @property
    def size(self) -> int:
        """Number of vehicles."""
        return self.offsets_m.shape[0]

    def neighbours(self, i: int) -> tuple[int, ...]:
        """Indices ``j`` with ``e_ij > 0``."""
        return tuple(int(j) for j in np.flatnonzero(self.adjacency[i]))

    def reference_offset(self, i: int, leader: int = 0) -> np.ndarray:
        """``p_i* - p_leader*``: follower i's reference is the leader's plus this."""
        return self.offsets_m[i] - self.offsets_m[leader]

    def consensus_force(self, i: int, positions_m: np.ndarray,
                        absent: np.ndarray | None = None) -> np.ndarray:
        """``u_c,i`` of eq. (8) [N].

        Parameters
        ----------
        i : int
            The vehicle.
        positions_m : ndarray of shape (n, 3)
            Positions of all vehicles (rows of non-neighbours are not read).
        absent : ndarray of bool, shape (n,), optional
            Vehicles gone from the formation (crashed): their edges are dropped from the sum,
            as if ``e_ij = 0`` (their rows are not read).  The others keep their places
            ``p_i*`` about the leader's reference: the formation keeps its shape without them.
        """
        # sum_j e_ij ((p_i - p_j) - (p_i* - p_j*)) = deg_i p_i - e_i P - (deg_i p_i* - e_i P*)
        weights, anchor, rows = self.adjacency[i], self._anchor[i], positions_m
        degree = self._degrees[i]
        if absent is not None and absent.any():
            weights = np.where(absent, 0.0, weights)
            anchor = float(weights.sum()) * self.offsets_m[i] - weights @ self.offsets_m
            rows = np.where(absent[:, None], 0.0, positions_m)  # 0 x NaN would be NaN
            degree = float(weights.sum())
        error = degree * positions_m[i] - weights @ rows - anchor
        return -self.gains_n_per_m * error

    def formation_error(self, positions_m: np.ndarray) -> np.ndarray:
        """Per vehicle, the RMS over its neighbours of ``|(x_i - x_j) - p_ij|`` [m].

        Parameters
        ----------
        positions_m : ndarray of shape (n, 3) or (t, n, 3)
            Positions of all vehicles, at one instant or at ``t`` instants.

        Returns
        -------
        ndarray of shape (n,) or (t, n)
            Zero for a vehicle without neighbours.
        """
        p = np.asarray(positions_m, dtype=float)
        # (x_i - p_i*) - (x_j - p_j*) for every pair, then the mean over i's neighbours.
        relative = p - self.offsets_m
        diff = relative[..., :, None, :] - relative[..., None, :, :]
        squared = np.einsum("...ijk,...ijk->...ij", diff, diff)
        linked = self.adjacency > 0
        counts = linked.sum(axis=1)
        total = np.where(linked, squared, 0.0).sum(axis=-1)
        return np.sqrt(np.divide(total, counts, out=np.zeros_like(total), where=counts > 0))


def _connected(E: np.ndarray) -> bool:
    n = E.shape[0]
    seen, stack = {0}, [0]
    while stack:
        i = stack.pop()
        for j in np.flatnonzero(E[i]):
            if int(j) not in seen:
                seen.add(int(j))
                stack.append(int(j))
    return len(seen) == n
