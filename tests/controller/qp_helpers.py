"""Independent checks of QP solutions used by the QP tests."""

from __future__ import annotations

import numpy as np
import scipy.optimize


def kkt_violation(
    H: np.ndarray, q: np.ndarray, Gamma: np.ndarray, theta: np.ndarray, z: np.ndarray
) -> float:
    """Largest violation of the KKT conditions of ``min 1/2 z'Hz + q'z, Gamma z <= theta`` at z.

    Primal feasibility, and stationarity ``H z + q + A' lam = 0`` with ``lam >= 0`` on the rows
    active at ``z`` (multipliers by non-negative least squares), both relative to the data scale.
    """
    scale = 1.0 + float(np.max(np.abs(theta)))
    infeasibility = max(float(np.max(Gamma @ z - theta)), 0.0) / scale
    active = np.flatnonzero(theta - Gamma @ z <= 1e-7 * (1.0 + np.abs(theta)))
    gradient = H @ z + q
    if active.size:
        _, residual = scipy.optimize.nnls(Gamma[active].T, -gradient)
    else:
        residual = float(np.linalg.norm(gradient))
    stationarity = residual / (1.0 + float(np.linalg.norm(q)))
    return max(infeasibility, stationarity)


def random_feasible_qp(
    rng: np.random.Generator, n: int, m: int, condition: float = 100.0
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``(H, q, Gamma, theta, z0)``: H PD with the given condition, z0 strictly feasible."""
    basis, _ = np.linalg.qr(rng.normal(size=(n, n)))
    eigenvalues = np.exp(rng.uniform(0.0, np.log(condition), n))
    eigenvalues[0], eigenvalues[-1] = 1.0, condition  # exactly this condition number
    H = basis @ np.diag(eigenvalues) @ basis.T
    H = 0.5 * (H + H.T)
    Gamma = rng.normal(size=(m, n))
    z0 = rng.normal(size=n)
    theta = Gamma @ z0 + rng.uniform(0.1, 1.0, m)  # slack >= 0.1 at z0
    q = 10.0 * rng.normal(size=n)  # pulls the optimum out of the feasible set: constraints bind
    return H, q, Gamma, theta, z0
