"""What a formation controller is: the two sides every controller of this toolkit implements.

A controller has the paper's two loops (section 3):

- :class:`TranslationalLaw`, the TS: on each UAV's companion computer, once per ``T_T``, from the
  vehicle's state, its reference and the consensus force ``u_c`` of eq. (8) to the attitude
  target of eq. (18)-(20) (IMPC and RMPC:
  :class:`~controller.translational.TranslationalController`; the SMC:
  :class:`~controller.smc.SlidingModePosition`);
- :class:`AttitudeLoops`, the RS: the attitude loops of every vehicle of a world, stepped together
  once per ``T_R``, from the states and the latest targets to the torque inputs ``[U2, U3, U4]``
  of eq. (21) (IMPC and RMPC: :class:`~controller.attitude.AttitudeControllerBank`; the SMC:
  :class:`~controller.smc.SlidingModeAttitudeBank`).

Each TS tick reports its :class:`TickDiagnostics` (the logs' ``diag`` channel).  The controllers
by name, and how to add one, are in :mod:`controller.registry`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Protocol, runtime_checkable

import numpy as np

from interfaces.types import AttitudeTarget, ReferenceSample

if TYPE_CHECKING:
    from controller.mpc import MpcSolution

__all__ = ["NO_QP", "AttitudeLoops", "TickDiagnostics", "TranslationalLaw"]


@dataclass(frozen=True)
class TickDiagnostics:
    """What one controller reports about one TS tick (empty QP fields for a law without a QP).

    ``softened`` names the states whose bounds the tick had to soften (the hard QP was
    infeasible) and ``slack`` says by how much each (m/s for the TS velocities); ``qp_time_s``
    is the wall time of its QP solves [s].
    """

    status: str
    solved: bool
    iterations: int
    active_constraints: int
    cost: float
    softened: tuple[str, ...] = ()
    slack: tuple[float, ...] = ()
    qp_time_s: float = 0.0

    @classmethod
    def of(cls, solution: MpcSolution | None,
           state_names: tuple[str, ...] = ()) -> TickDiagnostics:
        """The diagnostics of an MPC tick.

        Parameters
        ----------
        solution : MpcSolution or None
            The tick's QP result (``None``: a controller without a QP, :data:`NO_QP`).
        state_names : tuple of str
            The names of its constrained states
            (:attr:`controller.mpc.IncrementalMpc.soft_state_names`), in the order of
            ``solution.slack``.

        Returns
        -------
        TickDiagnostics
        """
        if solution is None:
            return NO_QP
        softened = tuple((name, float(eps)) for name, eps in
                         zip(state_names, solution.slack, strict=False) if eps > 0.0)
        return cls(
            solution.status, solution.solved, solution.iterations, len(solution.active),
            solution.cost, tuple(name for name, _ in softened),
            tuple(eps for _, eps in softened), solution.qp_time_s,
        )


#: The diagnostics of every tick of a law without a QP (the SMC).
NO_QP = TickDiagnostics("no qp", True, 0, 0, 0.0)


@runtime_checkable
class TranslationalLaw(Protocol):
    """The TS of one UAV: one attitude target per tick ``k`` (period ``T_T``)."""

    def step(
        self,
        state: np.ndarray,
        reference: ReferenceSample,
        consensus_force_n: np.ndarray,
        yaw_rad: float = 0.0,
    ) -> tuple[AttitudeTarget, TickDiagnostics]:
        """One TS tick.

        Parameters
        ----------
        state : ndarray of shape (12,)
            The vehicle state ``X(k)`` (``interfaces.types.STATE_NAMES`` order: m, m/s, rad,
            rad/s; ENU world, FLU body).
        reference : ReferenceSample
            This vehicle's reference ``R(k)`` at this tick (its formation offset included).
        consensus_force_n : ndarray of shape (3,)
            The consensus force ``u_c(k)`` of eq. (8) [N].
        yaw_rad : float
            Reference yaw ``psi_r`` [rad] (the paper uses 0).

        Returns
        -------
        target : AttitudeTarget
            Thrust ``U1`` [N], reference angles ``phi_r, theta_r, psi_r`` [rad] and their rates
            [rad/s] (eq. 18-20).
        diagnostics : TickDiagnostics
            The tick's QP report (:data:`NO_QP` for a law without one).
        """
        ...

    def observe(self, state: np.ndarray, reference: ReferenceSample) -> None:
        """A tick seen and not answered (the controller fell behind and answers a newer one):
        the vehicle flew the previous target again; a law with a memory of past states takes
        this one in (a memoryless law ignores it).

        Parameters
        ----------
        state : ndarray of shape (12,)
            The vehicle state of the skipped tick.
        reference : ReferenceSample
            This vehicle's reference at that tick.
        """
        ...


@runtime_checkable
class AttitudeLoops(Protocol):
    """The RS of the ``n`` vehicles of a world: their attitude loops, one step per ``T_R``.

    Attributes
    ----------
    soft_state_names : tuple of str
        The constrained states whose bounds a step may soften, in the order of the ``slack``
        columns of :meth:`step` (empty for a law without a QP).
    """

    soft_state_names: tuple[str, ...]

    def step(
        self, states: np.ndarray, targets: Sequence[AttitudeTarget]
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """One attitude-loop step of every vehicle.

        Parameters
        ----------
        states : ndarray of shape (n, 12)
            The vehicles' states.
        targets : sequence of AttitudeTarget
            Their latest targets, one per vehicle.

        Returns
        -------
        torques : ndarray of shape (n, 3)
            ``[U2, U3, U4]`` of every vehicle [N, N, N m] (eq. 21), within the actuator bounds.
        status : ndarray of int, shape (n,)
            ``UNCONSTRAINED``, ``SOLVED``, ``SOFTENED`` or ``FAILED`` (:mod:`controller.dense_qp`).
        slack : ndarray of shape (n, len(soft_state_names))
            How far each vehicle's constrained states were allowed past their bounds.
        """
        ...

    def reset(self, index: int, state: np.ndarray) -> None:
        """Vehicle ``index`` (0-based) starts afresh from ``state``, shape (12,): its motors were
        stopped, so no torque is held and no increment remembered."""
        ...
