"""The QP data of RMPC and IMPC against an independent brute-force construction.

The cost is rebuilt here from its definition by simulating the augmented model step by step
(explicit loops, no stacked matrices), and its Hessian and linear term are read off by
polarisation of the quadratic form.
"""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg

from controller.dlqr import dlqr
from controller.models import AugmentedModel, augment, rotational_model, translational_model
from controller.mpc import IncrementalMpc, MpcLimits
from controller.mpc_tuning import MpcTuning
from controller.params import QuadrotorParams
from controller.tunings import get_tuning

PARAMS = QuadrotorParams()


def model_of(name: str, tuning: MpcTuning) -> AugmentedModel:
    if name == "TS":
        return augment(translational_model(PARAMS, tuning.period_s, tuning.discretization))
    return augment(rotational_model(PARAMS, tuning.period_s, None, tuning.discretization))


def weights(model: AugmentedModel, tuning: MpcTuning) -> tuple[np.ndarray, np.ndarray]:
    """Stage weights (Q, R) from the tuning, computed independently of the library."""
    n, p = model.plant.n_states, model.plant.n_outputs
    m = model.n_inputs
    Q_bar = np.zeros((n + p, n + p))
    Q_bar[n:, n:] = tuning.output_weight * np.eye(p)  # C_hat' (q I) C_hat, C_hat = [0 I]
    R_bar = tuning.input_weight * np.eye(m)
    if tuning.kind == "rmpc":
        return Q_bar, R_bar
    beta = tuning.beta
    S_inf = scipy.linalg.solve_discrete_are(model.A_hat / beta, model.B_hat / beta, Q_bar, R_bar)
    sigma2 = (tuning.beta / tuning.tau) ** 2
    return sigma2 * Q_bar + (1.0 - sigma2) * S_inf, sigma2 * R_bar


def brute_force_cost(
    model: AugmentedModel, tuning: MpcTuning, X0: np.ndarray, dU: np.ndarray
) -> float:
    """J = sum_m w_m X_m' Q X_m + sum_j v_j dU_j' R dU_j by step-by-step simulation."""
    Q, R = weights(model, tuning)
    Np, Nc, m = tuning.prediction_horizon, tuning.control_horizon, model.n_inputs
    tau = tuning.tau if tuning.kind == "impc" else 1.0
    X = X0.copy()
    cost = 0.0
    for j in range(Nc):
        move = dU[j * m : (j + 1) * m]
        cost += tau ** (-2 * j) * float(move @ R @ move)
    for step in range(1, Np + 1):
        move = dU[(step - 1) * m : step * m] if step - 1 < Nc else np.zeros(m)
        X = model.A_hat @ X + model.B_hat @ move
        cost += tau ** (-2 * step) * float(X @ Q @ X)
    return cost


def brute_force_qp(model: AugmentedModel, tuning: MpcTuning) -> tuple[np.ndarray, np.ndarray]:
    """H and G (with q = G X0) of J(dU) = 1/2 dU' H dU + (G X0)' dU + c(X0), by polarisation."""
    nz = tuning.control_horizon * model.n_inputs
    nx = model.n_states
    zero_x, zero_u = np.zeros(nx), np.zeros(nz)
    eye_u, eye_x = np.eye(nz), np.eye(nx)

    def J(x: np.ndarray, u: np.ndarray) -> float:
        return brute_force_cost(model, tuning, x, u)

    H = np.zeros((nz, nz))
    for a in range(nz):
        for b in range(nz):
            # J(0, u) = 1/2 u' H u, so J(e_a + e_b) - J(e_a) - J(e_b) = H_ab.
            H[a, b] = J(zero_x, eye_u[a] + eye_u[b]) - J(zero_x, eye_u[a]) - J(zero_x, eye_u[b])
    G = np.zeros((nz, nx))
    for a in range(nz):
        for c in range(nx):
            G[a, c] = J(eye_x[c], eye_u[a]) - J(eye_x[c], zero_u) - J(zero_x, eye_u[a])
    return H, G


def tunings_under_test() -> list[tuple[str, str, MpcTuning]]:
    out: list[tuple[str, str, MpcTuning]] = []
    for tuning_name in ("paper", "default"):
        tuning = get_tuning(tuning_name)
        for kind in ("rmpc", "impc"):
            out.append(("TS", f"{tuning_name}-{kind}", tuning.translational(kind)))
            out.append(("RS", f"{tuning_name}-{kind}", tuning.rotational(kind)))
    # Nc > 1, so that the cross terms and the tau^-2j input weights are exercised.
    for kind, tau, beta in (("rmpc", 1.0, 1.0), ("impc", 1.3, 0.9)):
        custom = MpcTuning(kind, 0.05, 8, 3, 5.0, 0.5, tau, beta)  # type: ignore[arg-type]
        out.append(("TS", f"Np8-Nc3-{kind}", custom))
        out.append(("RS", f"Np8-Nc3-{kind}", custom))
    return out


CASES = tunings_under_test()
IDS = [f"{name}-{label}" for name, label, _ in CASES]


