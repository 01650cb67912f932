"""The paper's Table 1 and Figure 10 recomputed: condition numbers and closed-loop poles.

For each subsystem (TS, RS) and each MPC (RMPC, IMPC) of a tuning:

- the condition number of the QP Hessian ``H`` (eq. 17 / 21);
- the poles of the unconstrained receding-horizon closed loop ``A_hat - B_hat K_rh``;
- the poles of the DLQR loops the paper analyses: for RMPC the DLQR of ``(A_hat, B_hat)``; for
  IMPC eq. (29) (``K_tau``, DARE of ``A_hat/tau, B_hat/tau``) and eq. (34) (``K_sigma``, DARE of
  ``A_hat/beta, B_hat/beta``), and whether IMPC's poles lie inside ``beta``.

Nothing here is tuned to match the paper; :data:`PAPER_TABLE_1` holds its printed figures.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from controller.dlqr import dlqr
from controller.models import augment, rotational_model, translational_model
from controller.mpc import IncrementalMpc, MpcLimits
from controller.params import QuadrotorParams
from controller.tunings import Tuning

__all__ = ["PAPER_TABLE_1", "analyze"]

PAPER_TABLE_1: dict[str, dict[str, dict[str, float]]] = {
    "ts": {
        "rmpc": {"condition_number": 3.4629e3, "average_period_s": 0.0104},
        "impc": {"condition_number": 51.56, "average_period_s": 0.0052},
    },
    "rs": {
        "rmpc": {"condition_number": 407.92, "average_period_s": 0.0121},
        "impc": {"condition_number": 243.91, "average_period_s": 0.0086},
    },
}


def _radius(M: np.ndarray) -> tuple[float, list[complex]]:
    poles = np.linalg.eigvals(M)
    return float(np.max(np.abs(poles))), [complex(p) for p in poles]


def _subsystem(model: Any, tuning: Tuning, subsystem: str) -> dict[str, Any]:
    out: dict[str, Any] = {}
    aug = augment(model)
    for kind in ("rmpc", "impc"):
        mpc_tuning = tuning.translational(kind) if subsystem == "ts" else tuning.rotational(kind)
        mpc = IncrementalMpc(
            aug, mpc_tuning, MpcLimits.unbounded(model.n_states, model.n_inputs)
        )
        rho, poles = _radius(mpc.closed_loop_matrix())
        entry: dict[str, Any] = {
            "condition_number": mpc.condition_number,
            "spectral_radius": rho,
            "poles": poles,
            "hessian_size": mpc.H.shape[0],
        }
        if kind == "rmpc":
            _, K = dlqr(aug.A_hat, aug.B_hat, mpc.Q_bar, mpc.R_bar)
            entry["dlqr_spectral_radius"] = _radius(aug.A_hat - aug.B_hat @ K)[0]
        else:
            tau, beta = mpc_tuning.tau, mpc_tuning.beta
            _, K_tau = dlqr(aug.A_hat / tau, aug.B_hat / tau, mpc.Q_bar, mpc.R_bar)
            rho_29, _ = _radius(aug.A_hat - aug.B_hat @ K_tau)
            rho_34, poles_34 = _radius(aug.A_hat - aug.B_hat @ mpc.K_sigma)
            entry.update(
                tau=tau,
                beta=beta,
                dlqr_tau_spectral_radius=rho_29,
                dlqr_sigma_spectral_radius=rho_34,
                dlqr_sigma_poles=poles_34,
                receding_inside_beta=rho < beta,
                dlqr_sigma_inside_beta=rho_34 < beta,
            )
        out[kind] = entry
    return out


def analyze(tuning: Tuning, params: QuadrotorParams | None = None) -> dict[str, Any]:
    """Table 1 and Figure 10 quantities for a tuning.

    Returns
    -------
    dict
        ``{"tuning": name, "ts": {"rmpc": {...}, "impc": {...}}, "rs": {...}, "paper": ...}``;
        each entry has ``condition_number``, ``spectral_radius`` (receding horizon), ``poles``
        and the DLQR radii described in the module docstring.
    """
    params = params or QuadrotorParams()
    inner = tuning.ts_inner_loop
    ts = (translational_model(params, tuning.translational_period_s) if inner is None
          else inner.translational_model(params.mass_kg, tuning.translational_period_s))
    rs = rotational_model(params, tuning.attitude_period_s)
    return {
        "tuning": tuning.name,
        "ts_model": "eq. 6" if inner is None else (
            f"eq. 6 with the attitude loop: lag {inner.time_constant_s:g} s, "
            f"delay {inner.delay_s:g} s"),
        "ts": _subsystem(ts, tuning, "ts"),
        "rs": _subsystem(rs, tuning, "rs"),
        "paper": PAPER_TABLE_1,
    }
