"""The TS controller's model of the loop inside it: how the commanded force becomes a force.

The paper's TS model (eq. 5-6) applies the commanded force ``u`` at once.  On a vehicle the
horizontal force is a tilt, and the tilt comes from an attitude loop — our RS IMPC in ``sil run``,
ArduCopter's attitude controller in ``sil fly`` — with a delay and a lag.  A TS that predicts its
velocity as if the force were instantaneous pushes too long and overshoots its speed bound.

:class:`InnerLoop` models the attitude loop as seen from the TS, per horizontal axis: a pure
delay of ``d = round(delay_s / T)`` TS periods, then a first-order lag of time constant
``time_constant_s``::

    f(k+1) = a f(k) + (1 - a) u(k - d),   a = exp(-T / time_constant_s)
    v(k+1) = v(k) + T f(k) / m,           x(k+1) = x(k) + T v(k)

The vertical force (thrust) is applied at once, as in the paper.  The TS model's state becomes
``[x, vx, y, vy, z, vz, f_x, f_y, u_x(k-1), u_y(k-1), ..., u_x(k-d), u_y(k-d)]``: the first six are
the paper's; the realised force ``f`` is measured (the thrust along the vehicle's measured
attitude), the delayed commands are the controller's own past commands.  The model is an option
of a tuning (``ts_inner_loop``), identified from a flight by :func:`identify`: our attitude loop
from a SIL log, an autopilot's from a step it flies after take-off.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from controller.models import TS_STATE_NAMES, LinearModel

__all__ = ["InnerLoop", "identify", "realised_horizontal_force"]


@dataclass(frozen=True)
class InnerLoop:
    """A delay and a first-order lag between the commanded and the realised horizontal force.

    Attributes
    ----------
    time_constant_s : float
        Lag time constant (> 0) [s].
    delay_s : float
        Pure delay [s], rounded to whole TS periods.
    """

    time_constant_s: float
    delay_s: float = 0.0

    def __post_init__(self) -> None:
        if not (math.isfinite(self.time_constant_s) and self.time_constant_s > 0.0):
            raise ValueError(f"inner-loop time constant must be > 0 s, got {self.time_constant_s}")
        if not (math.isfinite(self.delay_s) and self.delay_s >= 0.0):
            raise ValueError(f"inner-loop delay must be >= 0 s, got {self.delay_s}")

    def delay_ticks(self, period_s: float) -> int:
        """``d``: the delay in whole TS periods."""
        return round(self.delay_s / period_s)

    def pole(self, period_s: float) -> float:
        """``a = exp(-T / time_constant_s)``."""
        return math.exp(-period_s / self.time_constant_s)

    def translational_model(self, mass_kg: float, period_s: float) -> LinearModel:
        """The TS model of eq. (5)-(6) with this loop on the horizontal axes (module docstring)."""
        T, d, a = period_s, self.delay_ticks(period_s), self.pole(period_s)
        n = 6 + 2 + 2 * d
        A, B, C = np.eye(n), np.zeros((n, 3)), np.zeros((3, n))
        for axis in range(3):
            p, v = 2 * axis, 2 * axis + 1
            A[p, v] = T
            C[axis, p] = 1.0
        B[5, 2] = T / mass_kg  # thrust: at once
        for axis in range(2):  # x, y: through the delay line and the lag
            f = 6 + axis
            A[2 * axis + 1, f] = T / mass_kg
            A[f, f] = a
            if d == 0:
                B[f, axis] = 1.0 - a
            else:
                first, last = 8 + axis, 8 + 2 * (d - 1) + axis
                A[first, first] = 0.0
                B[first, axis] = 1.0
                for j in range(1, d):  # u(k-j-1) <- u(k-j)
                    A[8 + 2 * j + axis, :] = 0.0
                    A[8 + 2 * j + axis, 8 + 2 * (j - 1) + axis] = 1.0
                A[f, last] = 1.0 - a
        names = (*TS_STATE_NAMES, "fx", "fy",
                 *(f"u{c}(k-{j})" for j in range(1, d + 1) for c in "xy"))
        return LinearModel(A, B, C, period_s, names)

    def extended_state(self, ts_state: np.ndarray, realised_force_xy: np.ndarray,
                       past_commands_xy: np.ndarray) -> np.ndarray:
        """``[X_T; f_x, f_y; u(k-1) ... u(k-d)]``: the paper's six states, the measured force and
        the commands still in the delay line (``past_commands_xy`` of shape ``(d, 2)``, newest
        first)."""
        return np.concatenate((ts_state, realised_force_xy, np.ravel(past_commands_xy)))


def realised_horizontal_force(thrust_n: float, roll_rad: float, pitch_rad: float,
                              yaw_rad: float) -> np.ndarray:
    """``[f_x, f_y]`` [N] of ``thrust_n`` along the body z axis of a ZYX attitude (ENU world,
    FLU body; eq. 2 with DESIGN.md's signs)."""
    cphi, sphi = math.cos(roll_rad), math.sin(roll_rad)
    sth = math.sin(pitch_rad)
    cpsi, spsi = math.cos(yaw_rad), math.sin(yaw_rad)
    return thrust_n * np.array([cphi * sth * cpsi + sphi * spsi, cphi * sth * spsi - sphi * cpsi])


def identify(commanded: np.ndarray, realised: np.ndarray, period_s: float,
             max_delay_ticks: int = 4) -> tuple[InnerLoop, float]:
    """Fit :class:`InnerLoop` to a flight: ``realised(k+1) = a realised(k) + (1 - a)
    commanded(k - d)``, least squares in ``a`` for each delay ``d``, the best ``d`` kept.

    Parameters
    ----------
    commanded, realised : ndarray of shape (K,) or (K, channels)
        The commanded and the flown quantity per TS tick (a force, or a tilt angle), the same
        channels side by side (x and y fitted together).
    period_s : float
        ``T``.
    max_delay_ticks : int
        Largest delay tried.

    Returns
    -------
    loop : InnerLoop
    rms : float
        RMS one-step prediction error of the fit (the unit of the data).

    Raises
    ------
    ValueError
        Too little excitation to fit (a flat signal), or a fit outside ``0 < a < 1``.
    """
    u = np.asarray(commanded, dtype=float).reshape(len(commanded), -1)
    y = np.asarray(realised, dtype=float).reshape(len(realised), -1)
    best: tuple[float, int, float] | None = None
    for d in range(max_delay_ticks + 1):
        k = np.arange(d, len(y) - 1)
        if k.size < 10:
            break
        # y(k+1) - u(k-d) = a (y(k) - u(k-d))
        lhs = (y[k + 1] - u[k - d]).ravel()
        rhs = (y[k] - u[k - d]).ravel()
        energy = float(rhs @ rhs)
        if energy <= 1e-12:
            continue
        a = float(rhs @ lhs) / energy
        rms = float(np.sqrt(np.mean((lhs - a * rhs) ** 2)))
        if 0.0 < a < 1.0 and (best is None or rms < best[2]):
            best = (a, d, rms)
    if best is None:
        raise ValueError("cannot identify the inner loop: too little excitation, or no "
                         "first-order fit with 0 < a < 1")
    a, d, rms = best
    return InnerLoop(-period_s / math.log(a), d * period_s), rms
