"""The dense active-set QP solver and the native MPC tick (``controller/dense_qp_core.c``,
wrapped for Python by ``_dense_qp.c``).

``min 1/2 z' H z + q' z  s.t.  Gamma z <= theta`` is solved exactly by the dual active-set method
of Goldfarb and Idnani (the method of quadprog): no tolerance to tune, a handful of iterations for
the few-variable QPs of an incremental MPC with a short control horizon, and an infeasible QP is
recognised as such.  :class:`MpcKernel` runs a whole :meth:`IncrementalMpc.solve` tick in C (the
hard QP, and its soft form when the hard one is infeasible), for one controller
(:meth:`MpcKernel.tick`) or for a batch of controllers sharing their matrices, a world's attitude
loops (:meth:`MpcKernel.ticks`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from controller import _dense_qp
from controller.qp_problem import QpResult

__all__ = [
    "MAX_ROWS",
    "MAX_VARIABLES",
    "ActiveSetSolver",
    "KernelConstants",
    "MpcKernel",
    "SoftPart",
    "fits",
    "record_width",
]

#: Size limits of the native solver (``MAX_VARS`` and ``MAX_ROWS`` in ``dense_qp_core.h``); a soft
#: problem counts its slacks among the variables and the rows.
MAX_VARIABLES, MAX_ROWS = 16, 1024

#: Status codes of a native tick (column ``n + 1`` of its output row).
UNCONSTRAINED, SOLVED, SOFTENED, FAILED = 0, 1, 2, 3
_QP_STATUS = {0: "solved", 1: "primal infeasible", 2: "max iterations"}


def fits(n_variables: int, n_rows: int, n_slacks: int = 0) -> bool:
    """Whether a QP of this size (and its soft form) is within the native solver's limits."""
    return (n_variables >= 1 and n_variables + n_slacks <= MAX_VARIABLES
            and n_rows + n_slacks <= MAX_ROWS)


def record_width(n_variables: int, n_slacks: int) -> int:
    """Length of a native tick's output record (``write_tick`` in ``dense_qp_core.c``)."""
    return 2 * n_variables + 2 * n_slacks + 5


def _j0(H: np.ndarray) -> np.ndarray:
    """``L^-T`` with ``H = L L'`` (the solver's starting basis)."""
    L = np.linalg.cholesky(H)
    return np.ascontiguousarray(np.linalg.inv(L).T)


@dataclass(frozen=True)
class SoftPart:
    """The soft form of an MPC's QP (:class:`controller.soft_constraints.SoftConstraints`):
    its Hessian and constraints over ``w = [dU; eps]``, and the slacks' weights."""

    H: np.ndarray
    Gamma: np.ndarray
    rho: np.ndarray
    zeta: np.ndarray


@dataclass(frozen=True)
class KernelConstants:
    """Every constant of an :class:`MpcKernel` (its parameters), for code generation."""

    H: np.ndarray
    Gamma: np.ndarray
    fused: np.ndarray
    theta0: np.ndarray
    n_aug: int
    feasibility_tol: float
    soft: SoftPart | None

    def problem_arrays(self) -> dict[str, np.ndarray]:
        """The arrays of the C ``problem_t`` (``dense_qp_core.h``), as ``make_problem`` gets
        them: ``H, J0, Gamma, fused, theta0`` and, with a soft part, ``H_w, J0_w, Gamma_w,
        rho, zeta`` (every one float64, C order)."""
        c = np.ascontiguousarray
        n, rows = self.H.shape[0], self.Gamma.shape[0]
        out = {"H": c(self.H, dtype=float), "J0": _j0(self.H),
               "Gamma": c(self.Gamma, dtype=float).reshape(rows, n),
               "fused": c(self.fused, dtype=float), "theta0": c(self.theta0, dtype=float)}
        if self.soft is not None:
            n_w = n + self.soft.rho.size
            out.update(H_w=c(self.soft.H, dtype=float), J0_w=_j0(self.soft.H),
                       Gamma_w=c(self.soft.Gamma, dtype=float).reshape(-1, n_w),
                       rho=c(self.soft.rho, dtype=float), zeta=c(self.soft.zeta, dtype=float))
        return out


