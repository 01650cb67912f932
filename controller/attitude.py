"""The RS controller (the vehicle's attitude loop): IMPC/RMPC tracking an attitude target.

It plays the autopilot's role (DESIGN.md section 1): at its own period ``T_R`` it tracks the
latest :class:`~interfaces.types.AttitudeTarget` and returns the torque-producing inputs
``[U2, U3, U4]`` (section 3.2, eq. 21).  The target is held constant over the window, as in the
paper: the reference of the error state is ``X_hat_ref = [0; phi_r, theta_r, psi_r]``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from controller.dense_qp import FAILED, SOFTENED, SOLVED, UNCONSTRAINED
from controller.models import augment, rotational_model
from controller.mpc import FEASIBILITY_TOL, IncrementalMpc, MpcLimits, MpcSolution
from controller.mpc_tuning import MpcTuning
from controller.params import QuadrotorParams
from controller.qp_problem import SolverName
from interfaces.types import AttitudeTarget, rotational_state

__all__ = ["AttitudeController", "AttitudeControllerBank", "AttitudeLimits"]


@dataclass(frozen=True)
class AttitudeLimits:
    """Bounds of the RS (Case 1 lists them).

    Attributes
    ----------
    tilt_max_rad : float
        ``|phi|, |theta| <`` this (the paper: pi/2).
    yaw_max_rad : float
        ``|psi| <=`` this.
    roll_pitch_rate_max_rad_s, yaw_rate_max_rad_s : float
        Angular-rate bounds over the prediction horizon.
    roll_pitch_input_max, yaw_input_max : float
        ``|U2|, |U3| <=`` and ``|U4| <=`` (N and N m).
    """

    tilt_max_rad: float = np.pi / 2
    yaw_max_rad: float = np.pi
    roll_pitch_rate_max_rad_s: float = 0.76
    yaw_rate_max_rad_s: float = 1.0
    roll_pitch_input_max: float = 5.61
    yaw_input_max: float = 0.16

    def __post_init__(self) -> None:
        for name, value in vars(self).items():
            if not value > 0.0:
                raise ValueError(f"attitude limit {name} must be > 0, got {value}")

    def mpc_limits(self) -> MpcLimits:
        """The RS limits as bounds on ``[U2, U3, U4]`` and on ``X_R``."""
        u_max = np.array([self.roll_pitch_input_max, self.roll_pitch_input_max, self.yaw_input_max])
        rp, yr = self.roll_pitch_rate_max_rad_s, self.yaw_rate_max_rad_s
        state_max = np.array([self.tilt_max_rad, rp, self.tilt_max_rad, rp, self.yaw_max_rad, yr])
        return MpcLimits(
            input_min=-u_max,
            input_max=u_max,
            input_step_max=np.full(3, np.inf),
            state_min=-state_max,
            state_max=state_max,
        )


class AttitudeController:
    """RS MPC tracking attitude targets.

    Parameters
    ----------
    params : QuadrotorParams
        Nominal model parameters.
    tuning : MpcTuning
        RS tuning (``period_s`` is ``T_R``).
    limits : AttitudeLimits
        RS bounds.
    solver : {"active-set", "osqp", "hildreth"}
        QP backend.
    """

    def __init__(
        self,
        params: QuadrotorParams,
        tuning: MpcTuning,
        limits: AttitudeLimits,
        solver: SolverName = "active-set",
    ) -> None:
        self.params = params
        self.limits = limits
        self.period_s = tuning.period_s
        model = augment(rotational_model(params, tuning.period_s, None, tuning.discretization))
        self.mpc = IncrementalMpc(model, tuning, limits.mpc_limits(), solver)
        self._x_prev: np.ndarray | None = None
        self._u = np.zeros(3)
        self._ref_aug = np.zeros(model.n_states)

    def step(self, state: np.ndarray, target: AttitudeTarget) -> tuple[np.ndarray, MpcSolution]:
        """One RS tick: torques ``[U2, U3, U4]`` for the current state and target.

        Parameters
        ----------
        state : ndarray of shape (12,)
            The vehicle state.
        target : AttitudeTarget
            The latest target received.
        """
        x = rotational_state(state)
        if self._x_prev is None:
            self._x_prev = x.copy()
        model = self.mpc.model
        ref = self._ref_aug
        ref[6] = target.roll_rad
        ref[7] = target.pitch_rad
        ref[8] = target.yaw_rad
        error = model.state(x, self._x_prev) - ref
        solution = self.mpc.solve(error, self._u, x, self._x_prev)
        self._u = self.mpc.limits.clip_input(self._u + solution.du)
        self._x_prev = x
        return self._u.copy(), solution

    @property
    def torques(self) -> np.ndarray:
        """The torque inputs last commanded."""
        return self._u.copy()


class AttitudeControllerBank:
    """``n`` attitude controllers of one tuning, stepped together: the RS of IMPC or RMPC as a
    world's :class:`~controller.contract.AttitudeLoops`.

    Every vehicle of a world flies the same RS MPC, so the unconstrained step of all of them is
    one matrix product; only the vehicles whose unconstrained optimum violates a constraint go
    through their own QP (:meth:`IncrementalMpc.solve`, with its warm active set).  The result
    equals stepping ``n`` :class:`AttitudeController` objects one by one.

    Parameters
    ----------
    params, tuning, limits, solver
        As for :class:`AttitudeController`.
    n : int
        Number of vehicles.
    """

    def __init__(
        self,
        params: QuadrotorParams,
        tuning: MpcTuning,
        limits: AttitudeLimits,
        n: int,
        solver: SolverName = "active-set",
    ) -> None:
        self.controllers = [AttitudeController(params, tuning, limits, solver) for _ in range(n)]
        mpc = self.controllers[0].mpc
        #: The native kernel is stateless, so one controller's serves every vehicle.
        self._native = mpc if mpc.kernel is not None else None
        self._fast = mpc.fast_path_matrices()
        #: The constrained states, in the order of the slack columns of :meth:`step`.
        self.soft_state_names = mpc.soft_state_names
        self._C_t = mpc.model.plant.C.T.copy()
        self._n_out = mpc.model.plant.n_outputs
        self._lo, self._hi = mpc.limits.input_min, mpc.limits.input_max
        self._x_prev: np.ndarray | None = None
        self._u = np.zeros((n, mpc.model.n_inputs))
        self._ref = np.zeros((n, mpc.model.n_states))
        #: Each step's rows ``[X_bar; u_base; x; x_prev]``, written in place, and their blocks
        #: ``x - x_prev``, ``C x`` (with ``X_bar`` these two), ``u_base``, ``x``, ``x_prev``.
        ends = np.cumsum([len(_RS_COLUMNS), self._n_out, mpc.model.n_inputs, len(_RS_COLUMNS),
                          len(_RS_COLUMNS)])
        self._rows = np.zeros((n, int(ends[-1])))
        self._blocks = tuple(slice(int(start), int(end))
                             for start, end in zip((0, *ends[:-1]), ends, strict=True))
        self._error_columns = slice(0, int(ends[1]))

    def reset(self, index: int, state: np.ndarray) -> None:
        """Vehicle ``index`` starts afresh from ``state`` (its motors were stopped): no torque
        yet, no increment remembered."""
        self._u[index] = 0.0
        if self._x_prev is not None:
            self._x_prev[index] = np.asarray(state)[_RS_COLUMNS]

    def step(
        self, states: np.ndarray, targets: Sequence[AttitudeTarget]
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """One attitude-loop step of every vehicle (:meth:`controller.contract.AttitudeLoops.step`).

        Parameters
        ----------
        states : ndarray of shape (n, 12)
            The vehicles' states.
        targets : sequence of AttitudeTarget
            Their latest targets.

        Returns
        -------
        torques : ndarray of shape (n, 3)
            ``[U2, U3, U4]`` of every vehicle.
        status : ndarray of shape (n,)
            ``UNCONSTRAINED``, ``SOLVED``, ``SOFTENED`` or ``FAILED`` (:mod:`controller.dense_qp`).
        slack : ndarray of shape (n, n_soft_states)
            How far each vehicle's constrained states (:attr:`soft_state_names`) were allowed
            past their bounds.
        """
        x = states.take(_RS_COLUMNS, axis=1)
        if self._x_prev is None:
            self._x_prev = x.copy()
        ref = self._ref
        for i, target in enumerate(targets):
            ref[i, -3] = target.roll_rad
            ref[i, -2] = target.pitch_rad
            ref[i, -1] = target.yaw_rad
        # The rows [x - x_prev, C x, u, x, x_prev], the first two less the reference, in place.
        rows = self._rows
        increment, outputs, u_base, now, before = self._blocks
        np.subtract(x, self._x_prev, out=rows[:, increment])
        rows[:, outputs] = x @ self._C_t
        error = rows[:, self._error_columns]
        error -= ref
        rows[:, u_base] = self._u
        rows[:, now] = x
        rows[:, before] = self._x_prev
        if self._native is not None:  # every tick of every vehicle in one native call
            du, status, slack = self._native.moves_batch(rows, self._u)
            self._move(du)
            self._x_prev = x
            return self._u.copy(), status, slack
        fused_t, theta0, n_z, n_in = self._fast
        r = rows @ fused_t
        du = r[:, n_z : n_z + n_in].copy()
        status = np.full(len(targets), UNCONSTRAINED, dtype=np.intp)
        slack = np.zeros((len(targets), len(self.soft_state_names)))
        if theta0.size:
            violation = np.max(r[:, 2 * n_z :] - theta0, axis=1)
            for i in np.flatnonzero(violation > FEASIBILITY_TOL):
                solution = self.controllers[i].mpc.solve(
                    error[i], self._u[i], x[i], self._x_prev[i]
                )
                du[i] = solution.du
                status[i] = (SOFTENED if solution.softened else SOLVED if solution.solved
                             else FAILED)
                slack[i] = solution.slack
        self._move(du)
        self._x_prev = x
        return self._u.copy(), status, slack

    def _move(self, du: np.ndarray) -> None:
        """``u <- clip(u + du)`` to the input bounds, in place."""
        np.add(self._u, du, out=self._u)
        self._u.clip(self._lo, self._hi, out=self._u)


_RS_COLUMNS = np.array([6, 9, 7, 10, 8, 11])  # interfaces.types.rotational_state, for (n, 12)
