"""What every QP backend shares: the problem's form, its result and the backends' names.

``min 1/2 z' H z + q' z  s.t.  Gamma z <= Theta`` (eq. 16 with ``z = Delta U``).  The backends
(:mod:`controller.qp` for OSQP and Hildreth, :mod:`controller.dense_qp` for the active-set method
in C) import this module and not each other's.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal, Protocol

import numpy as np

__all__ = ["SOLVER_NAMES", "QpResult", "QpSolver", "SolverName"]

#: A QP backend (``controller.qp``).
SolverName = Literal["active-set", "osqp", "hildreth"]
#: The QP backends, the default first.
SOLVER_NAMES: tuple[SolverName, ...] = ("active-set", "osqp", "hildreth")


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
    certificate : ndarray, optional
        For an infeasible problem, a Farkas certificate ``r >= 0`` with ``Gamma' r = 0`` and
        ``theta' r < 0`` (see :func:`is_infeasible`): reusable for any other ``theta``.
    """

    z: np.ndarray
    solved: bool
    status: str
    iterations: int
    certificate: np.ndarray | None = None


class QpSolver(Protocol):
    """A QP solver set up once with ``H`` and ``Gamma``."""

    name: str

    def solve(self, q: np.ndarray, theta: np.ndarray) -> QpResult:
        """Minimise ``1/2 z' H z + q' z`` subject to ``Gamma z <= theta``."""
        ...
