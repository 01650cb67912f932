"""OSQP and Hildreth: the same optimum on random QPs, per MPC tick and along a closed loop."""

from __future__ import annotations

from collections.abc import Callable, Iterator
from typing import Any

import numpy as np
import pytest
import scipy.linalg

from controller.models import augment, translational_model
from controller.mpc import IncrementalMpc
from controller.mpc_tuning import MpcTuning
from controller.params import QuadrotorParams
from controller.qp import HildrethSolver, OsqpSolver
from controller.scenario import Scenario
from controller.translational import TranslationalLimits
from controller.tunings import Tuning
from interfaces.types import translational_state
from tests.controller.qp_helpers import kkt_violation, random_feasible_qp

N_PROBLEMS = 50


def random_problems() -> Iterator[tuple[int, int, int, tuple[np.ndarray, ...]]]:
    rng = np.random.default_rng(20240611)
    for index in range(N_PROBLEMS):
        n = int(rng.integers(2, 7))
        m = int(rng.integers(4, 31))
        yield index, n, m, random_feasible_qp(rng, n, m, condition=100.0)


def test_osqp_and_hildreth_agree_on_random_feasible_qps() -> None:
    failures: list[str] = []
    n_active_total = 0
    for index, n, m, (H, q, Gamma, theta, z0) in random_problems():
        assert np.all(Gamma @ z0 < theta)  # strictly feasible by construction
        osqp_result = OsqpSolver(H, Gamma).solve(q, theta)
        hildreth_result = HildrethSolver(H, Gamma).solve(q, theta)
        assert osqp_result.solved, f"problem {index}: OSQP {osqp_result.status}"
        assert kkt_violation(H, q, Gamma, theta, osqp_result.z) < 1e-8, f"problem {index}"
        active = int(np.sum(theta - Gamma @ osqp_result.z <= 1e-7 * (1 + np.abs(theta))))
        n_active_total += active
        gap = float(np.max(np.abs(osqp_result.z - hildreth_result.z)))
        if not hildreth_result.solved or gap > 1e-6:
            failures.append(
                f"#{index} (n={n}, m={m}, {active} active): Hildreth {hildreth_result.status!r} "
                f"after {hildreth_result.iterations} sweeps, |z_osqp - z_hildreth| = {gap:.2e}, "
                f"KKT violation {kkt_violation(H, q, Gamma, theta, hildreth_result.z):.1e}"
            )
    # The problems are not trivial: on average more than one constraint binds.
    assert n_active_total > N_PROBLEMS
    assert not failures, "Hildreth misses the optimum of feasible QPs:\n" + "\n".join(failures)


def test_infeasible_qp_is_reported_by_both_solvers() -> None:
    rng = np.random.default_rng(5)
    for _ in range(5):
        n = int(rng.integers(2, 6))
        a = rng.normal(size=n)
        Gamma = np.vstack((a, -a, rng.normal(size=(3, n))))
        theta = np.concatenate(([-1.0, -1.0], rng.uniform(1.0, 2.0, 3)))  # a'z <= -1, a'z >= 1
        H = np.eye(n) + 0.1 * np.ones((n, n))
        q = rng.normal(size=n)
        for solver in (OsqpSolver(H, Gamma), HildrethSolver(H, Gamma)):
            result = solver.solve(q, theta)
            assert not result.solved, f"{solver.name} claims to solve an infeasible QP"


# ---------------------------------------------------------------- along a closed loop


def ts_mpc(scenario: Scenario, tuning: Tuning, kind: str, solver: str) -> IncrementalMpc:
    """The TS MPC that a companion builds for this scenario and tuning."""
    mpc_tuning = tuning.translational(kind)  # type: ignore[arg-type]
    params = scenario.nominal
    step = (
        params.hover_thrust_n * scenario.limits.roll_pitch_rate_max_rad_s * mpc_tuning.period_s
        if tuning.limit_tilt_rate
        else np.inf
    )
    limits = TranslationalLimits(
        velocity_max_m_s=scenario.limits.velocity_max_m_s,
        max_tilt_rad=scenario.limits.command_tilt_max_rad,
        force_step_max_n=(step, step, np.inf),
    )
    model = augment(translational_model(params, mpc_tuning.period_s, mpc_tuning.discretization))
    return IncrementalMpc(model, mpc_tuning, limits.mpc_limits(params), solver)  # type: ignore[arg-type]


def realised_force(target_row: np.ndarray, params: QuadrotorParams) -> np.ndarray:
    """``U1 R(phi, theta, psi) e3 - m g e3`` of a recorded target row."""
    roll, pitch, yaw, *_, thrust = target_row
    direction = np.array(
        [
            np.cos(yaw) * np.sin(pitch) * np.cos(roll) + np.sin(yaw) * np.sin(roll),
            np.sin(yaw) * np.sin(pitch) * np.cos(roll) - np.cos(yaw) * np.sin(roll),
            np.cos(pitch) * np.cos(roll),
        ]
    )
    return thrust * direction - np.array([0.0, 0.0, params.hover_thrust_n])


def ts_qp_inputs(
    result: Any, mpc: IncrementalMpc, uav: int
) -> Iterator[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]]:
    """Per tick, ``(X_bar, u_base, x, x_prev)`` of UAV ``uav``'s TS MPC rebuilt from a run.

    ``u_base`` comes from the recorded (wire-quantised) targets, so it equals the controller's to
    ~1e-6 only; both solvers below are fed exactly the same arrays.
    """
    scenario = result.scenario
    graph = scenario.formation(result.n_uavs)
    offset = graph.reference_offset(uav)
    period = result.tuning.translational_period_s
    model = mpc.model
    u_m = np.zeros(3)
    x_prev = ref_prev = None
    for k in range(len(result.time_s)):
        x = translational_state(result.states[k, uav])
        ref = scenario.trajectory.sample(k * period, offset).translational()
        if x_prev is None:
            x_prev, ref_prev = x, ref
        u_c = graph.consensus_force(uav, result.states[k, :, 0:3])
        error = model.state(x, x_prev) - model.state(ref, ref_prev)
        yield error, u_m + u_c, x, x_prev
        u_m = realised_force(result.targets[k, uav], scenario.nominal) - u_c
        x_prev, ref_prev = x, ref


