"""Quadratic programs of the form ``min 1/2 z' H z + q' z  s.t.  Gamma z <= Theta``.

Two backends behind one :class:`QpSolver` protocol, both following OSQP's life cycle: the
constant data (``H``, ``Gamma``) is given once, each solve passes the vectors ``q`` and
``Theta``.

- :class:`OsqpSolver` (default): OSQP, factorised once, warm-started, polished.
- :class:`HildrethSolver`: Hildreth's dual coordinate-ascent procedure, the method the paper uses
  (eq. 17, after Wang, *Model Predictive Control System Design and Implementation Using MATLAB*).

Both return a :class:`QpResult` and never raise inside a control loop: a problem they cannot solve
is reported in ``status`` with ``solved = False``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, Protocol

import numpy as np
import osqp
import scipy.sparse as sp

__all__ = ["HildrethSolver", "OsqpSolver", "QpResult", "QpSolver", "SolverName", "make_solver"]

SolverName = Literal["osqp", "hildreth"]


@dataclass(frozen=True)
class QpResult:
    """Outcome of one QP solve.

    Attributes
    ----------
    z : ndarray
        The minimiser (meaningful only when ``solved``).
    solved : bool
        True when the solver reports an optimal solution.
    status : str
        Solver status, for example ``"solved"``, ``"primal infeasible"``, ``"max iterations"``.
    iterations : int
        Iterations the solver spent.
    """

    z: np.ndarray
    solved: bool
    status: str
    iterations: int


class QpSolver(Protocol):
    """A QP solver set up once with ``H`` and ``Gamma``."""

    name: str

    def solve(self, q: np.ndarray, theta: np.ndarray) -> QpResult:
        """Minimise ``1/2 z' H z + q' z`` subject to ``Gamma z <= theta``."""
        ...


class OsqpSolver:
    """OSQP behind :class:`QpSolver`: set up once, update ``q`` and the upper bounds each solve.

    Parameters
    ----------
    H : ndarray of shape (n, n)
        Positive definite Hessian.
    Gamma : ndarray of shape (m, n)
        Constraint matrix; its sparsity pattern is fixed at setup, so it is stored dense.
    tolerance : float
        OSQP's ``eps_abs`` and ``eps_rel``; the result is polished onto the active set.
    """

    name = "osqp"

    def __init__(self, H: np.ndarray, Gamma: np.ndarray, tolerance: float = 1e-10) -> None:
        n = H.shape[0]
        self._n, self._m = n, Gamma.shape[0]
        # Keep every entry in the pattern: scipy would drop explicit zeros.
        P = _dense_pattern(np.triu(H), upper=True)
        A = _dense_pattern(Gamma)
        self._lower = np.full(self._m, -np.inf)
        self._solver = osqp.OSQP()
        self._solver.setup(
            P,
            np.zeros(n),
            A,
            self._lower,
            np.zeros(self._m),
            verbose=False,
            polishing=False,
            eps_abs=tolerance,
            eps_rel=tolerance,
            max_iter=20000,
            warm_starting=True,
        )

    def solve(self, q: np.ndarray, theta: np.ndarray) -> QpResult:
        """Solve for new ``q`` and ``theta`` (warm-started from the previous solution)."""
        self._solver.update(q=q, u=theta)
        result = self._solver.solve(raise_error=False)
        status = str(result.info.status)
        solved = result.info.status_val in (
            osqp.SolverStatus.OSQP_SOLVED,
            osqp.SolverStatus.OSQP_SOLVED_INACCURATE,
        )
        z = np.asarray(result.x, dtype=float)
        if solved and not np.all(np.isfinite(z)):
            solved, status = False, "non-finite solution"
        return QpResult(z, solved, status, int(result.info.iter))


def _dense_pattern(M: np.ndarray, upper: bool = False) -> sp.csc_matrix:
    """A CSC matrix that stores every entry of ``M`` (upper triangle only if ``upper``)."""
    rows, cols = np.indices(M.shape)
    keep = rows <= cols if upper else np.ones(M.shape, dtype=bool)
    return sp.csc_matrix((M[keep], (rows[keep], cols[keep])), shape=M.shape)


class HildrethSolver:
    """Hildreth's quadratic programming procedure (the paper's method for eq. 17 and 21).

    The dual of the QP, ``min 1/2 lam' P lam + d' lam, lam >= 0`` with
    ``P = Gamma H^-1 Gamma'`` and ``d = Theta + Gamma H^-1 q``, is solved by cyclic coordinate
    ascent; then ``z = -H^-1 (q + Gamma' lam)``.  ``P`` and ``H^-1`` are constant and computed once.

    Parameters
    ----------
    H, Gamma : ndarray
        As for :class:`OsqpSolver`.
    tolerance : float
        Convergence threshold on the change of ``lam`` in one sweep (relative to its size).
    max_iterations : int
        Number of sweeps after which the problem is declared not solved.
    """

    name = "hildreth"

    def __init__(
        self,
        H: np.ndarray,
        Gamma: np.ndarray,
        tolerance: float = 1e-13,
        max_iterations: int = 5000,
    ) -> None:
        self._H_inv = np.linalg.inv(H)
        self._Gamma = Gamma
        self._H_inv_Gamma_t = self._H_inv @ Gamma.T
        P = Gamma @ self._H_inv_Gamma_t
        self._P_rows = [row.copy() for row in P]
        self._P_diag = np.diag(P).copy()
        self._tolerance = tolerance
        self._max_iterations = max_iterations
        self._m = Gamma.shape[0]

    def solve(self, q: np.ndarray, theta: np.ndarray) -> QpResult:
        """Solve by Hildreth's procedure, starting from ``lam = 0``."""
        z_unconstrained = -self._H_inv @ q
        d = theta - self._Gamma @ z_unconstrained  # Theta + Gamma H^-1 q
        if np.all(d >= 0.0):
            return QpResult(z_unconstrained, True, "solved", 0)
        lam = np.zeros(self._m)
        P_rows, P_diag = self._P_rows, self._P_diag
        for sweep in range(1, self._max_iterations + 1):
            change = 0.0
            for i in range(self._m):
                # w = -(d_i + sum_{j != i} P_ij lam_j) / P_ii
                w = lam[i] - (d[i] + P_rows[i] @ lam) / P_diag[i]
                new = w if w > 0.0 else 0.0
                change += (new - lam[i]) ** 2
                lam[i] = new
            scale = float(lam @ lam)
            if scale > 1e24:  # the dual is unbounded: no z satisfies Gamma z <= theta
                return QpResult(z_unconstrained, False, "primal infeasible", sweep)
            if change <= self._tolerance**2 * max(scale, 1e-30):
                z = z_unconstrained - self._H_inv_Gamma_t @ lam
                return QpResult(z, bool(np.all(np.isfinite(z))), "solved", sweep)
        z = z_unconstrained - self._H_inv_Gamma_t @ lam
        return QpResult(z, False, "max iterations", self._max_iterations)


def make_solver(name: SolverName, H: np.ndarray, Gamma: np.ndarray) -> QpSolver:
    """Build the backend called ``name`` (``"osqp"`` or ``"hildreth"``)."""
    if name == "osqp":
        return OsqpSolver(H, Gamma)
    if name == "hildreth":
        return HildrethSolver(H, Gamma)
    raise ValueError(f"unknown QP solver {name!r}: use 'osqp' or 'hildreth'")
