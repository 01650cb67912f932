"""Linear discrete-time models of the two subsystems (paper eq. 3-6) and their
incremental augmentation with an embedded integrator (eq. 9-10).

State orders follow the paper: the translational subsystem (TS) has
``X_T = [x, vx, y, vy, z, vz]`` with inputs ``U_T = [u_x, u_y, u_z]`` (forces in N, ``u_z`` the
part above ``m g``), outputs ``[x, y, z]``; the rotational subsystem (RS) has
``X_R = [phi, phi_dot, theta, theta_dot, psi, psi_dot]`` with inputs the three torque-producing
inputs ``[U2, U3, U4]`` and outputs the three angles (DESIGN.md section 3: ``Omega_r`` is a measured
parameter, not a decision variable, and the printed 4-row ``C_R`` would leave an uncontrollable
integrator).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Literal

import numpy as np

from controller.params import QuadrotorParams

__all__ = [
    "RS_STATE_NAMES",
    "TS_STATE_NAMES",
    "AugmentedModel",
    "Discretization",
    "LinearModel",
    "augment",
    "rotational_model",
    "translational_model",
]

Discretization = Literal["euler", "zoh"]


#: State names of the TS and RS models (eq. 3 and 5).
TS_STATE_NAMES = ("x", "vx", "y", "vy", "z", "vz")
RS_STATE_NAMES = ("phi", "phi_dot", "theta", "theta_dot", "psi", "psi_dot")


@dataclass(frozen=True)
class LinearModel:
    """``x(k+1) = A x(k) + B u(k)``, ``y(k) = C x(k)`` sampled with ``period_s``; its states
    are called ``state_names``."""

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    period_s: float
    state_names: tuple[str, ...] = ()

    @property
    def n_states(self) -> int:
        """Number of states."""
        return self.A.shape[0]

    @property
    def n_inputs(self) -> int:
        """Number of inputs."""
        return self.B.shape[1]

    @property
    def n_outputs(self) -> int:
        """Number of outputs."""
        return self.C.shape[0]


@dataclass(frozen=True)
class AugmentedModel:
    """The incremental model of eq. (10).

    ``X_hat(k) = [x(k) - x(k-1); y(k)]``, ``A_hat = [[A, 0], [C A, I]]``,
    ``B_hat = [B; C B]``, ``C_hat = [0, I]``; its input is ``Delta u(k) = u(k) - u(k-1)``.
    """

    A_hat: np.ndarray
    B_hat: np.ndarray
    C_hat: np.ndarray
    plant: LinearModel

    @property
    def n_states(self) -> int:
        """Dimension of ``X_hat`` (plant states plus outputs)."""
        return self.A_hat.shape[0]

    @property
    def n_inputs(self) -> int:
        """Number of inputs (``Delta u``)."""
        return self.B_hat.shape[1]

    def state(self, x: np.ndarray, x_prev: np.ndarray) -> np.ndarray:
        """Build ``X_hat(k) = [x(k) - x(k-1); C x(k)]`` from two plant states."""
        return np.concatenate((x - x_prev, self.plant.C @ x))


def _double_integrators(period_s: float, gains: np.ndarray, method: Discretization) -> LinearModel:
    """Three decoupled double integrators ``q_ddot = gain * u`` in interleaved order."""
    if not period_s > 0.0:
        raise ValueError(f"sampling period must be > 0 s, got {period_s}")
    if method not in ("euler", "zoh"):
        raise ValueError(f"discretization must be 'euler' or 'zoh', got {method!r}")
    A = np.eye(6)
    B = np.zeros((6, 3))
    C = np.zeros((3, 6))
    for axis in range(3):
        p, v = 2 * axis, 2 * axis + 1
        A[p, v] = period_s
        B[v, axis] = period_s * gains[axis]
        if method == "zoh":
            B[p, axis] = 0.5 * period_s**2 * gains[axis]
        C[axis, p] = 1.0
    return LinearModel(A, B, C, period_s)


def translational_model(
    params: QuadrotorParams, period_s: float, method: Discretization = "euler"
) -> LinearModel:
    """TS model of eq. (5)-(6): ``A_T``, ``B_T = T/m`` on the velocity rows, ``C_T``.

    Parameters
    ----------
    params : QuadrotorParams
        Nominal parameters (only the mass is used).
    period_s : float
        Sampling period ``T_T``.
    method : {"euler", "zoh"}
        ``"euler"`` is the paper's printed matrix; ``"zoh"`` adds the exact ``T^2/(2m)`` position
        rows.
    """
    gains = np.full(3, 1.0 / params.mass_kg)
    return replace(_double_integrators(period_s, gains, method), state_names=TS_STATE_NAMES)


def rotational_model(
    params: QuadrotorParams,
    period_s: float,
    rates_rad_s: np.ndarray | None = None,
    method: Discretization = "euler",
) -> LinearModel:
    """RS model of eq. (3)-(4) with the torque inputs ``[U2, U3, U4]``.

    Parameters
    ----------
    params : QuadrotorParams
        Nominal parameters.
    period_s : float
        Sampling period ``T_R``.
    rates_rad_s : ndarray of shape (3,), optional
        ``[phi_dot, theta_dot, psi_dot]`` at which the Jacobian terms ``b_k T_R (.)`` of ``A_R``
        are evaluated; ``None`` means hover, where they vanish (DESIGN.md section 3).
    method : {"euler", "zoh"}
        As for :func:`translational_model`.
    """
    gains = np.array([params.a1, params.a2, params.a3])
    model = replace(_double_integrators(period_s, gains, method), state_names=RS_STATE_NAMES)
    if rates_rad_s is None:
        return model
    phi_dot, theta_dot, psi_dot = (float(v) for v in rates_rad_s)
    A = model.A.copy()
    T = period_s
    A[1, 3] = params.b1 * T * psi_dot
    A[1, 5] = params.b1 * T * theta_dot
    A[3, 1] = params.b3 * T * psi_dot
    A[3, 5] = params.b3 * T * phi_dot
    A[5, 1] = params.b5 * T * theta_dot
    A[5, 3] = params.b5 * T * phi_dot
    return LinearModel(A, model.B, model.C, period_s, RS_STATE_NAMES)


def augment(model: LinearModel) -> AugmentedModel:
    """The augmented incremental model of eq. (10) with the embedded integrator."""
    n, m, p = model.n_states, model.n_inputs, model.n_outputs
    A_hat = np.zeros((n + p, n + p))
    A_hat[:n, :n] = model.A
    A_hat[n:, :n] = model.C @ model.A
    A_hat[n:, n:] = np.eye(p)
    B_hat = np.vstack((model.B, model.C @ model.B))
    C_hat = np.hstack((np.zeros((p, n)), np.eye(p)))
    assert B_hat.shape == (n + p, m)
    return AugmentedModel(A_hat, B_hat, C_hat, model)
