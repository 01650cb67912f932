"""The native dense active-set solver (Goldfarb-Idnani) against OSQP and the KKT conditions."""

from __future__ import annotations

import numpy as np
import pytest

from controller.attitude import AttitudeController, AttitudeControllerBank
from controller.dense_qp import FAILED, SOFTENED, SOLVED, UNCONSTRAINED, ActiveSetSolver, fits
from controller.qp import OsqpSolver, make_solver
from interfaces.types import AttitudeTarget
from sil.experiment.scenario_files import load_case
from tests.controller.qp_helpers import kkt_violation, random_feasible_qp

STATUS_NAMES = {UNCONSTRAINED: "unconstrained", SOLVED: "solved", SOFTENED: "softened",
                FAILED: "failed: primal infeasible; saturated"}


def test_random_feasible_qps_reach_the_kkt_optimum_osqp_finds() -> None:
    rng = np.random.default_rng(7)
    active_total = 0
    for index in range(300):
        n, m = int(rng.integers(1, 9)), int(rng.integers(1, 60))
        H, q, Gamma, theta, _ = random_feasible_qp(rng, n, m, condition=1e3)
        result = ActiveSetSolver(H, Gamma).solve(q, theta)
        assert result.solved, (index, result.status)
        assert kkt_violation(H, q, Gamma, theta, result.z) < 1e-9, index
        reference = OsqpSolver(H, Gamma).solve(q, theta)
        if reference.solved:
            gap = float(np.max(np.abs(result.z - reference.z)))
            assert gap <= 1e-8 * (1.0 + float(np.max(np.abs(reference.z)))), (index, gap)
        active_total += int(np.sum(theta - Gamma @ result.z <= 1e-9 * (1 + np.abs(theta))))
    assert active_total > 300  # constraints do bind: on average more than one per problem


def test_degenerate_rows_duplicated_parallel_and_opposite() -> None:
    """Rows that repeat, scale or oppose each other (as MPC rate rows can) still give the
    optimum, and a pair that cannot both hold is reported infeasible."""
    rng = np.random.default_rng(3)
    for _ in range(100):
        n = int(rng.integers(2, 5))
        H, q, Gamma, theta, z0 = random_feasible_qp(rng, n, 8)
        Gamma = np.vstack((Gamma, Gamma[0], 3.0 * Gamma[1], -Gamma[2]))
        theta = np.concatenate((theta, theta[0:1], 3.0 * theta[1:2], [-(Gamma[2] @ z0) + 0.5]))
        result = ActiveSetSolver(H, Gamma).solve(q, theta)
        assert result.solved and kkt_violation(H, q, Gamma, theta, result.z) < 1e-9
        bad = theta.copy()
        bad[-1] = -theta[2] - 1.0  # -g'z <= -theta_2 - 1 contradicts g'z <= theta_2
        assert not ActiveSetSolver(H, Gamma).solve(q, bad).solved


def test_infeasible_qps_are_reported() -> None:
    rng = np.random.default_rng(5)
    for _ in range(20):
        n = int(rng.integers(2, 6))
        a = rng.normal(size=n)
        Gamma = np.vstack((a, -a, rng.normal(size=(3, n))))
        theta = np.concatenate(([-1.0, -1.0], rng.uniform(1.0, 2.0, 3)))  # a'z <= -1, a'z >= 1
        result = make_solver("active-set", np.eye(n), Gamma).solve(rng.normal(size=n), theta)
        assert not result.solved and result.status == "primal infeasible"


def test_size_limits_fall_back_to_osqp() -> None:
    assert fits(3, 130) and not fits(17, 10) and not fits(3, 1025)
    with pytest.raises(ValueError, match="too large"):
        ActiveSetSolver(np.eye(17), np.ones((1, 17)))


def test_attitude_bank_equals_controllers_stepped_one_by_one() -> None:
    """The world's batched native attitude loops give the bits of n separate controllers, and
    the OSQP bank's result to 1e-9, on targets that saturate the rate constraints."""
    scenario = load_case(2)
    from controller.tunings import get_tuning

    tuning = get_tuning("default").rotational("impc")
    limits = scenario.limits.attitude_limits()
    n = 4
    bank = AttitudeControllerBank(scenario.nominal, tuning, limits, n)
    osqp_bank = AttitudeControllerBank(scenario.nominal, tuning, limits, n, "osqp")
    singles = [AttitudeController(scenario.nominal, tuning, limits) for _ in range(n)]
    rng = np.random.default_rng(1)
    states = np.zeros((n, 12))
    solved_constrained = 0
    for step in range(200):
        if step % 20 == 0:
            targets = [
                AttitudeTarget(*rng.uniform(-0.5, 0.5, 3), 0.0, 0.0, 0.0, 6.4, 11.23)
                for _ in range(n)
            ]
        torques, status, slack = bank.step(states, targets)
        reference, reference_status, reference_slack = osqp_bank.step(states, targets)
        for i, controller in enumerate(singles):
            single, solution = controller.step(states[i], targets[i])
            assert np.array_equal(single, torques[i]), (step, i)
            assert solution.status == STATUS_NAMES[status[i]], (step, i)
            np.testing.assert_array_equal(solution.slack, slack[i])
            solved_constrained += solution.status == "solved"
        np.testing.assert_allclose(torques, reference, rtol=0, atol=1e-9)
        np.testing.assert_array_equal(status, reference_status)
        np.testing.assert_allclose(slack, reference_slack, rtol=0, atol=1e-9)
        # a crude plant: rates follow the torques, angles integrate the rates
        states[:, 9:12] += 0.01 * torques * np.array([30.7, 30.7, 12.0])
        states[:, 6:9] += 0.01 * states[:, 9:12]
    assert solved_constrained > 20
