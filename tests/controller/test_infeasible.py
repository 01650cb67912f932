"""An infeasible MPC QP is flagged (solved=False, status "infeasible...") and never NaN."""

from __future__ import annotations

import numpy as np
import pytest

from controller.models import augment, translational_model
from controller.mpc import IncrementalMpc, MpcLimits
from controller.params import QuadrotorParams
from controller.tunings import get_tuning

PARAMS = QuadrotorParams()
V_MAX = 0.5
U_MAX = 1.0
STEP_MAX = 0.05


def tight_limits(bound_inputs: bool = True) -> MpcLimits:
    state_max = np.array([np.inf, V_MAX] * 3)
    u = np.full(3, U_MAX if bound_inputs else np.inf)
    step = np.full(3, STEP_MAX if bound_inputs else np.inf)
    return MpcLimits(-u, u, step, -state_max, state_max)


def mpc_for(solver: str, kind: str = "impc", bound_inputs: bool = True) -> IncrementalMpc:
    tuning = get_tuning("default").translational(kind)  # type: ignore[arg-type]
    model = augment(translational_model(PARAMS, tuning.period_s, tuning.discretization))
    return IncrementalMpc(model, tuning, tight_limits(bound_inputs), solver)  # type: ignore[arg-type]


def violating_state() -> tuple[np.ndarray, np.ndarray]:
    """Already at twice the velocity bound and still accelerating on every axis."""
    x = np.array([0.0, 1.0, 0.0, -1.0, 0.0, 1.0])
    x_prev = np.array([-0.05, 0.99, 0.05, -0.99, -0.05, 0.99])
    return x, x_prev


@pytest.mark.parametrize("kind", ["impc", "rmpc"])
@pytest.mark.parametrize("solver", ["osqp", "hildreth"])
def test_infeasible_qp_is_flagged_with_a_bounded_move(solver: str, kind: str) -> None:
    mpc = mpc_for(solver, kind)
    x, x_prev = violating_state()
    error = mpc.model.state(x, x_prev)  # reference: hover at the origin
    u_base = np.array([0.5, -0.5, 0.9])
    # The QP really is infeasible: |v| = 1 cannot fall to 0.5 in one step with |du| <= 0.05.
    theta = mpc.theta(u_base, x, x_prev)
    assert theta.size == mpc.Gamma.shape[0] > 0
    solution = mpc.solve(error, u_base, x, x_prev)
    assert solution.solved is False
    assert solution.status.startswith("infeasible"), solution.status
    assert solution.du.shape == (3,)
    assert np.all(np.isfinite(solution.du))
    assert np.isfinite(solution.cost)
    tol = 1e-9
    assert np.all(np.abs(solution.du) <= STEP_MAX + tol)
    assert np.all(u_base + solution.du <= U_MAX + tol)
    assert np.all(u_base + solution.du >= -U_MAX - tol)
    # It brakes: the move opposes the velocity on x, y and z.
    assert np.all(np.sign(solution.du) == -np.sign(x[1::2]))


@pytest.mark.parametrize("solver", ["osqp", "hildreth"])
def test_infeasible_without_input_bounds_falls_back_to_the_unconstrained_move(solver: str) -> None:
    mpc = mpc_for(solver, bound_inputs=False)
    x, x_prev = violating_state()
    x = x * 40.0  # 40 m/s against a 0.5 m/s bound
    x_prev = x_prev * 40.0
    error = mpc.model.state(x, x_prev)
    assert len(mpc.input_rows) == 0  # nothing to relax to: only state rows exist
    solution = mpc.solve(error, np.zeros(3), x, x_prev)
    assert solution.solved is False
    assert solution.status.startswith("infeasible"), solution.status
    assert solution.status.endswith("saturated"), solution.status
    assert np.all(np.isfinite(solution.du))
    # With no input bound to saturate against, the move is the unconstrained one.
    np.testing.assert_allclose(solution.du, -mpc.K_receding @ error, rtol=1e-12)


@pytest.mark.parametrize("solver", ["osqp", "hildreth"])
def test_the_same_mpc_solves_a_feasible_tick(solver: str) -> None:
    """Contrast: inside the bounds, with the constraints binding, the QP is solved."""
    mpc = mpc_for(solver)
    x = np.array([0.0, 0.3, 0.0, -0.3, 0.0, 0.3])
    x_prev = np.array([-0.015, 0.3, 0.015, -0.3, -0.015, 0.3])
    error = mpc.model.state(x, x_prev) - mpc.model.state(np.full(6, 0.0), np.full(6, 0.0))
    error[6:] -= np.array([-5.0, 5.0, -5.0])  # far behind a reference: wants to accelerate
    u_base = np.zeros(3)
    solution = mpc.solve(error, u_base, x, x_prev)
    assert solution.solved, solution.status
    assert solution.status != "unconstrained"  # a constraint binds
    assert np.all(np.abs(solution.du) <= STEP_MAX + 1e-9)
