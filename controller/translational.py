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

With an :class:`~controller.inner_loop.InnerLoop` the prediction model includes the attitude
loop's delay and lag on the horizontal force (an option, not the paper's model); its extra states
are the force realised now (the last thrust along the measured attitude) and the commands still
in the delay line.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from controller.contract import TickDiagnostics
from controller.inner_loop import InnerLoop, realised_horizontal_force
from controller.models import augment, translational_model
from controller.mpc import IncrementalMpc, MpcLimits
from controller.mpc_tuning import MpcTuning
from controller.params import QuadrotorParams
from controller.qp_problem import SolverName
from controller.thrust import AttitudeTargetShaper
from interfaces.types import ANGLES, AttitudeTarget, ReferenceSample, translational_state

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

    def mpc_limits(self, params: QuadrotorParams, n_states: int = 6) -> MpcLimits:
        """The TS limits as bounds on ``u = [u_x, u_y, u_z]`` and on ``X_T`` (``n_states``
        beyond the paper's six are free: an inner loop's states)."""
        mg = params.hover_thrust_n
        horizontal = mg * np.tan(self.max_tilt_rad)
        v = self.velocity_max_m_s
        state_max = np.concatenate((np.array([np.inf, v, np.inf, v, np.inf, v]),
                                    np.full(n_states - 6, np.inf)))
        return MpcLimits(
            input_min=np.array([-horizontal, -horizontal, -mg]),
            input_max=np.array([horizontal, horizontal, params.max_thrust_n - mg]),
            input_step_max=np.array(self.force_step_max_n, dtype=float),
            state_min=-state_max,
            state_max=state_max,
        )


class TranslationalController:
    """TS MPC of one UAV plus its consensus term, producing :class:`AttitudeTarget`: IMPC or
    RMPC (by its tuning's ``kind``) as a :class:`~controller.contract.TranslationalLaw`.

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
    inner_loop : InnerLoop, optional
        The attitude loop's response in the prediction model (``None``: the paper's model, the
        force applied at once).
    """

    def __init__(
        self,
        params: QuadrotorParams,
        tuning: MpcTuning,
        limits: TranslationalLimits,
        solver: SolverName = "active-set",
        inner_loop: InnerLoop | None = None,
    ) -> None:
        self.params = params
        self.limits = limits
        self.period_s = tuning.period_s
        self.inner_loop = inner_loop
        if inner_loop is None:
            plant = translational_model(params, tuning.period_s, tuning.discretization)
            self._delay = 0
        else:
            plant = inner_loop.translational_model(params.mass_kg, tuning.period_s)
            self._delay = inner_loop.delay_ticks(tuning.period_s)
        model = augment(plant)
        self.mpc = IncrementalMpc(model, tuning, limits.mpc_limits(params, plant.n_states), solver)
        self._x_prev: np.ndarray | None = None
        self._ref_prev: np.ndarray | None = None
        self._u_m = np.zeros(3)
        self._shaper = AttitudeTargetShaper(params, tuning.period_s, limits.max_tilt_rad)
        #: The horizontal commands in the delay line (newest first) and the last thrust.
        self._sent = np.zeros((self._delay, 2))
        self._thrust_n = params.hover_thrust_n

    def step(
        self,
        state: np.ndarray,
        reference: ReferenceSample,
        consensus_force_n: np.ndarray,
        yaw_rad: float = 0.0,
    ) -> tuple[AttitudeTarget, TickDiagnostics]:
        """One TS tick (:meth:`controller.contract.TranslationalLaw.step`).

        Parameters
        ----------
        state : ndarray of shape (12,)
            The vehicle state (``interfaces.types.STATE_NAMES`` order).
        reference : ReferenceSample
            This vehicle's reference at this tick.
        consensus_force_n : ndarray of shape (3,)
            ``u_c(k)`` of eq. (8) [N].
        yaw_rad : float
            Reference yaw ``psi_r`` (the paper uses 0).

        Returns
        -------
        target : AttitudeTarget
            Thrust, reference angles and their rates.
        diagnostics : TickDiagnostics
            The QP's report (its constrained states named by ``mpc.soft_state_names``).
        """
        x, x_ref = self._model_states(state, reference)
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
        if self._delay:
            self._sent = np.vstack((shaped.realized_force_n[:2], self._sent[:-1]))
        self._thrust_n = target.thrust_n
        return target, TickDiagnostics.of(solution, self.mpc.soft_state_names)

    def observe(self, state: np.ndarray, reference: ReferenceSample) -> None:
        """A tick this controller does not answer (it fell behind and answers a newer state).

        The vehicle flew the previous target again (zero-order hold), so ``u_m`` and the delay
        line keep their commands; the state joins the history, so that the next tick's
        increment ``Delta X(k) = X(k) - X(k - 1)`` of eq. (9) spans one period, not the gap.

        Parameters
        ----------
        state : ndarray of shape (12,)
            The vehicle state of the skipped tick.
        reference : ReferenceSample
            This vehicle's reference at that tick.
        """
        x, x_ref = self._model_states(state, reference)
        if self._delay:  # the held command was flown again
            self._sent = np.vstack((self._sent[:1], self._sent[:-1]))
        self._x_prev, self._ref_prev = x, x_ref

    def _model_states(self, state: np.ndarray,
                      reference: ReferenceSample) -> tuple[np.ndarray, np.ndarray]:
        """The TS model's state ``X_T`` of eq. (5) and its reference (extended by the inner
        loop's states when the TS models the attitude loop)."""
        x = translational_state(state)
        x_ref = reference.translational()
        if self.inner_loop is not None:
            realised = realised_horizontal_force(self._thrust_n, *state[ANGLES].tolist())
            x = self.inner_loop.extended_state(x, realised, self._sent)
            x_ref = np.concatenate((x_ref, np.zeros(x.size - x_ref.size)))
        return x, x_ref

    def reset_to_hover(self) -> None:
        """Forget the history: the next tick starts from hover (``u_m = 0``)."""
        self._x_prev = self._ref_prev = None
        self._u_m = np.zeros(3)
        self._shaper.reset()
        self._sent = np.zeros((self._delay, 2))
        self._thrust_n = self.params.hover_thrust_n
