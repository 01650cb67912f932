"""The sliding-mode baseline of Case 1: a dual closed-loop SMC formation controller.

The paper compares IMPC with the consensus-based sliding-mode formation controller of its
ref. [19] (Yan et al.), a cascade of an outer (position) and an inner (attitude) sliding-mode loop.
This module implements that structure; the law, per axis, is:

Outer loop (TS, period ``T_T``), for position ``p``, reference ``r`` and the consensus term
``u_c`` of eq. (8)::

    e = p - r,    s = (v - v_r) + lambda_p e
    u = m ( -lambda_p (v - v_r) - k_p sw(s / phi_p) ) + u_c            [N]

then thrust and reference angles from ``u`` by eq. (18)-(19) exactly as for the MPC.

Inner loop (RS, period ``T_R``), for each angle ``eta`` of ``(phi, theta, psi)`` with target
``eta_r`` and target rate ``eta_dot_r``, and the model's gyroscopic terms ``g(.)`` of eq. (1)::

    e = eta - eta_r,    s = (eta_dot - eta_dot_r) + lambda_a e
    U = ( -g(rates, Omega_r) - lambda_a (eta_dot - eta_dot_r) - k_a sw(s / phi_a) ) / a

``sw`` is ``sign`` (the classical law, which chatters at a finite sample rate) or, with a boundary
layer, the saturation ``sat(x) = clip(x, -1, 1)`` (the paper's remark after Figure 9, ref. [38]).
Inputs are clipped to the actuator bounds, as a real vehicle's would be.

Both loops implement :mod:`controller.contract`: :class:`SlidingModePosition` is the TS law (no
QP: its ticks report :data:`~controller.contract.NO_QP`; it keeps no past states, so a tick not
answered changes nothing), :class:`SlidingModeAttitudeBank` the inner loops of a world's
vehicles.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from controller.contract import NO_QP, TickDiagnostics
from controller.dense_qp import UNCONSTRAINED
from controller.params import QuadrotorParams
from controller.thrust import AttitudeTargetShaper
from interfaces.types import (
    ANGLE_RATES,
    ANGLES,
    POSITION,
    VELOCITY,
    AttitudeTarget,
    ReferenceSample,
)

__all__ = [
    "SlidingModeAttitude",
    "SlidingModeAttitudeBank",
    "SlidingModeGains",
    "SlidingModePosition",
]


@dataclass(frozen=True)
class SlidingModeGains:
    """Gains of both loops.

    Attributes
    ----------
    lambda_position, k_position, boundary_position : float
        Outer loop: surface slope [1/s], switching gain [m/s^2], boundary layer [m/s].
    lambda_attitude, k_attitude, boundary_attitude : float
        Inner loop: surface slope [1/s], switching gain [rad/s^2], boundary layer [rad/s].
    boundary_layer : bool
        ``True`` uses ``sat(s / phi)``; ``False`` the classical ``sign(s)``.
    """

    lambda_position: float = 0.8
    k_position: float = 1.5
    boundary_position: float = 0.5
    lambda_attitude: float = 6.0
    k_attitude: float = 20.0
    boundary_attitude: float = 0.5
    boundary_layer: bool = True

    def __post_init__(self) -> None:
        for name, value in vars(self).items():
            if name != "boundary_layer" and not value > 0.0:
                raise ValueError(f"sliding-mode gain {name} must be > 0, got {value}")

    def switch(self, s: np.ndarray, boundary: float) -> np.ndarray:
        """``sat(s / phi)`` or ``sign(s)``."""
        if self.boundary_layer:
            return np.clip(s / boundary, -1.0, 1.0)
        return np.sign(s)


class SlidingModePosition:
    """Outer (TS) sliding-mode loop: force, then thrust and attitude target by eq. (18)-(19).

    Parameters
    ----------
    params : QuadrotorParams
        Nominal parameters.
    gains : SlidingModeGains
        Loop gains.
    period_s : float
        ``T_T``, for the eq. (20) rates of the target.
    max_tilt_rad : float
        Tilt bound of the thrust vector.
    """

    def __init__(
        self, params: QuadrotorParams, gains: SlidingModeGains, period_s: float, max_tilt_rad: float
    ) -> None:
        self.params, self.gains, self.period_s = params, gains, period_s
        self._shaper = AttitudeTargetShaper(params, period_s, max_tilt_rad)

    def step(
        self,
        state: np.ndarray,
        reference: ReferenceSample,
        consensus_force_n: np.ndarray,
        yaw_rad: float = 0.0,
    ) -> tuple[AttitudeTarget, TickDiagnostics]:
        """One TS tick (:meth:`controller.contract.TranslationalLaw.step`): the target, and
        :data:`~controller.contract.NO_QP`."""
        g = self.gains
        e = state[POSITION] - reference.position_m
        e_dot = state[VELOCITY] - reference.velocity_m_s
        s = e_dot + g.lambda_position * e
        accel = -g.lambda_position * e_dot - g.k_position * g.switch(s, g.boundary_position)
        force = self.params.mass_kg * accel + consensus_force_n
        return self._shaper.shape(force, yaw_rad)[0], NO_QP

    def observe(self, state: np.ndarray, reference: ReferenceSample) -> None:
        """A tick not answered: nothing to remember (the law acts on the current error only,
        and the eq. (20) rates are of the targets sent)."""


class SlidingModeAttitude:
    """Inner (RS) sliding-mode loop tracking an attitude target.

    Parameters
    ----------
    params : QuadrotorParams
        Nominal parameters.
    gains : SlidingModeGains
        Loop gains.
    input_max : ndarray of shape (3,)
        Bounds on ``|U2|, |U3|, |U4|``.
    rotor_speed_residual : float
        Measured ``Omega_r`` [rad/s] for the gyroscopic terms.
    """

    def __init__(
        self,
        params: QuadrotorParams,
        gains: SlidingModeGains,
        input_max: np.ndarray,
        rotor_speed_residual: float = 0.0,
    ) -> None:
        self.params, self.gains = params, gains
        self.input_max = np.asarray(input_max, dtype=float)
        self.rotor_speed_residual = rotor_speed_residual
        p = params
        self._a = np.array([p.a1, p.a2, p.a3])

    def step(self, state: np.ndarray, target: AttitudeTarget) -> np.ndarray:
        """Torque inputs ``[U2, U3, U4]`` for the current state and target."""
        p, g = self.params, self.gains
        eta, rates = state[ANGLES], state[ANGLE_RATES]
        phi_d, theta_d, psi_d = rates
        om = self.rotor_speed_residual
        gyro = np.array(
            [
                p.b1 * theta_d * psi_d + p.b2 * om * theta_d,
                p.b3 * phi_d * psi_d - p.b4 * om * phi_d,
                p.b5 * phi_d * theta_d,
            ]
        )
        ref = np.array([target.roll_rad, target.pitch_rad, target.yaw_rad])
        ref_rate = np.array(
            [target.roll_rate_rad_s, target.pitch_rate_rad_s, target.yaw_rate_rad_s]
        )
        e, e_dot = eta - ref, rates - ref_rate
        s = e_dot + g.lambda_attitude * e
        accel = -gyro - g.lambda_attitude * e_dot - g.k_attitude * g.switch(s, g.boundary_attitude)
        return np.clip(accel / self._a, -self.input_max, self.input_max)


class SlidingModeAttitudeBank:
    """The inner loops of ``n`` vehicles, one :class:`SlidingModeAttitude` each, stepped as the
    world's :class:`~controller.contract.AttitudeLoops` (no QP: every step ``UNCONSTRAINED``, no
    slack).

    Parameters
    ----------
    params, gains, input_max, rotor_speed_residual
        As for :class:`SlidingModeAttitude`.
    n : int
        Number of vehicles.
    """

    #: No constrained states: the inputs are clipped, the states not bounded.
    soft_state_names: tuple[str, ...] = ()

    def __init__(
        self,
        params: QuadrotorParams,
        gains: SlidingModeGains,
        input_max: np.ndarray,
        n: int,
        rotor_speed_residual: float = 0.0,
    ) -> None:
        self.loops = [SlidingModeAttitude(params, gains, input_max, rotor_speed_residual)
                      for _ in range(n)]
        self._status = np.full(n, UNCONSTRAINED, dtype=np.intp)
        self._slack = np.zeros((n, 0))
        self._status.flags.writeable = self._slack.flags.writeable = False

    def step(
        self, states: np.ndarray, targets: Sequence[AttitudeTarget]
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """One inner-loop step of every vehicle (:meth:`controller.contract.AttitudeLoops.step`).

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
            ``UNCONSTRAINED`` for all (read-only).
        slack : ndarray of shape (n, 0)
            No constrained states (read-only).
        """
        steps = zip(self.loops, states, targets, strict=True)
        torques = np.array([loop.step(state, target) for loop, state, target in steps])
        return torques, self._status, self._slack

    def reset(self, index: int, state: np.ndarray) -> None:
        """Vehicle ``index``'s motors start again: nothing to forget (the law keeps no state)."""
