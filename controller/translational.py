"""The TS controller of one UAV: IMPC/RMPC plus consensus into an attitude target.

One tick (period ``T_T``), following section 3.1 and Remark 1::

    X_bar(k) = [dX(k) - dX_r(k); C X(k) - C X_r(k)]        error state
    dU(k)    = MPC(X_bar, u_base)                          eq. (14)/(30), first move
    u_m(k)   = u_m(k-1) + dU(k)                            Remark 1, accumulated
    u(k)     = u_m(k) + u_c(k)                             u_c from eq. (8), not accumulated
    (U1, phi_r, theta_r) = eq. (18)-(19) of u(k), saturated
    rates    = eq. (20) backward differences

Anti-windup: ``u_m(k)`` is reset to the realised force minus ``u_c(k)`` after saturation, and the
MPC's input bounds apply to the total ``u_m(k-1) + u_c(k) + dU``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from controller.models import augment, translational_model
from controller.mpc import IncrementalMpc, MpcLimits, MpcSolution
from controller.mpc_tuning import MpcTuning
from controller.params import QuadrotorParams
from controller.qp_problem import SolverName
from controller.thrust import AttitudeTargetShaper
from interfaces.types import AttitudeTarget, ReferenceSample, translational_state

__all__ = ["TranslationalController", "TranslationalLimits"]


@dataclass(frozen=True)
class TranslationalLimits:
    """Bounds of the TS (Case 1 lists them).

    Attributes
    ----------
    velocity_max_m_s : float
        ``|x_dot|, |y_dot|, |z_dot| <= v_max`` over the prediction horizon.
    max_tilt_rad : float
        Bound on the commanded tilt; also sets the horizontal force bound ``m g tan(tilt)``.
    force_step_max_n : tuple of float
        ``|dU|`` bound per TS sample for ``(u_x, u_y, u_z)``; ``inf`` for none.
    """

    velocity_max_m_s: float = 1.5
    max_tilt_rad: float = 0.5
    force_step_max_n: tuple[float, float, float] = (np.inf, np.inf, np.inf)

    def __post_init__(self) -> None:
        if not self.velocity_max_m_s > 0.0:
            raise ValueError(f"velocity_max_m_s must be > 0, got {self.velocity_max_m_s}")
        if not 0.0 < self.max_tilt_rad < np.pi / 2:
            raise ValueError(f"max_tilt_rad must be in (0, pi/2), got {self.max_tilt_rad}")
        if any(not v > 0.0 for v in self.force_step_max_n):
            raise ValueError("force_step_max_n must be > 0")

    def mpc_limits(self, params: QuadrotorParams) -> MpcLimits:
        """The TS limits as bounds on ``u = [u_x, u_y, u_z]`` and on ``X_T``."""
        mg = params.hover_thrust_n
        horizontal = mg * np.tan(self.max_tilt_rad)
        v = self.velocity_max_m_s
        state_max = np.array([np.inf, v, np.inf, v, np.inf, v])
        return MpcLimits(
            input_min=np.array([-horizontal, -horizontal, -mg]),
            input_max=np.array([horizontal, horizontal, params.max_thrust_n - mg]),
            input_step_max=np.array(self.force_step_max_n, dtype=float),
            state_min=-state_max,
            state_max=state_max,
        )


class TranslationalController:
    """TS MPC of one UAV plus its consensus term, producing :class:`AttitudeTarget`.

    Parameters
    ----------
    params : QuadrotorParams
        Nominal model parameters.
    tuning : MpcTuning
        TS tuning (``period_s`` is ``T_T``).
    limits : TranslationalLimits
        TS bounds.
    solver : {"active-set", "osqp", "hildreth"}
        QP backend.
    """

    def __init__(
        self,
        params: QuadrotorParams,
        tuning: MpcTuning,
        limits: TranslationalLimits,
        solver: SolverName = "active-set",
    ) -> None:
        self.params = params
        self.limits = limits
        self.period_s = tuning.period_s
        model = augment(translational_model(params, tuning.period_s, tuning.discretization))
        self.mpc = IncrementalMpc(model, tuning, limits.mpc_limits(params), solver)
        self._x_prev: np.ndarray | None = None
        self._ref_prev: np.ndarray | None = None
        self._u_m = np.zeros(3)
        self._shaper = AttitudeTargetShaper(params, tuning.period_s, limits.max_tilt_rad)

    def step(
        self,
        state: np.ndarray,
        reference: ReferenceSample,
        consensus_force_n: np.ndarray,
        yaw_rad: float = 0.0,
    ) -> tuple[AttitudeTarget, MpcSolution]:
        """One TS tick.

        Parameters
        ----------
        state : ndarray of shape (12,)
            The vehicle state (``interfaces.types.STATE_NAMES`` order).
        reference : ReferenceSample
            This vehicle's reference at this tick.
        consensus_force_n : ndarray of shape (3,)
            ``u_c(k)`` of eq. (8).
        yaw_rad : float
            Reference yaw ``psi_r`` (the paper uses 0).

        Returns
        -------
        target : AttitudeTarget
            Thrust, reference angles and their rates.
        solution : MpcSolution
            The QP's diagnostics.
        """
        x = translational_state(state)
        x_ref = reference.translational()
        if self._x_prev is None:
            self._x_prev, self._ref_prev = x.copy(), x_ref.copy()
        model = self.mpc.model
        error = model.state(x, self._x_prev) - model.state(x_ref, self._ref_prev)
        u_c = np.asarray(consensus_force_n, dtype=float)
        u_base = self._u_m + u_c
        solution = self.mpc.solve(error, u_base, x, self._x_prev)
        u = u_base + solution.du
        target, shaped = self._shaper.shape(u, yaw_rad)
        self._u_m = shaped.realized_force_n - u_c
        self._x_prev, self._ref_prev = x, x_ref
        return target, solution

    def reset_to_hover(self) -> None:
        """Forget the history: the next tick starts from hover (``u_m = 0``)."""
        self._x_prev = self._ref_prev = None
        self._u_m = np.zeros(3)
        self._shaper.reset()