@pytest.mark.parametrize(("name", "label", "tuning"), CASES, ids=IDS)
def test_hessian_and_gain_match_brute_force(name: str, label: str, tuning: MpcTuning) -> None:
    model = model_of(name, tuning)
    n = model.plant.n_states
    mpc = IncrementalMpc(model, tuning, MpcLimits.unbounded(n, model.n_inputs))
    H_bf, G_bf = brute_force_qp(model, tuning)
    scale = np.abs(H_bf).max()
    np.testing.assert_allclose(mpc.H, H_bf, rtol=0, atol=1e-9 * scale)
    assert np.allclose(mpc.H, mpc.H.T)
    assert np.linalg.eigvalsh(mpc.H).min() > 0.0
    # The receding-horizon gain: first move of -H^-1 G.
    K_bf = np.linalg.solve(H_bf, G_bf)[: model.n_inputs]
    np.testing.assert_allclose(mpc.K_receding, K_bf, rtol=0, atol=1e-7 * np.abs(K_bf).max())
    # And what solve() returns on random error states, against a direct minimisation.
    rng = np.random.default_rng(3)
    for _ in range(3):
        X0 = rng.normal(size=model.n_states)
        sol = mpc.solve(X0, np.zeros(model.n_inputs), np.zeros(n), np.zeros(n))
        optimum = -np.linalg.solve(H_bf, G_bf @ X0)
        np.testing.assert_allclose(
            sol.du, optimum[: model.n_inputs], atol=1e-7 * (1.0 + np.abs(optimum).max())
        )
        # The optimum beats random perturbations of itself on the brute-force cost.
        best = brute_force_cost(model, tuning, X0, optimum)
        for _ in range(3):
            other = optimum + 1e-2 * rng.normal(size=optimum.size)
            assert brute_force_cost(model, tuning, X0, other) > best


IMPC_CASES = [(name, tuning_name) for tuning_name in ("paper", "default") for name in ("TS", "RS")]


@pytest.mark.parametrize(("name", "tuning_name"), IMPC_CASES)
def test_s_inf_and_k_sigma_match_scipy(name: str, tuning_name: str) -> None:
    tun = get_tuning(tuning_name)
    tuning = tun.translational("impc") if name == "TS" else tun.rotational("impc")
    model = model_of(name, tuning)
    mpc = IncrementalMpc(model, tuning, MpcLimits.unbounded(6, 3))
    beta = tuning.beta
    A, B = model.A_hat / beta, model.B_hat / beta
    Q_bar = np.zeros((9, 9))
    Q_bar[6:, 6:] = tuning.output_weight * np.eye(3)
    R_bar = tuning.input_weight * np.eye(3)
    np.testing.assert_allclose(mpc.Q_bar, Q_bar, atol=0)
    np.testing.assert_allclose(mpc.R_bar, R_bar, atol=0)
    S = scipy.linalg.solve_discrete_are(A, B, Q_bar, R_bar)
    np.testing.assert_allclose(mpc.S_inf, S, rtol=1e-9, atol=1e-9 * np.abs(S).max())
    # S solves the DARE of (A_hat/beta, B_hat/beta) ...
    residual = A.T @ S @ A - S - A.T @ S @ B @ np.linalg.solve(R_bar + B.T @ S @ B, B.T @ S @ A)
    np.testing.assert_allclose(residual + Q_bar, 0.0, atol=1e-8 * np.abs(S).max())
    # ... and K_sigma is its LQR gain.
    K = np.linalg.solve(R_bar + B.T @ S @ B, B.T @ S @ A)
    np.testing.assert_allclose(mpc.K_sigma, K, rtol=1e-9, atol=1e-9 * np.abs(K).max())
    # The stage weights of eq. 33 (Q_sigma, R_sigma).
    sigma2 = (beta / tuning.tau) ** 2
    np.testing.assert_allclose(mpc.Q_stage, sigma2 * Q_bar + (1 - sigma2) * S, rtol=1e-9, atol=1e-9)
    np.testing.assert_allclose(mpc.R_stage, sigma2 * R_bar, rtol=1e-12)


@pytest.mark.parametrize(("name", "tuning_name"), IMPC_CASES)
def test_rmpc_gain_approaches_dlqr_with_long_horizons(name: str, tuning_name: str) -> None:
    """Np = Nc -> infinity: the unconstrained receding-horizon RMPC gain tends to the DLQR gain."""
    tun = get_tuning(tuning_name)
    base = tun.translational("rmpc") if name == "TS" else tun.rotational("rmpc")
    model = model_of(name, base)
    Q_bar = model.C_hat.T @ (base.output_weight * np.eye(3)) @ model.C_hat
    R_bar = base.input_weight * np.eye(3)
    _, K_lqr = dlqr(model.A_hat, model.B_hat, Q_bar, R_bar)

    def gap(horizon: int) -> float:
        tuning = MpcTuning(
            "rmpc", base.period_s, horizon, horizon, base.output_weight, base.input_weight
        )
        mpc = IncrementalMpc(model, tuning, MpcLimits.unbounded(6, 3))
        return float(np.abs(mpc.K_receding - K_lqr).max() / np.abs(K_lqr).max())

    short, long = gap(5), gap(150)
    # Measured at Np = Nc = 150: <= 5e-8 (rounding grows with Np because A_hat^Np is a Jordan
    # block power; 400 would already cost 1e-4 on the RS).
    assert long < 1e-5
    assert short > 10 * long
