"""The incremental MPC of one subsystem: RMPC (eq. 12-17) and IMPC (eq. 22-34).

Everything constant is built once in :class:`IncrementalMpc`; a tick (:meth:`IncrementalMpc.solve`)
is a few matrix-vector products and at most one QP solve.

Prediction (eq. 12-13, over the *full* augmented state, as Theorem 1 weights it)::

    X_hat(k+m|k) = A_hat^m X_hat(k) + sum_j A_hat^(m-1-j) B_hat dU(k+j)      (F, Phi)

Cost in the original ``dU`` variables (so constraints need no rescaling, eq. 27)::

    J = sum_{m=1}^{Np} w_m X_bar(k+m)' Q X_bar(k+m) + sum_{j=0}^{Nc-1} v_j dU(k+j)' R dU(k+j)

with ``X_bar = X_hat - X_hat_ref`` the error state.  RMPC: ``w_m = v_j = 1``, ``Q = Q_bar``,
``R = R_bar``.  IMPC: ``w_m = tau^-2m``, ``v_j = tau^-2j``, ``Q = Q_sigma = sigma^2 Q_bar +
(1 - sigma^2) S_inf``, ``R = R_sigma = sigma^2 R_bar`` with ``S_inf`` the stabilising solution of
the DARE of ``(A_hat/beta, B_hat/beta, Q_bar, R_bar)`` (eq. 33).

Constraints ``Gamma dU <= Theta`` (eq. 14): input bounds on ``u_base + cumsum(dU)``, increment
bounds on ``dU`` and bounds on the predicted plant states over ``Np``; ``Theta`` is affine in
``[u_base; x; x_prev]`` and all-zero rows of ``Gamma`` are dropped.  Input and increment bounds
are hard; the state bounds are hard while they can be met, and soft (exact penalty, least
violation, :mod:`controller.soft_constraints`) on a tick where they cannot.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import numpy as np
import scipy.linalg

from controller.dense_qp import FAILED, SOFTENED, SOLVED, UNCONSTRAINED, MpcKernel, fits
from controller.dlqr import dlqr
from controller.models import AugmentedModel
from controller.mpc_tuning import MpcTuning
from controller.qp import (
    ActiveSetKkt,
    QpResult,
    QpSolver,
    SolverName,
    is_infeasible,
    make_solver,
)
from controller.soft_constraints import SoftConstraints, SoftQp

__all__ = [
    "FEASIBILITY_TOL",
    "IncrementalMpc",
    "MpcLimits",
    "MpcSolution",
    "prediction_matrices",
]

_ROW_EPS = 1e-13
FEASIBILITY_TOL = 1e-9


@dataclass(frozen=True)
class MpcLimits:
    """Bounds of one subsystem (``inf`` where a quantity is free).

    Attributes
    ----------
    input_min, input_max : ndarray of shape (n_inputs,)
        Bounds on the input ``u``.
    input_step_max : ndarray of shape (n_inputs,)
        Bound on ``|dU|`` per sample.
    state_min, state_max : ndarray of shape (n_states,)
        Bounds on the predicted plant states over the prediction horizon.
    """

    input_min: np.ndarray
    input_max: np.ndarray
    input_step_max: np.ndarray
    state_min: np.ndarray
    state_max: np.ndarray

    def __post_init__(self) -> None:
        if np.any(self.input_min > self.input_max):
            raise ValueError("input_min must not exceed input_max")
        if np.any(self.state_min > self.state_max):
            raise ValueError("state_min must not exceed state_max")
        if np.any(self.input_step_max <= 0.0):
            raise ValueError("input_step_max must be > 0")

    @classmethod
    def unbounded(cls, n_states: int, n_inputs: int) -> MpcLimits:
        """No constraint at all."""
        inf_u, inf_x = np.full(n_inputs, np.inf), np.full(n_states, np.inf)
        return cls(-inf_u, inf_u, inf_u.copy(), -inf_x, inf_x)

    def clip_input(self, u: np.ndarray) -> np.ndarray:
        """``u`` clipped into ``[input_min, input_max]``."""
        return np.clip(u, self.input_min, self.input_max)


@dataclass(frozen=True)
class MpcSolution:
    """One tick's result.

    Attributes
    ----------
    du : ndarray of shape (n_inputs,)
        First move ``dU(k|k)`` (receding horizon).
    status : str
        ``"unconstrained"`` (the unconstrained optimum is feasible, hence optimal), ``"solved"``
        (the hard QP's optimum), ``"softened"`` (the hard QP was infeasible: the soft QP's
        optimum, with the least state violation ``slack``), or ``"failed: <solver status>"``
        when no QP could be solved and ``du`` is the saturated unconstrained move.
    solved : bool
        False only when no QP could be solved.
    iterations : int
        QP iterations (0 on the unconstrained path).
    active : tuple of int
        Indices of the constraint rows active at the solution.
    cost : float
        ``1/2 dU' H dU + q' dU`` at the returned sequence.
    slack : ndarray of shape (n_soft_states,)
        How far each constrained state (:attr:`IncrementalMpc.soft_state_names`) is allowed
        past its bounds over the horizon (0 unless softened).
    qp_time_s : float
        Wall time of the QP solves of this tick (0 on the unconstrained path).
    """

    du: np.ndarray
    status: str
    solved: bool
    iterations: int
    active: tuple[int, ...] = field(default=())
    cost: float = 0.0
    slack: np.ndarray = field(default_factory=lambda: np.zeros(0))
    qp_time_s: float = 0.0

    @property
    def softened(self) -> bool:
        """Whether the state constraints had to be softened at this tick."""
        return self.status == "softened"


def prediction_matrices(
    A_hat: np.ndarray, B_hat: np.ndarray, horizon: int, control_horizon: int
) -> tuple[np.ndarray, np.ndarray]:
    """Stacked prediction ``X = F X_hat(k) + Phi dU`` over ``m = 1..Np`` (eq. 12-13, full state).

    Returns
    -------
    F : ndarray of shape (Np*n, n)
        ``[A_hat; A_hat^2; ...; A_hat^Np]``.
    Phi : ndarray of shape (Np*n, Nc*m)
        Block lower-triangular Toeplitz matrix of ``A_hat^(i-j) B_hat``.
    """
    n, m = B_hat.shape
    powers = [np.eye(n)]
    for _ in range(horizon):
        powers.append(A_hat @ powers[-1])
    F = np.vstack(powers[1:])
    Phi = np.zeros((horizon * n, control_horizon * m))
    for i in range(horizon):
        for j in range(min(i + 1, control_horizon)):
            Phi[i * n : (i + 1) * n, j * m : (j + 1) * m] = powers[i - j] @ B_hat
    return F, Phi


class IncrementalMpc:
    """Constrained incremental MPC of one subsystem, RMPC or IMPC.

    Parameters
    ----------
    model : AugmentedModel
        The augmented model of eq. (10).
    tuning : MpcTuning
        Horizons, weights and, for IMPC, ``tau`` and ``beta``.
    limits : MpcLimits
        Input, input-increment and predicted-state bounds.
    solver : {"active-set", "osqp", "hildreth"}
        QP backend for ticks where a constraint is active.  ``"active-set"`` runs the whole tick
        in C (:class:`~controller.dense_qp.MpcKernel`), or OSQP for a QP beyond its size (more
        than 16 variables); the others run in Python around OSQP or Hildreth's procedure, with
        a warm-started active set.
    """

    def __init__(
        self,
        model: AugmentedModel,
        tuning: MpcTuning,
        limits: MpcLimits,
        solver: SolverName = "active-set",
    ) -> None:
        self.model = model
        self.tuning = tuning
        self.limits = limits
        n_aug, m = model.n_states, model.n_inputs
        n = model.plant.n_states
        Np, Nc = tuning.prediction_horizon, tuning.control_horizon
        p = model.plant.n_outputs

        Q_hat = tuning.output_weight * np.eye(p)
        self.Q_bar = model.C_hat.T @ Q_hat @ model.C_hat
        self.R_bar = tuning.input_weight * np.eye(m)
        if tuning.kind == "impc":
            beta, tau = tuning.beta, tuning.tau
            self.S_inf, self.K_sigma = dlqr(
                model.A_hat / beta, model.B_hat / beta, self.Q_bar, self.R_bar
            )
            sigma2 = tuning.sigma**2
            Q_stage = sigma2 * self.Q_bar + (1.0 - sigma2) * self.S_inf
            R_stage = sigma2 * self.R_bar
            state_w = tau ** (-2.0 * np.arange(1, Np + 1))
            input_w = tau ** (-2.0 * np.arange(Nc))
        else:
            Q_stage, R_stage = self.Q_bar, self.R_bar
            state_w, input_w = np.ones(Np), np.ones(Nc)
        self.Q_stage, self.R_stage = Q_stage, R_stage

        F, Phi = prediction_matrices(model.A_hat, model.B_hat, Np, Nc)
        self.F, self.Phi = F, Phi
        W = scipy.linalg.block_diag(*(w * Q_stage for w in state_w))
        Rb = scipy.linalg.block_diag(*(v * R_stage for v in input_w))
        H = 2.0 * (Phi.T @ W @ Phi + Rb)
        self.H = 0.5 * (H + H.T)
        self._G = 2.0 * Phi.T @ W @ F  # q = G X_bar
        self._K_full = -np.linalg.solve(self.H, self._G)  # unconstrained dU* = K_full X_bar
        self._H_inv = np.linalg.inv(self.H)
        self.K_receding = -self._K_full[:m]  # dU(k) = -K_receding X_bar(k)

        self._build_constraints(n, m, n_aug, Np, Nc, F, Phi)
        soft_rows = self._row_state >= 0
        self.soft: SoftConstraints | None = (
            SoftConstraints.for_rows(self._row_state, tuning.soft_linear_weight,
                                     tuning.soft_quadratic_weight)
            if soft_rows.any() else None
        )
        n_s = 0 if self.soft is None else self.soft.n_slacks
        names = model.plant.state_names
        #: The constrained plant states, in the order of :attr:`MpcSolution.slack`.
        self.soft_state_names: tuple[str, ...] = tuple(
            names[s] if s < len(names) else f"x{s}" for s in (self.soft.states if self.soft
                                                              else ())
        )
        if solver == "active-set" and not fits(*self.Gamma.shape[::-1], n_s):
            solver = "osqp"  # beyond the dense solver's size (long control horizons)
        self._solver: QpSolver | None = (
            make_solver(solver, self.H, self.Gamma) if self.Gamma.shape[0] else None
        )
        self.solver_name = solver
        self._warm_active = np.zeros(0, dtype=np.intp)
        self._kkt = ActiveSetKkt(self.H, self.Gamma)
        self._certificate: np.ndarray | None = None
        # When the state constraints cannot all be met: the soft QP over w = [dU; eps].
        self._soft_qp: SoftQp | None = None
        self._kkt_soft: ActiveSetKkt | None = None
        self._warm_soft = np.zeros(0, dtype=np.intp)
        if self.soft is not None:
            H_w, Gamma_w = self.soft.hessian(self.H), self.soft.constraints(self.Gamma)
            self._soft_qp = SoftQp(self.soft, make_solver(solver, H_w, Gamma_w), self.H.shape[0])
            self._kkt_soft = ActiveSetKkt(H_w, Gamma_w)
        # [q; dU*; Gamma dU* - Theta_affine v] = fused [X_bar; u_base; x; x_prev].
        self._n_z = self.H.shape[0]
        n_e = self._G.shape[1]
        top = np.hstack((self._G, np.zeros((self._n_z, self._theta_affine.shape[1]))))
        mid = np.hstack((self._K_full, np.zeros((self._n_z, self._theta_affine.shape[1]))))
        low = np.hstack((self.Gamma @ self._K_full, -self._theta_affine))
        self._fused = np.vstack((top, mid, low)).reshape(-1, n_e + self._theta_affine.shape[1])
        #: The native tick (``solver="active-set"``), else None.
        self.kernel: MpcKernel | None = (
            MpcKernel(
                self.H, self.Gamma, self._fused, self._theta0, n_e, FEASIBILITY_TOL,
                None if self.soft is None else self.soft.native(self.H, self.Gamma),
            )
            if solver == "active-set"
            else None
        )

    # ------------------------------------------------------------------ construction
    def _build_constraints(
        self, n: int, m: int, n_aug: int, Np: int, Nc: int, F: np.ndarray, Phi: np.ndarray
    ) -> None:
        lim = self.limits
        rows: list[np.ndarray] = []
        theta0: list[float] = []
        affine: list[np.ndarray] = []  # coefficient rows on v = [u_base; x; x_prev]
        row_state: list[int] = []  # the plant state a row bounds (-1: an input row)
        n_v = m + 2 * n

        def add(row: np.ndarray, bound: float, coeff: np.ndarray, state: int = -1) -> None:
            if np.isfinite(bound):
                rows.append(row)
                theta0.append(bound)
                affine.append(coeff)
                row_state.append(state)

        # Input bounds: u_base + sum_{l<=j} dU_l within [u_min, u_max].
        for j in range(Nc):
            for i in range(m):
                row = np.zeros(Nc * m)
                row[i : (j + 1) * m : m] = 1.0
                coeff = np.zeros(n_v)
                coeff[i] = -1.0
                add(row, lim.input_max[i], coeff)
                add(-row, -lim.input_min[i], -coeff)
        # Increment bounds |dU_j| <= du_max.
        for j in range(Nc):
            for i in range(m):
                row = np.zeros(Nc * m)
                row[j * m + i] = 1.0
                add(row, lim.input_step_max[i], np.zeros(n_v))
                add(-row, lim.input_step_max[i], np.zeros(n_v))
        # Predicted plant states x(k+m) = x + sum_{l<=m} dx(k+l), dx = first n of X_hat.
        # X_hat(k) = J_x x + J_xp x_prev.
        C = self.model.plant.C
        J_x = np.vstack((np.eye(n), C))
        J_xp = np.vstack((-np.eye(n), np.zeros_like(C)))
        cum_F = np.zeros((n, n_aug))
        cum_Phi = np.zeros((n, Nc * m))
        for step in range(self.tuning.state_constraint_steps):
            block = slice(step * n_aug, step * n_aug + n)
            cum_F = cum_F + F[block]
            cum_Phi = cum_Phi + Phi[block]
            S_x = np.eye(n) + cum_F @ J_x
            S_xp = cum_F @ J_xp
            for s in range(n):
                coeff = np.concatenate((np.zeros(m), -S_x[s], -S_xp[s]))
                add(cum_Phi[s].copy(), lim.state_max[s], coeff, s)
                add(-cum_Phi[s], -lim.state_min[s], -coeff, s)

        Gamma = np.array(rows).reshape(len(rows), Nc * m)
        keep = np.abs(Gamma).max(axis=1) > _ROW_EPS if len(rows) else np.zeros(0, bool)
        self.Gamma = Gamma[keep]
        self._theta0 = np.array(theta0)[keep]
        self._theta_affine = np.array(affine).reshape(len(rows), n_v)[keep]
        self._row_state = np.array(row_state, dtype=int)[keep]
        #: Rows that bound inputs and increments only (hard, and always jointly feasible).
        self.input_rows = np.flatnonzero(self._row_state < 0)

    # ------------------------------------------------------------------ per tick
    def theta(self, u_base: np.ndarray, x: np.ndarray, x_prev: np.ndarray) -> np.ndarray:
        """Right-hand side ``Theta`` of the constraints for the current tick."""
        return self._theta0 + self._theta_affine @ np.concatenate((u_base, x, x_prev))

    def solve(
        self,
        error_state: np.ndarray,
        u_base: np.ndarray,
        x: np.ndarray,
        x_prev: np.ndarray,
    ) -> MpcSolution:
        """One receding-horizon step.

        Parameters
        ----------
        error_state : ndarray of shape (n_aug,)
            ``X_bar(k) = X_hat(k) - X_hat_ref(k)``.
        u_base : ndarray of shape (n_inputs,)
            The input the increments are added to (``u(k-1)``, realised).
        x, x_prev : ndarray of shape (n_states,)
            Plant states at ``k`` and ``k-1`` (for the state constraints).

        Returns
        -------
        MpcSolution
            Never raises and never contains NaN for finite arguments.
        """
        if self.kernel is not None:
            row = self.kernel.tick(np.concatenate((error_state, u_base, x, x_prev)))
            return self._from_kernel(row, u_base)
        # One product gives q, the unconstrained optimum dU* and Gamma dU* - (Theta - theta0).
        r = self._fused @ np.concatenate((error_state, u_base, x, x_prev))
        nz = self._n_z
        q, dU = r[:nz], r[nz : 2 * nz]
        m = self.model.n_inputs
        if self._solver is None:
            return MpcSolution(dU[:m], "unconstrained", True, 0, (), 0.5 * float(q @ dU),
                               self._no_slack())
        # The unconstrained optimum is the QP's optimum when it is feasible (convexity).
        if float(np.max(r[2 * nz :] - self._theta0)) <= FEASIBILITY_TOL:
            return MpcSolution(dU[:m], "unconstrained", True, 0, (), 0.5 * float(q @ dU),
                               self._no_slack())
        started = time.perf_counter()
        solution = self._solve_constrained(q, dU, self.theta(u_base, x, x_prev), u_base)
        return replace(solution, qp_time_s=time.perf_counter() - started)

    def _solve_constrained(self, q: np.ndarray, dU: np.ndarray, theta: np.ndarray,
                           u_base: np.ndarray) -> MpcSolution:
        """The hard QP of a tick whose unconstrained optimum is infeasible, or its soft form."""
        assert self._solver is not None
        m = self.model.n_inputs
        # Warm active set: last tick's active constraints, solved exactly; accepted only if it
        # satisfies the KKT conditions, so it is then the (unique) optimum.
        warm = (
            self._kkt.solve(q, theta, self._warm_active)
            if self._warm_active.size
            else None
        )
        if warm is not None:
            return MpcSolution(
                warm[:m], "solved", True, 0, tuple(int(i) for i in self._warm_active),
                self._cost(warm, q), self._no_slack(),
            )
        if is_infeasible(self._certificate, theta):
            # Last infeasible tick's Farkas certificate proves this one infeasible too.
            result = QpResult(dU, False, "primal infeasible", 0, self._certificate)
        else:
            result = self._solver.solve(q, theta)
            if result.certificate is not None:
                self._certificate = result.certificate
        if result.solved:
            slack = theta - self.Gamma @ result.z
            active = np.flatnonzero(slack <= 1e-7 * (1.0 + np.abs(theta)))
            self._warm_active = active
            return MpcSolution(
                result.z[:m].copy(), "solved", True, result.iterations,
                tuple(int(i) for i in active), self._cost(result.z, q), self._no_slack(),
            )
        iterations = result.iterations
        if self._soft_qp is not None:
            soft = self._solve_soft(q, theta)
            if soft is not None:
                w, slack, soft_iterations = soft
                return MpcSolution(
                    w[:m].copy(), "softened", True, iterations + soft_iterations, (),
                    self._cost(w[: self._n_z], q), slack,
                )
        du = self._saturate(dU[:m], u_base)
        return MpcSolution(du, f"failed: {result.status}; saturated", False, iterations,
                           slack=self._no_slack())

    def _solve_soft(self, q: np.ndarray, theta: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray, int] | None:
        """The soft QP's optimum ``w = [dU; eps]``, its slack and iterations (``None``: not
        solved), warm-started from the last softened tick's active set."""
        assert self._soft_qp is not None and self._kkt_soft is not None
        soft = self._soft_qp.soft
        q_w, theta_w = soft.linear_cost(q), soft.bounds(theta)
        w = (self._kkt_soft.solve(q_w, theta_w, self._warm_soft) if self._warm_soft.size
             else None)
        iterations = 0
        if w is None:
            result, _ = self._soft_qp.solve(q, theta)
            if not result.solved:
                return None
            w, iterations = result.z, result.iterations
            slack = theta_w - self._kkt_soft.Gamma @ w
            self._warm_soft = np.flatnonzero(slack <= 1e-7 * (1.0 + np.abs(theta_w)))
        return w, np.maximum(w[self._n_z:], 0.0), iterations

    def _no_slack(self) -> np.ndarray:
        return np.zeros(0 if self.soft is None else self.soft.n_slacks)

    def _from_kernel(self, row: np.ndarray, u_base: np.ndarray) -> MpcSolution:
        """An :class:`MpcSolution` from a native tick's output row (``MpcKernel.tick``)."""
        assert self.kernel is not None
        m, nz = self.model.n_inputs, self._n_z
        cost, code, count, n_active = row[nz : nz + 4].tolist()
        status, iterations = int(code), int(count)
        active = tuple(int(a) for a in row[nz + 4 : nz + 4 + int(n_active)].tolist())
        qp_time = float(row[-1])
        slack = self.kernel.slack(row).copy()
        if status == UNCONSTRAINED:
            return MpcSolution(row[:m].copy(), "unconstrained", True, 0, (), cost, slack)
        if status == SOLVED:
            return MpcSolution(row[:m].copy(), "solved", True, iterations, active, cost, slack,
                               qp_time)
        if status == SOFTENED:
            return MpcSolution(row[:m].copy(), "softened", True, iterations, (), cost, slack,
                               qp_time)
        assert status == FAILED
        du = self._saturate(row[:m], u_base)
        return MpcSolution(du, "failed: primal infeasible; saturated", False, iterations,
                           slack=slack, qp_time_s=qp_time)

    def moves_batch(self, V: np.ndarray, u_base: np.ndarray
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """First moves, statuses and slacks of ``k`` native ticks (``solver="active-set"``).

        Parameters
        ----------
        V : ndarray of shape (k, n_e)
            Rows ``[X_bar; u_base; x; x_prev]``.
        u_base : ndarray of shape (k, n_inputs)
            The ``u_base`` of each row (a failed tick saturates around it).

        Returns
        -------
        du : ndarray of shape (k, n_inputs)
        status : ndarray of shape (k,)
            ``UNCONSTRAINED``, ``SOLVED``, ``SOFTENED`` or ``FAILED`` (:mod:`controller.dense_qp`).
        slack : ndarray of shape (k, n_soft_states)
        """
        assert self.kernel is not None, "moves_batch needs solver='active-set'"
        rows = self.kernel.ticks(V)
        m = self.model.n_inputs
        du = rows[:, :m].copy()
        status = rows[:, self._n_z + 1].astype(np.intp)
        if FAILED in status.tolist():
            for i in np.flatnonzero(status == FAILED):
                du[i] = self._saturate(du[i], u_base[i])
        return du, status, self.kernel.slack(rows).copy()

    def fast_path_matrices(self) -> tuple[np.ndarray, np.ndarray, int, int]:
        """What a batch of controllers needs for the unconstrained step of :meth:`solve`.

        Returns ``(fused_t, theta0, n_z, n_inputs)``: for rows ``v = [X_bar; u_base; x; x_prev]``,
        ``v @ fused_t = [q; dU*; Gamma dU* - Theta_affine v]``, and ``dU*`` is the tick's answer
        when ``max(last block - theta0) <= FEASIBILITY_TOL``.
        """
        return self._fused.T.copy(), self._theta0, self._n_z, self.model.n_inputs

    def _saturate(self, du: np.ndarray, u_base: np.ndarray) -> np.ndarray:
        """The move clipped to the increment and input bounds (always feasible for those)."""
        lim = self.limits
        lo = np.maximum(-lim.input_step_max, lim.input_min - u_base)
        hi = np.minimum(lim.input_step_max, lim.input_max - u_base)
        hi = np.maximum(hi, lo)
        out = np.clip(du, lo, hi)
        return np.where(np.isfinite(out), out, 0.0)

    def _cost(self, dU: np.ndarray, q: np.ndarray) -> float:
        return float(0.5 * dU @ self.H @ dU + q @ dU)

    # ------------------------------------------------------------------ analysis
    @property
    def condition_number(self) -> float:
        """2-norm condition number of the QP Hessian ``H``."""
        return float(np.linalg.cond(self.H))

    def closed_loop_matrix(self) -> np.ndarray:
        """Unconstrained receding-horizon closed loop ``A_hat - B_hat K_receding``."""
        return self.model.A_hat - self.model.B_hat @ self.K_receding
