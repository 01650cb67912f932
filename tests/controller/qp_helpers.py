"""Independent checks of QP solutions used by the QP tests."""

from __future__ import annotations

import functools
import tomllib
from dataclasses import dataclass
from typing import Any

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


@dataclass(frozen=True)
class FlownTicks:
    """The TS MPC ticks of a flight, exactly as the controllers solved them.

    Attributes
    ----------
    mpc : IncrementalMpc
        One of the flown TS MPCs (its model, tuning and limits rebuild it with another solver).
    ticks : list of list of tuple
        Per UAV, ``(X_bar, u_base, x, x_prev)`` of every tick in order.
    """

    mpc: Any
    ticks: list[list[tuple[np.ndarray, ...]]]

    def rebuilt(self, solver: str) -> Any:
        """A fresh TS MPC of the flown configuration with QP backend ``solver``."""
        from controller.mpc import IncrementalMpc

        return IncrementalMpc(self.mpc.model, self.mpc.tuning, self.mpc.limits, solver)


@functools.lru_cache(maxsize=8)
def flown_ts_ticks(case: str, kind: str, duration_s: float | None = None,
                   tuning: str = "default") -> FlownTicks:
    """Fly ``case`` (3 UAVs) and record every TS MPC tick's arguments (memoised)."""
    from unittest import mock

    from controller.mpc import IncrementalMpc
    from controller.tunings import get_tuning
    from sil.experiment.scenario import Scenario
    from sil.experiment.scenario_files import SCENARIO_DIR
    from sil.simulation.closed_loop import fly_in_process

    with open(SCENARIO_DIR / f"{case}.toml", "rb") as handle:
        scenario = Scenario.from_mapping(tomllib.load(handle))
    recorded: dict[int, list[tuple[np.ndarray, ...]]] = {}
    instances: dict[int, Any] = {}
    solve = IncrementalMpc.solve

    def spy(self: Any, *args: np.ndarray) -> Any:
        if self.model.plant.state_names[:1] == ("x",):  # a TS MPC, not an attitude loop's
            recorded.setdefault(id(self), []).append(tuple(np.array(a) for a in args))
            instances[id(self)] = self
        return solve(self, *args)

    with mock.patch.object(IncrementalMpc, "solve", spy):
        result = fly_in_process(scenario, get_tuning(tuning), 3, kind, duration_s=duration_s)
    assert result.completed, result.stop_reason
    keys = list(recorded)
    return FlownTicks(instances[keys[0]], [recorded[k] for k in keys])
