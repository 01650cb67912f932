"""One UAV's companion computer: the TS law of the run's controller (IMPC, RMPC, the SMC's outer
loop, ...: :mod:`controller.registry`) plus the consensus term, turning states into an
:class:`AttitudeTarget` each TS tick.
"""

from __future__ import annotations

import numpy as np

from controller.contract import TranslationalLaw
from controller.qp_problem import SolverName
from controller.registry import ControllerKind, controller_named
from controller.translational import TranslationalLimits
from controller.tunings import Tuning
from interfaces.types import POSITION
from sil.experiment.scenario import Scenario
from sil.wire.results import CompanionOutput

__all__ = ["Companion", "translational_limits"]


def translational_limits(scenario: Scenario, tuning: Tuning) -> TranslationalLimits:
    """The TS bounds of a scenario under a tuning (rate-limited force increments if asked)."""
    step = np.inf
    if tuning.limit_tilt_rate:
        step = (
            scenario.nominal.hover_thrust_n
            * scenario.limits.roll_pitch_rate_max_rad_s
            * tuning.translational_period_s
        )
    return TranslationalLimits(
        velocity_max_m_s=scenario.limits.velocity_max_m_s - tuning.ts_velocity_margin_m_s,
        max_tilt_rad=scenario.limits.command_tilt_max_rad,
        force_step_max_n=(step, step, np.inf),
    )


class Companion:
    """TS controller of UAV ``index`` (0-based) in a formation of ``n_uavs``.

    Parameters
    ----------
    index : int
        The UAV (0 is the leader, UAV 1).
    n_uavs : int
        Formation size.
    scenario : Scenario
    tuning : Tuning
    kind : str
        A name of :data:`controller.registry.CONTROLLERS` (``"impc"``, ``"rmpc"``, ``"smc"``).
    solver : {"active-set", "osqp", "hildreth"}

    Raises
    ------
    ValueError
        ``kind`` names no controller.
    """

    def __init__(
        self,
        index: int,
        n_uavs: int,
        scenario: Scenario,
        tuning: Tuning,
        kind: ControllerKind,
        solver: SolverName = "active-set",
    ) -> None:
        make = controller_named(kind).translational
        self.index, self.scenario, self.tuning, self.kind = index, scenario, tuning, kind
        self.graph = scenario.formation(n_uavs)
        self.offset_m = self.graph.reference_offset(index)
        self.neighbours = self.graph.neighbours(index)
        #: The TS law (:class:`~controller.contract.TranslationalLaw`).
        self.law: TranslationalLaw = make(
            scenario.nominal, tuning, translational_limits(scenario, tuning), solver
        )

    def reference(self, t: float) -> np.ndarray:
        """This UAV's reference position at ``t``."""
        return self.scenario.trajectory.sample(t, self.offset_m).position_m

    def tick(self, k: int, own_state: np.ndarray, positions_m: np.ndarray,
             crashed: np.ndarray | None = None) -> CompanionOutput:
        """One TS tick ``k``.

        Parameters
        ----------
        k : int
            Tick number (``t = k T_T``).
        own_state : ndarray of shape (12,)
            This UAV's state.
        positions_m : ndarray of shape (n, 3)
            Positions of all UAVs at tick ``k`` (only the neighbours' rows are read).
        crashed : ndarray of bool, shape (n,), optional
            UAVs out of the flight: the consensus leaves them out (a formation does not hold
            its place about a wreck, and a frozen state is not a neighbour's position).
        """
        t = k * self.tuning.translational_period_s
        reference = self.scenario.trajectory.sample(t, self.offset_m)
        positions = positions_m.copy()
        positions[self.index] = own_state[POSITION]
        u_c = self.graph.consensus_force(self.index, positions, crashed)
        target, diagnostics = self.law.step(own_state, reference, u_c)
        return CompanionOutput(target, diagnostics, reference.position_m, u_c)

    def observe(self, k: int, own_state: np.ndarray) -> None:
        """Tick ``k`` seen but not answered (the controller answers a newer one): the law's
        history takes its state (:meth:`controller.contract.TranslationalLaw.observe`)."""
        t = k * self.tuning.translational_period_s
        self.law.observe(own_state, self.scenario.trajectory.sample(t, self.offset_m))
