"""Quadratic programs of the form ``min 1/2 z' H z + q' z  s.t.  Gamma z <= Theta``.

Three backends behind one :class:`QpSolver` protocol, all following OSQP's life cycle: the
constant data (``H``, ``Gamma``) is given once, each solve passes the vectors ``q`` and
``Theta``.

- ``"active-set"`` (default, :class:`controller.dense_qp.ActiveSetSolver`): the dual active-set
  method of Goldfarb and Idnani in C, exact; made for the few-variable dense QPs of an MPC with a
  short control horizon (3 variables here), where it takes a few microseconds.
- :class:`OsqpSolver`: OSQP, factorised once, warm-started.
- :class:`HildrethSolver`: Hildreth's dual coordinate-ascent procedure, the method the paper uses
  (eq. 17, after Wang, *Model Predictive Control System Design and Implementation Using MATLAB*).

The two iterative ones finish with the same exact step (:func:`polish`): the active set their
iterate points to is solved as an equality-constrained QP (the KKT system) and accepted only if it
satisfies every KKT condition.  The result is then the QP's optimum to rounding, whichever backend
found the active set, so all three agree to ~1e-12 rather than to an iterative tolerance, and a
run does not depend on how many iterations a solver happened to take.

Neither raises inside a control loop: a problem it cannot solve is reported in ``status`` with
``solved = False``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import scipy.linalg

from controller.qp_problem import SOLVER_NAMES, QpResult, QpSolver, SolverName

__all__ = [
    "SOLVER_NAMES",
    "ActiveSetKkt",
    "HildrethSolver",
    "OsqpSolver",
    "QpResult",
    "QpSolver",
    "SolverName",
    "farkas_certificate",
    "is_infeasible",
    "make_solver",
    "polish",
    "polish_from",
]



_KKT_TOL = 1e-9


class ActiveSetKkt:
    """Exact QP solutions for guessed active sets (the KKT system), inverses cached.

    For an active set ``A`` (rows of ``Gamma``) it solves
    ``[H A'; A 0] [z; lam] = [-q; theta_A]`` and accepts ``z`` only when ``lam >= 0`` and
    ``Gamma z <= theta`` — the KKT conditions, which for a convex QP make ``z`` *the* optimum.
    ``H`` and ``Gamma`` are constant, so the inverse KKT matrix of each active set met is kept:
    in a closed loop the same few sets recur tick after tick.

    Parameters
    ----------
    H, Gamma : ndarray
        The QP's constant data.
    cache_size : int
        Active sets remembered (the cache is emptied when full).
    """

    def __init__(self, H: np.ndarray, Gamma: np.ndarray, cache_size: int = 1024) -> None:
        self.H, self.Gamma = H, Gamma
        self._n = H.shape[0]
        self._cache: dict[bytes, tuple[np.ndarray, np.ndarray | None]] = {}
        self._cache_size = cache_size

    def _factor(self, active: np.ndarray) -> tuple[np.ndarray, np.ndarray | None]:
        rows = _independent_rows(self.Gamma, active)
        n, k = self._n, rows.size
        kkt = np.zeros((n + k, n + k))
        kkt[:n, :n] = self.H
        kkt[:n, n:] = self.Gamma[rows].T
        kkt[n:, :n] = self.Gamma[rows]
        try:
            inverse = np.linalg.inv(kkt)
        except np.linalg.LinAlgError:
            return rows, None
        return rows, inverse if np.all(np.isfinite(inverse)) else None

    def solve(self, q: np.ndarray, theta: np.ndarray, active: np.ndarray) -> np.ndarray | None:
        """The optimum if ``active`` is (a superset of a basis of) the optimal active set."""
        active = np.asarray(active, dtype=np.intp)
        key = active.tobytes()
        entry = self._cache.get(key)
        if entry is None:
            if len(self._cache) >= self._cache_size:
                self._cache.clear()
            entry = self._cache[key] = self._factor(active)
        rows, inverse = entry
        if inverse is None:
            return None
        n = self._n
        solution = inverse @ np.concatenate((-q, theta[rows]))
        z, lam = solution[:n], solution[n:]
        if lam.size and float(lam.min()) < -_KKT_TOL * (1.0 + float(np.max(np.abs(lam)))):
            return None
        if theta.size:
            scale = 1.0 + float(np.max(np.abs(theta)))
            if float(np.max(self.Gamma @ z - theta)) > _KKT_TOL * scale:
                return None
        return z if np.all(np.isfinite(z)) else None


def farkas_certificate(Gamma: np.ndarray, ray: np.ndarray | None) -> np.ndarray | None:
    """``ray`` cleaned into a Farkas certificate of ``Gamma z <= .`` (``None`` if it is not one).

    A certificate is ``r >= 0``, ``|r| = 1``, with ``Gamma' r = 0``: then ``theta' r < 0`` proves
    that ``Gamma z <= theta`` has no solution, for *any* ``theta`` — so it can be checked again
    at the next tick for the price of a dot product.
    """
    if ray is None:
        return None
    approx = np.maximum(np.asarray(ray, dtype=float), 0.0)
    top = float(np.max(approx)) if approx.size else 0.0
    if not np.isfinite(top) or top <= 0.0:
        return None
    # Solvers return an approximate ray: make it exact on its support, as the null vector of
    # Gamma_S' (the certificate must be exact for theta' r < 0 to prove anything).
    support = np.flatnonzero(approx > 1e-3 * top)
    _, singular, vt = np.linalg.svd(Gamma[support].T, full_matrices=True)
    scale = max(float(np.linalg.norm(Gamma[support])), 1e-300)
    if support.size > singular.size or singular[-1] <= 1e-10 * scale:
        null = vt[-1]
    else:
        return None
    null = null if float(null @ approx[support]) >= 0.0 else -null
    if float(null.min()) < -1e-12:
        return None
    r = np.zeros_like(approx)
    r[support] = np.maximum(null, 0.0)
    r /= float(np.linalg.norm(r))
    if float(np.linalg.norm(Gamma.T @ r)) > 1e-10 * max(float(np.linalg.norm(Gamma)), 1.0):
        return None
    return r


def is_infeasible(certificate: np.ndarray | None, theta: np.ndarray) -> bool:
    """Whether ``certificate`` proves ``Gamma z <= theta`` infeasible (``theta' r < 0``)."""
    if certificate is None:
        return False
    return float(theta @ certificate) < -1e-9 * (1.0 + float(np.max(np.abs(theta))))


def polish(
    H: np.ndarray,
    q: np.ndarray,
    Gamma: np.ndarray,
    theta: np.ndarray,
    active: np.ndarray,
) -> np.ndarray | None:
    """The exact optimum for a guessed active set, or ``None`` if the guess is wrong.

    One-off form of :class:`ActiveSetKkt` (no cache).
    """
    return ActiveSetKkt(H, Gamma, cache_size=1).solve(q, theta, active)


def _independent_rows(Gamma: np.ndarray, active: np.ndarray) -> np.ndarray:
    """A linearly independent subset of the rows ``active`` (degenerate active sets)."""
    if active.size <= 1:
        return active
    A = Gamma[active]
    _, R, pivots = scipy.linalg.qr(A.T, mode="economic", pivoting=True)
    diag = np.abs(np.diag(R))
    rank = int(np.sum(diag > 1e-10 * max(float(diag[0]), 1e-300)))
    if rank == active.size:
        return active
    return np.sort(active[pivots[:rank]])


def polish_from(
    kkt: ActiveSetKkt,
    q: np.ndarray,
    theta: np.ndarray,
    z: np.ndarray,
    multipliers: np.ndarray,
) -> np.ndarray | None:
    """:func:`polish` with the active sets an approximate primal-dual pair ``(z, lam)`` suggests.

    Tried in turn: the rows with a clearly positive multiplier, then the rows with (almost) no
    slack at ``z``.
    """
    scale = 1.0 + np.abs(theta)
    top = float(np.max(multipliers)) if multipliers.size else 0.0
    candidates = (
        np.flatnonzero(multipliers > 1e-9 * max(top, 1e-12)),
        np.flatnonzero(theta - kkt.Gamma @ z <= 1e-7 * scale),
    )
    for active in candidates:
        exact = kkt.solve(q, theta, active)
        if exact is not None:
            return exact
    return None


class OsqpSolver:
    """OSQP behind :class:`QpSolver`: set up once, update ``q`` and the upper bounds each solve.

    Parameters
    ----------
    H : ndarray of shape (n, n)
        Positive definite Hessian.
    Gamma : ndarray of shape (m, n)
        Constraint matrix; its sparsity pattern is fixed at setup, so it is stored dense.
    tolerance : float
        OSQP's ``eps_abs`` and ``eps_rel``: enough to identify the active set, which
        :func:`polish` then solves exactly.
    """

    name = "osqp"

    def __init__(self, H: np.ndarray, Gamma: np.ndarray, tolerance: float = 1e-6) -> None:
        n = H.shape[0]
        self._H, self._Gamma = H, Gamma
        self._m = Gamma.shape[0]
        self._kkt = ActiveSetKkt(H, Gamma)
        import osqp  # here, not at module level: a process that never uses OSQP saves 0.16 s

        self._status = osqp.SolverStatus
        self._solver = osqp.OSQP()
        self._solver.setup(
            _dense_pattern(np.triu(H), upper=True),
            np.zeros(n),
            _dense_pattern(Gamma),
            np.full(self._m, -np.inf),
            np.zeros(self._m),
            verbose=False,
            polishing=False,  # polishing prints on every solve; ours is silent and exact
            eps_abs=tolerance,
            eps_rel=tolerance,
            max_iter=10000,
            warm_starting=True,
            # A fixed interval: the automatic one follows the setup's wall time, so the same QP
            # could take a different path (and a different outcome) from run to run.
            adaptive_rho_interval=100,
        )

    def solve(self, q: np.ndarray, theta: np.ndarray) -> QpResult:
        """Solve for new ``q`` and ``theta`` (warm-started from the previous solution)."""
        self._solver.update(q=q, u=theta)
        result = self._solver.solve(raise_error=False)
        iterations = int(result.info.iter)
        if result.info.status_val == self._status.OSQP_MAX_ITER_REACHED:
            # A warm start far from this QP's optimum can stall ADMM: once more, from zero.
            self._solver.warm_start(x=np.zeros(self._H.shape[0]), y=np.zeros(self._m))
            result = self._solver.solve(raise_error=False)
            iterations += int(result.info.iter)
        if result.info.status_val not in (
            self._status.OSQP_SOLVED,
            self._status.OSQP_SOLVED_INACCURATE,
        ):
            certificate = None
            if result.info.status_val in (
                self._status.OSQP_PRIMAL_INFEASIBLE,
                self._status.OSQP_PRIMAL_INFEASIBLE_INACCURATE,
            ):
                certificate = farkas_certificate(self._Gamma, result.prim_inf_cert)
            return QpResult(
                np.zeros(self._H.shape[0]), False, str(result.info.status), iterations, certificate
            )
        z = np.asarray(result.x, dtype=float)
        y = np.asarray(result.y, dtype=float)
        exact = polish_from(self._kkt, q, theta, z, y)
        if exact is not None:
            return QpResult(exact, True, "solved", iterations)
        if not np.all(np.isfinite(z)):
            return QpResult(z, False, "non-finite solution", iterations)
        return QpResult(z, True, "solved inaccurate", iterations)


def _dense_pattern(M: np.ndarray, upper: bool = False) -> Any:  # scipy.sparse.csc_matrix
    """A CSC matrix that stores every entry of ``M`` (upper triangle only if ``upper``)."""
    rows, cols = np.indices(M.shape)
    keep = rows <= cols if upper else np.ones(M.shape, dtype=bool)
    import scipy.sparse

    return scipy.sparse.csc_matrix((M[keep], (rows[keep], cols[keep])), shape=M.shape)


class HildrethSolver:
    """Hildreth's quadratic programming procedure (the paper's method for eq. 17 and 21).

    The dual of the QP, ``min 1/2 lam' P lam + d' lam, lam >= 0`` with
    ``P = Gamma H^-1 Gamma'`` and ``d = Theta + Gamma H^-1 q``, is solved by cyclic coordinate
    ascent; then ``z = -H^-1 (q + Gamma' lam)``.  ``P`` and ``H^-1`` are constant and computed once.
    Every ``check_every`` sweeps the active set ``{lam_i > 0}`` is tried with :func:`polish`, which
    ends the iteration as soon as it is right.

    Parameters
    ----------
    H, Gamma : ndarray
        As for :class:`OsqpSolver`.
    tolerance : float
        Convergence threshold on the change of ``lam`` in one sweep (relative to its size).
    max_iterations : int
        Sweeps after which the problem is declared not solved (an infeasible QP has an unbounded
        dual and always ends here).
    check_every : int
        Sweeps between two attempts to finish exactly.
    """

    name = "hildreth"

    def __init__(
        self,
        H: np.ndarray,
        Gamma: np.ndarray,
        tolerance: float = 1e-12,
        max_iterations: int = 20000,
        check_every: int = 2,
    ) -> None:
        self._H = H
        self._kkt = ActiveSetKkt(H, Gamma)
        self._H_inv = np.linalg.inv(H)
        self._Gamma = Gamma
        self._H_inv_Gamma_t = self._H_inv @ Gamma.T
        P = Gamma @ self._H_inv_Gamma_t
        self._P_rows = [row.copy() for row in P]
        self._P_diag = np.diag(P).copy()
        self._tolerance = tolerance
        self._max_iterations = max_iterations
        self._check_every = check_every
        self._m = Gamma.shape[0]
        self._gamma_norm = float(np.linalg.norm(Gamma))

    def solve(self, q: np.ndarray, theta: np.ndarray) -> QpResult:
        """Solve by Hildreth's procedure, starting from ``lam = 0``."""
        z_unconstrained = -self._H_inv @ q
        d = theta - self._Gamma @ z_unconstrained  # Theta + Gamma H^-1 q
        if np.all(d >= 0.0):
            return QpResult(z_unconstrained, True, "solved", 0)
        lam = np.zeros(self._m)
        lam_checked = lam.copy()
        P_rows, P_diag = self._P_rows, self._P_diag
        for sweep in range(1, self._max_iterations + 1):
            change = 0.0
            for i in range(self._m):
                # w = -(d_i + sum_{j != i} P_ij lam_j) / P_ii
                w = lam[i] - (d[i] + P_rows[i] @ lam) / P_diag[i]
                new = w if w > 0.0 else 0.0
                change += (new - lam[i]) ** 2
                lam[i] = new
            converged = change <= self._tolerance**2 * max(float(lam @ lam), 1e-30)
            if converged or sweep % self._check_every == 0:
                z = z_unconstrained - self._H_inv_Gamma_t @ lam
                exact = polish_from(self._kkt, q, theta, z, lam)
                if exact is not None:
                    return QpResult(exact, True, "solved", sweep)
                if self._is_farkas_ray(lam - lam_checked, theta):
                    certificate = farkas_certificate(self._Gamma, lam - lam_checked)
                    return QpResult(z, False, "primal infeasible", sweep, certificate)
                lam_checked = lam.copy()
            if converged:
                z = z_unconstrained - self._H_inv_Gamma_t @ lam
                feasible = float(np.max(self._Gamma @ z - theta)) <= 1e-7 * (
                    1.0 + float(np.max(np.abs(theta)))
                )
                status = "solved inaccurate" if feasible else "primal infeasible"
                return QpResult(z, feasible and bool(np.all(np.isfinite(z))), status, sweep)
        z = z_unconstrained - self._H_inv_Gamma_t @ lam
        exact = polish_from(self._kkt, q, theta, z, lam)
        if exact is not None:
            return QpResult(exact, True, "solved", self._max_iterations)
        return QpResult(z, False, "max iterations", self._max_iterations)


    def _is_farkas_ray(self, ray: np.ndarray, theta: np.ndarray) -> bool:
        """Whether the dual's growth ``ray`` certifies infeasibility (Farkas' lemma).

        ``Gamma z <= theta`` has no solution iff some ``r >= 0`` has ``Gamma' r = 0`` and
        ``theta' r < 0``; an unbounded dual grows along such an ``r``.
        """
        size = float(np.linalg.norm(ray))
        if size == 0.0 or float(ray.min()) < -1e-12 * size:
            return False
        r = ray / size
        residual = float(np.linalg.norm(self._Gamma.T @ r))
        return residual <= 1e-6 * self._gamma_norm and float(theta @ r) < -1e-9 * (
            1.0 + float(np.max(np.abs(theta)))
        )


def make_solver(name: SolverName, H: np.ndarray, Gamma: np.ndarray) -> QpSolver:
    """Build the backend called ``name`` (``"active-set"``, ``"osqp"`` or ``"hildreth"``)."""
    if name == "active-set":
        from controller.dense_qp import ActiveSetSolver

        return ActiveSetSolver(H, Gamma)
    if name == "osqp":
        return OsqpSolver(H, Gamma)
    if name == "hildreth":
        return HildrethSolver(H, Gamma)
    raise ValueError(f"unknown QP solver {name!r}: use 'active-set', 'osqp' or 'hildreth'")
