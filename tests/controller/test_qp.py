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
from controller.translational import TranslationalLimits
from tests.controller.qp_helpers import flown_ts_ticks, kkt_violation, random_feasible_qp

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


@pytest.mark.parametrize("case", ["case1", "case2"])
@pytest.mark.parametrize("kind", ["impc", "rmpc"])
def test_every_flown_ts_tick_is_solved_alike_by_the_three_solvers(case: str, kind: str) -> None:
    """Every TS tick of a flight (Case 2: 15 s, through the 13 s impulse), as the controllers
    solved it, solved again by the active-set method, OSQP and Hildreth: the same moves to
    1e-9, the same branch (unconstrained, solved, softened) and the same slacks."""
    flown = flown_ts_ticks(case, kind, 15.0 if case == "case2" else None)
    compared, softened, worst = 0, 0, 0.0
    for ticks in flown.ticks:
        mpcs = {s: flown.rebuilt(s) for s in ("active-set", "osqp", "hildreth")}
        for k, args in enumerate(ticks):
            a, b, c = (mpcs[s].solve(*args) for s in ("active-set", "osqp", "hildreth"))
            assert a.status == b.status == c.status, (k, a.status, b.status, c.status)
            if a.status == "unconstrained":
                continue
            compared += 1
            softened += a.softened
            for other in (b, c):
                worst = max(worst, float(np.max(np.abs(a.du - other.du))),
                            float(np.max(np.abs(a.slack - other.slack))))
    assert compared > 20
    if case == "case2":
        assert softened > 0  # the 13 s impulse pushes the vehicles past 1.5 m/s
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
