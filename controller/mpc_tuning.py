"""Tuning of one incremental MPC (the paper's section 5 parameters) and its checks."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

from controller.models import Discretization

__all__ = ["MpcKind", "MpcTuning"]

MpcKind = Literal["impc", "rmpc"]


@dataclass(frozen=True)
class MpcTuning:
    """Weights, horizons and the IMPC factors of one subsystem's MPC.

    Parameters
    ----------
    kind : {"impc", "rmpc"}
        ``"rmpc"`` is the regular MPC of eq. (14); ``"impc"`` adds the exponential weighting
        ``tau`` (eq. 22-27) and the stability factor ``beta`` of Theorem 1 (eq. 30-34).
    period_s : float
        Sampling period ``T`` [s].
    prediction_horizon : int
        ``Np``.
    control_horizon : int
        ``Nc`` (``1 <= Nc <= Np``).
    output_weight : float
        ``Q_hat = q I`` on the output error (``Q_bar = C_hat' Q_hat C_hat``).
    input_weight : float
        ``R_bar = r I`` on the input increments.
    tau : float
        Exponential weighting factor ``tau > 1`` (IMPC only).
    beta : float
        Stability factor ``0 < beta < 1``: IMPC's closed-loop poles lie inside ``|z| < beta``.
    discretization : {"euler", "zoh"}
        How the continuous model is sampled; the paper prints Euler matrices.
    constraint_horizon : int, optional
        Predicted-state constraints are imposed over the first ``Ncon`` steps only
        (``1 <= Ncon <= Np``); ``None`` imposes them over the whole prediction horizon.
    soft_linear_weight, soft_quadratic_weight : float
        ``rho`` and ``zeta`` of the soft state constraints (:mod:`controller.soft_constraints`):
        the exact L1 penalty per unit of violation and the small quadratic term.
    """

    kind: MpcKind
    period_s: float
    prediction_horizon: int
    control_horizon: int
    output_weight: float
    input_weight: float
    tau: float = 1.0
    beta: float = 1.0
    discretization: Discretization = "euler"
    constraint_horizon: int | None = None
    soft_linear_weight: float = 1e3
    soft_quadratic_weight: float = 100.0

    def __post_init__(self) -> None:
        if self.kind not in ("impc", "rmpc"):
            raise ValueError(f"MPC kind must be 'impc' or 'rmpc', got {self.kind!r}")
        if not (math.isfinite(self.period_s) and self.period_s > 0.0):
            raise ValueError(f"period_s must be a positive number of seconds, got {self.period_s}")
        if self.control_horizon < 1:
            raise ValueError(f"control horizon Nc must be >= 1, got {self.control_horizon}")
        if self.prediction_horizon < self.control_horizon:
            raise ValueError(
                f"prediction horizon Np = {self.prediction_horizon} is shorter than the control "
                f"horizon Nc = {self.control_horizon}: choose Np >= Nc"
            )
        if self.constraint_horizon is not None and not (
            1 <= self.constraint_horizon <= self.prediction_horizon
        ):
            raise ValueError(
                f"constraint_horizon must be between 1 and Np = {self.prediction_horizon}, "
                f"got {self.constraint_horizon}"
            )
        for name in ("output_weight", "input_weight"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(
                    f"{name} must be > 0 so that the weight matrix is positive definite, "
                    f"got {value}"
                )
        for name in ("soft_linear_weight", "soft_quadratic_weight"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"{name} must be a positive number, got {value}")
        if self.discretization not in ("euler", "zoh"):
            raise ValueError(
                f"discretization must be 'euler' or 'zoh', got {self.discretization!r}"
            )
        if self.kind == "impc":
            if not (math.isfinite(self.tau) and self.tau > 1.0):
                raise ValueError(
                    f"IMPC needs tau > 1 (exponential weighting), got tau = {self.tau}"
                )
            if not (0.0 < self.beta < 1.0):
                raise ValueError(
                    f"IMPC needs 0 < beta < 1 (stability factor), got beta = {self.beta}"
                )

    @property
    def state_constraint_steps(self) -> int:
        """Steps of the prediction over which state constraints are imposed."""
        if self.constraint_horizon is None:
            return self.prediction_horizon
        return self.constraint_horizon

    @property
    def sigma(self) -> float:
        """``sigma = beta / tau`` of Theorem 1."""
        return self.beta / self.tau
