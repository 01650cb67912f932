"""The discrete-time LQR of a subsystem: the stabilising DARE solution and its gain.

IMPC's terminal weight ``S_inf`` and gain ``K_sigma`` (eq. 33-34) are the LQR of
``(A_hat/beta, B_hat/beta, Q_bar, R_bar)``; the analysis (:mod:`controller.analysis`) also takes
the LQR of ``(A_hat, B_hat)`` and of ``(A_hat/tau, B_hat/tau)`` (eq. 29).
"""

from __future__ import annotations

import numpy as np
import scipy.linalg

__all__ = ["dlqr"]


def dlqr(
    A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Stabilising DARE solution and LQR gain, ``u = -K x``.

    Parameters
    ----------
    A : ndarray of shape (n, n)
        State matrix.
    B : ndarray of shape (n, m)
        Input matrix.
    Q : ndarray of shape (n, n)
        State weight (positive semi-definite).
    R : ndarray of shape (m, m)
        Input weight (positive definite).

    Returns
    -------
    S : ndarray of shape (n, n)
        The stabilising solution of ``S = A' S A - A' S B (R + B' S B)^-1 B' S A + Q``.
    K : ndarray of shape (m, n)
        The gain ``(R + B' S B)^-1 B' S A``; every eigenvalue of ``A - B K`` is inside the unit
        circle.

    Raises
    ------
    ValueError
        If the DARE has no stabilising solution.
    """
    try:
        S = scipy.linalg.solve_discrete_are(A, B, Q, R)
    except (np.linalg.LinAlgError, ValueError) as exc:
        raise ValueError(
            f"the DARE has no stabilising solution ({exc}); check that the outputs are "
            "weighted (output_weight > 0) and that beta is not so small that A_hat/beta "
            "cannot be stabilised"
        ) from None
    K = np.linalg.solve(R + B.T @ S @ B, B.T @ S @ A)
    if not np.all(np.isfinite(K)) or max(abs(np.linalg.eigvals(A - B @ K))) >= 1.0:
        raise ValueError(
            "the DARE has no stabilising solution for these weights; increase output_weight "
            "or move beta closer to 1"
        )
    return S, K