@pytest.mark.parametrize("kind", ["impc", "rmpc"])
def test_per_tick_ts_qps_of_a_case2_run_agree(flights: Callable[..., Any], kind: str) -> None:
    result = flights("case2", kind, "osqp", duration_s=15.0)
    assert result.completed, result.stop_reason
    osqp_mpc = ts_mpc(result.scenario, result.tuning, kind, "osqp")
    hildreth_mpc = ts_mpc(result.scenario, result.tuning, kind, "hildreth")
    compared = 0
    worst = 0.0
    for uav in range(result.n_uavs):
        for k, args in enumerate(ts_qp_inputs(result, osqp_mpc, uav)):
            a = osqp_mpc.solve(*args)
            if a.status == "unconstrained":
                continue
            b = hildreth_mpc.solve(*args)
            compared += 1
            assert a.solved == b.solved, (uav, k, a.status, b.status)
            worst = max(worst, float(np.max(np.abs(a.du - b.du))))
            assert np.all(np.isfinite(a.du)) and np.all(np.isfinite(b.du))
    # Measured: 0 (identical to rounding) on ~250 constrained ticks per controller.
    assert compared > 100
    assert worst < 1e-9


@pytest.mark.parametrize("kind", ["impc", "rmpc"])
def test_case2_closed_loop_osqp_vs_hildreth(flights: Callable[..., Any], kind: str) -> None:
    """15 s of Case 2 (through the t = 13 s impulse) with either QP backend."""
    a = flights("case2", kind, "osqp", duration_s=15.0)
    b = flights("case2", kind, "hildreth", duration_s=15.0)
    assert a.completed and b.completed
    assert a.states.shape == b.states.shape == (300, 3, 12)
    # Same branch (solved / infeasible fallback) on every TS tick of every UAV.
    for k, (row_a, row_b) in enumerate(zip(a.diagnostics, b.diagnostics, strict=True)):
        assert [d.solved for d in row_a] == [d.solved for d in row_b], k
    # Measured: identical (0.0) for both.  The tolerance allows a flipped float32 rounding of
    # the normalised thrust on the MAVLink wire (11.23 N * 2^-24 = 6.7e-7 N; seen once at 2.2e-7
    # in the states while the library's QP polish was being changed).
    np.testing.assert_allclose(a.targets, b.targets, rtol=0, atol=2e-6)
    np.testing.assert_allclose(a.states, b.states, rtol=0, atol=1e-6)
    assert a.attitude_qp_failures == b.attitude_qp_failures


# ---------------------------------------------------------------- a constrained Nc > 1 MPC


def test_mpc_with_nc3_hildreth_matches_verified_optimum() -> None:
    """An RMPC with Nc = 3 on random TS states: where the QP is feasible (KKT-verified optimum
    found independently), the Hildreth-backed MPC must report it solved and return its first move.
    """
    params = QuadrotorParams()
    tuning = MpcTuning("rmpc", 0.05, 20, 3, 20.0, 1.0)
    model = augment(translational_model(params, 0.05))
    limits = TranslationalLimits(1.5, 0.5, (0.24, 0.24, np.inf)).mpc_limits(params)
    mpcs = {s: IncrementalMpc(model, tuning, limits, s) for s in ("osqp", "hildreth")}
    mpc = mpcs["osqp"]
    W = scipy.linalg.block_diag(*([mpc.Q_stage] * tuning.prediction_horizon))
    G = 2.0 * mpc.Phi.T @ W @ mpc.F  # q = G X_bar (RMPC: unit weights)
    rng = np.random.default_rng(11)
    checked, failures = 0, []
    for sample in range(40):
        x = np.zeros(6)
        x[1::2] = rng.uniform(-1.4, 1.4, 3)
        x[0::2] = 2.0 * rng.normal(size=3)
        x_prev = x.copy()
        x_prev[1::2] -= 0.02 * rng.normal(size=3)
        x_prev[0::2] -= 0.05 * x[1::2]
        error = model.state(x, x_prev)  # reference: hover at the origin
        u_base = rng.uniform(-1.0, 1.0, 3)
        theta = mpc.theta(u_base, x, x_prev)
        q = G @ error
        reference = OsqpSolver(mpc.H, mpc.Gamma).solve(q, theta)
        if not reference.solved or kkt_violation(mpc.H, q, mpc.Gamma, theta, reference.z) > 1e-8:
            continue  # infeasible (or not verifiable): not this test's subject
        if np.all(mpc.Gamma @ np.linalg.solve(mpc.H, -q) <= theta):
            continue  # unconstrained optimum
        checked += 1
        for name, m in mpcs.items():
            sol = m.solve(error, u_base, x, x_prev)
            gap = float(np.max(np.abs(sol.du - reference.z[:3])))
            if not sol.solved or gap > 1e-6:
                failures.append(f"sample {sample}, {name}: {sol.status!r}, |du - du*| = {gap:.2e}")
    assert checked >= 15
    assert not failures, f"{len(failures)} of {checked} feasible QPs missed:\n" + "\n".join(
        failures[:10]
    )
