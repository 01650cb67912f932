"""IMPC closed-loop poles (Theorem 1, eq. 30-34) for the TS and RS models and both tunings."""

from __future__ import annotations

import numpy as np
import pytest

from controller.models import augment, rotational_model, translational_model
from controller.mpc import IncrementalMpc, MpcLimits
from controller.mpc_tuning import MpcTuning
from controller.params import QuadrotorParams
from controller.tunings import get_tuning

PARAMS = QuadrotorParams()


def subsystem(name: str, tuning: str, kind: str = "impc") -> tuple[IncrementalMpc, MpcTuning]:
    """The unconstrained MPC of one subsystem ("TS" or "RS") under a named tuning."""
    tun = get_tuning(tuning)
    if name == "TS":
        mpc_tuning = tun.translational(kind)  # type: ignore[arg-type]
        plant = translational_model(PARAMS, mpc_tuning.period_s, mpc_tuning.discretization)
    else:
        mpc_tuning = tun.rotational(kind)  # type: ignore[arg-type]
        plant = rotational_model(PARAMS, mpc_tuning.period_s, None, mpc_tuning.discretization)
    model = augment(plant)
    limits = MpcLimits.unbounded(plant.n_states, plant.n_inputs)
    return IncrementalMpc(model, mpc_tuning, limits), mpc_tuning


def spectral_radius(M: np.ndarray) -> float:
    return float(np.max(np.abs(np.linalg.eigvals(M))))


CASES = [(s, t) for t in ("paper", "default") for s in ("TS", "RS")]


@pytest.mark.parametrize(("name", "tuning"), CASES)
def test_dlqr_of_eq34_places_poles_inside_beta(name: str, tuning: str) -> None:
    mpc, tun = subsystem(name, tuning)
    model = mpc.model
    assert 0.0 < tun.beta < 1.0
    # Open loop: every pole of the augmented (integrating) model is on the unit circle.
    assert spectral_radius(model.A_hat) == pytest.approx(1.0, abs=1e-6)
    closed = model.A_hat - model.B_hat @ mpc.K_sigma
    rho = spectral_radius(closed)
    assert rho < tun.beta, f"{name}/{tuning}: rho(A_hat - B_hat K_sigma) = {rho} >= {tun.beta}"


@pytest.mark.parametrize(("name", "tuning"), CASES)
def test_receding_horizon_impc_is_stable_and_inside_beta(name: str, tuning: str) -> None:
    mpc, tun = subsystem(name, tuning)
    rho = spectral_radius(mpc.closed_loop_matrix())
    assert rho < 1.0
    # Measured (Nc = 1 receding horizon, both tunings): 0.797 / 0.715 (paper TS / RS) and
    # 0.904 / 0.795 (default TS / RS) against beta = 0.92 / 0.92 and 0.97 / 0.92.
    assert rho < tun.beta, f"{name}/{tuning}: receding-horizon radius {rho} >= beta {tun.beta}"


@pytest.mark.parametrize(("name", "tuning"), CASES)
def test_receding_horizon_rmpc_is_stable(name: str, tuning: str) -> None:
    mpc, _ = subsystem(name, tuning, kind="rmpc")
    assert spectral_radius(mpc.closed_loop_matrix()) < 1.0


def test_closed_loop_matrix_is_the_unconstrained_receding_horizon_law() -> None:
    """One unconstrained step of the MPC equals one step of A_hat - B_hat K_receding."""
    mpc, _ = subsystem("TS", "default")
    rng = np.random.default_rng(7)
    for _ in range(5):
        X = rng.normal(size=mpc.model.n_states)
        n = mpc.model.plant.n_states
        sol = mpc.solve(X, np.zeros(3), np.zeros(n), np.zeros(n))
        assert sol.status == "unconstrained"
        np.testing.assert_allclose(sol.du, -mpc.K_receding @ X, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(
            mpc.model.A_hat @ X + mpc.model.B_hat @ sol.du,
            mpc.closed_loop_matrix() @ X,
            rtol=1e-12,
            atol=1e-12,
        )