def _problem(constants: KernelConstants) -> object:
    """The native problem of ``constants`` (``make_problem`` in ``_dense_qp.c``)."""
    a = constants.problem_arrays()
    n, rows = a["H"].shape[0], a["Gamma"].shape[0]
    n_e = a["fused"].shape[1] if a["fused"].size else 0
    none = np.zeros(0)
    n_s = 0 if constants.soft is None else a["rho"].size
    return _dense_qp.make_problem(
        n, rows, n_e, constants.n_aug, float(constants.feasibility_tol), a["H"], a["J0"],
        a["Gamma"], a["fused"], a["theta0"], n_s, a.get("rho", none), a.get("zeta", none),
        a.get("H_w", none), a.get("J0_w", none), a.get("Gamma_w", none),
    )


class MpcKernel:
    """The tick of one :class:`~controller.mpc.IncrementalMpc`, in C.

    Parameters
    ----------
    H, Gamma : ndarray
        The QP's Hessian and constraint matrix.
    fused : ndarray of shape (2 n + rows, n_e)
        ``[q; dU*; Gamma dU* - Theta_affine v]`` as a function of ``v = [X_bar; u_base; x;
        x_prev]``; its last block holds ``-Theta_affine`` in the columns after ``n_aug``.
    theta0 : ndarray of shape (rows,)
        Constant part of ``Theta``.
    n_aug : int
        Length of ``X_bar``.
    feasibility_tol : float
        The unconstrained move is the answer when no margin exceeds this.
    soft : SoftPart, optional
        The soft QP solved when the hard one is infeasible (without it such a tick fails).
    """

    def __init__(
        self,
        H: np.ndarray,
        Gamma: np.ndarray,
        fused: np.ndarray,
        theta0: np.ndarray,
        n_aug: int,
        feasibility_tol: float,
        soft: SoftPart | None = None,
    ) -> None:
        self.n = H.shape[0]
        self.n_s = 0 if soft is None else soft.rho.size
        self.n_e = fused.shape[1]
        #: What the tick is made of (:mod:`controller.c_export` writes it as C).
        self.constants = KernelConstants(H, Gamma, fused, theta0, n_aug, feasibility_tol, soft)
        self._problem = _problem(self.constants)
        self.width = record_width(self.n, self.n_s)
        self._out1 = np.empty((1, self.width))
        self._outs: dict[int, np.ndarray] = {}

    def tick(self, v: np.ndarray) -> np.ndarray:
        """One tick for ``v`` (shape ``(n_e,)``): the output row ``[z (n), cost, status,
        iterations, n_active, active rows (n + n_s, -1 padded), slack (n_s), QP time s]``."""
        _dense_qp.tick_batch(self._problem, np.ascontiguousarray(v, dtype=float), self._out1)
        return self._out1[0].copy()

    def ticks(self, V: np.ndarray) -> np.ndarray:
        """One tick per row of ``V`` (shape ``(k, n_e)``): their output rows, ``(k, width)``
        (a view reused by the next call)."""
        out = self._outs.get(V.shape[0])
        if out is None:
            out = self._outs[V.shape[0]] = np.empty((V.shape[0], self.width))
        _dense_qp.tick_batch(self._problem, np.ascontiguousarray(V, dtype=float), out)
        return out

    def slack(self, rows: np.ndarray) -> np.ndarray:
        """The slack columns of output rows (shape ``(k, n_s)``)."""
        start = 2 * self.n + self.n_s + 4
        return rows[..., start : start + self.n_s]


class ActiveSetSolver:
    """The Goldfarb-Idnani solver behind :class:`~controller.qp_problem.QpSolver`.

    Parameters
    ----------
    H : ndarray of shape (n, n)
        Positive definite Hessian (at most 16 variables).
    Gamma : ndarray of shape (m, n)
        Constraint matrix (at most 1024 rows).
    """

    name = "active-set"

    def __init__(self, H: np.ndarray, Gamma: np.ndarray) -> None:
        self._n, self._m = H.shape[0], Gamma.shape[0]
        self._problem = _problem(KernelConstants(H, Gamma, np.zeros((0, 0)), np.zeros(self._m),
                                                 0, 0.0, None))
        self._out = np.empty(record_width(self._n, 0))

    def solve(self, q: np.ndarray, theta: np.ndarray) -> QpResult:
        """Minimise ``1/2 z' H z + q' z`` subject to ``Gamma z <= theta``."""
        q = np.ascontiguousarray(q, dtype=float)
        theta = np.ascontiguousarray(theta, dtype=float)
        _dense_qp.solve_qp(self._problem, q, theta, self._m, self._out)
        n, out = self._n, self._out
        code = int(out[n + 1])
        z = out[:n].copy()
        return QpResult(z, code == 0, _QP_STATUS[code], int(out[n + 2]))
