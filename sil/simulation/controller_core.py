"""UAV ``i``'s companion computer as a function of state payloads: one side of a lockstep run,
independent of how it talks (:class:`~sil.simulation.world_core.WorldCore` is the other).  The
in-process run wires them with function calls, the distributed run with Zenoh — so both produce
the same bytes, tick for tick (payloads in ``sil.wire.protocol``).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping, Sequence

import numpy as np

from controller.qp_problem import SolverName
from controller.registry import ControllerKind
from controller.tunings import Tuning
from interfaces.types import POSITION, AttitudeTarget
from sil.experiment.scenario import Scenario
from sil.simulation.companion import Companion
from sil.simulation.perception import Perception
from sil.wire.protocol import (
    CompanionLink,
    diagnostics_payload,
    timing_payload,
)
from sil.wire.results import CompanionOutput
from sil.wire.topics import Publication, uav_topic

__all__ = ["ControllerCore"]


class ControllerCore:
    """UAV ``uav``'s companion computer (1-based id) as a function of state payloads.

    Parameters
    ----------
    uav : int
        1-based UAV id (also its MAVLink system id).
    n_uavs, scenario, tuning, kind, solver
        The run's configuration.
    """

    def __init__(
        self,
        uav: int,
        n_uavs: int,
        scenario: Scenario,
        tuning: Tuning,
        kind: ControllerKind,
        solver: SolverName = "active-set",
    ) -> None:
        self.uav = uav
        self.companion = Companion(uav - 1, n_uavs, scenario, tuning, kind, solver)
        self.link = CompanionLink(uav, scenario.nominal.max_thrust_n, tuning.translational_period_s)
        self.period_s = tuning.translational_period_s
        self.n_uavs = n_uavs
        #: The UAVs whose states this controller needs (itself and its neighbours), 1-based.
        self.sources = tuple(sorted({uav, *(j + 1 for j in self.companion.neighbours)}))
        self._source_rows = np.array(self.sources) - 1
        #: Its sensors' noise and its links to the neighbours (the scenario's uncertainty).
        self.perception = Perception(uav, self.sources, scenario.uncertainty)
        self.last_output: CompanionOutput | None = None
        #: Maps the target before it is encoded (``sil fly --thrust-mode``); None: as computed.
        self.target_map: Callable[[AttitudeTarget, np.ndarray], AttitudeTarget] | None = None
        #: States seen and not answered (:meth:`skip_state_batch`), reported in each timing.
        self.states_skipped = 0
        self._topics = {leaf: uav_topic(uav, leaf)
                        for leaf in ("diag", "timing", "heartbeat", "attitude_target")}

    def skip_state_batch(self, tick: int, states: np.ndarray) -> None:
        """Tick ``tick``'s states, shape (n, 12), seen and not answered: a newer batch is
        already waiting (a controller behind the world answers the newest state and skips the
        rest).  Its own state, as perceived, joins the controller's history; counted in
        :attr:`states_skipped`."""
        own = states[self.uav - 1]
        if not self.perception.is_identity:
            own = self._perceived(tick, {j: states[j - 1] for j in self.sources})[0]
        self.companion.observe(tick, own)
        self.states_skipped += 1

    def on_tick(self, tick: int, states: Mapping[int, np.ndarray],
                crashed: Sequence[bool] = ()) -> list[Publication]:
        """Publications for ``tick`` given the states of :attr:`sources` (1-based keys), and
        which UAVs have crashed (per UAV, UAV 1 first; empty: none).

        The attitude target comes last (the order in which a bundle carries and a log records
        them).
        """
        started = time.perf_counter_ns()
        if not self.perception.is_identity:
            own, positions, absent = self._perceived(tick, states)
            return self._publications(tick, own, positions, started, crashed, absent)
        positions = np.zeros((self.n_uavs, 3))
        for j, state in states.items():
            positions[j - 1] = state[POSITION]
        return self._publications(tick, states[self.uav], positions, started, crashed)

    def on_state_batch(self, tick: int, states: np.ndarray,
                       crashed: Sequence[bool] = (), publish: bool = True) -> list[Publication]:
        """:meth:`on_tick` from every UAV's state at ``tick``, shape (n, 12), as the world sends
        them (only the rows of :attr:`sources` are read).  ``publish`` False: the attitude
        target alone (a run that logs nothing; the controller's state moves on alike)."""
        started = time.perf_counter_ns()
        if not self.perception.is_identity:
            own, positions, absent = self._perceived(
                tick, {j: states[j - 1] for j in self.sources})
            return self._publications(tick, own, positions, started, crashed, absent, publish)
        positions = np.zeros((self.n_uavs, 3))
        positions[self._source_rows] = states[self._source_rows, POSITION]
        return self._publications(tick, states[self.uav - 1], positions, started, crashed,
                                  publish=publish)

    def _perceived(self, tick: int, states: Mapping[int, np.ndarray],
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Its own state, every UAV's position and which it holds nothing of, as
        :attr:`perception` has them at ``tick``."""
        held = self.perception.perceive(tick, states)
        positions = np.zeros((self.n_uavs, 3))
        missing = np.ones(self.n_uavs, dtype=bool)
        for j, state in held.items():
            if state is not None:
                positions[j - 1] = state[POSITION]
                missing[j - 1] = False
        own = held[self.uav]
        assert own is not None  # its own reading never goes through a link
        return own, positions, missing

    def _publications(
        self, tick: int, own_state: np.ndarray, positions: np.ndarray, started: int,
        crashed: Sequence[bool], missing: np.ndarray | None = None, publish: bool = True,
    ) -> list[Publication]:
        absent = np.array(crashed, dtype=bool) if any(crashed) else None
        if missing is not None and missing.any():
            absent = missing if absent is None else absent | missing
        output = self.companion.tick(tick, own_state, positions, absent)
        self.last_output = output
        t = tick * self.period_s
        sent = output.target
        if self.target_map is not None:
            sent = self.target_map(sent, own_state)
        target = self.link.attitude_target(tick, t, sent)
        topics = self._topics
        if not publish:
            return [Publication(topics["attitude_target"], target)]
        elapsed_us = (time.perf_counter_ns() - started) / 1e3
        out = [
            Publication(topics["diag"], diagnostics_payload(tick, self.uav, output)),
            Publication(topics["timing"], timing_payload(
                tick, self.uav, elapsed_us, 1e6 * output.diagnostics.qp_time_s,
                self.states_skipped)),
        ]
        heartbeat = self.link.heartbeat(tick)
        if heartbeat is not None:
            out.append(Publication(topics["heartbeat"], heartbeat))
        out.append(Publication(topics["attitude_target"], target))
        return out


