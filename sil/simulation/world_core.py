"""The world of a lockstep run, independent of how it talks: :class:`WorldCore` owns the
simulation clock, the N vehicles (attitude loop + plant FMU) and the rules for commands (wrong
system id, missing or late commands, failsafe).  The controllers are
:class:`~sil.simulation.controller_core.ControllerCore`; they exchange only payload bytes
(``sil.wire.protocol``): the in-process run wires them with function calls, the distributed run
with Zenoh — so both produce the same bytes, tick for tick.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from bridge.attitude_target import AttitudeTargetCodec, CodecError
from controller.qp_problem import SolverName
from controller.registry import ControllerKind
from controller.tunings import Tuning
from fmu.plant import QuadrotorPlant, open_fleet
from interfaces.ardupilot import GUIDED_NOGPS
from interfaces.types import AttitudeTarget
from sil.experiment.scenario import Scenario
from sil.simulation.autopilot import ArduCopterRules
from sil.simulation.envelope import fleet_out_of_bounds
from sil.simulation.fleet import Fleet
from sil.simulation.ground import TOUCHDOWN_SPEED_MAX_M_S, Touchdown
from sil.wire.protocol import (
    clock_payload,
    decode_attitude_target,
    event_payload,
    inputs_payload,
    state_batch_payload,
    state_payload,
)
from sil.wire.topics import Publication, uav_topic

__all__ = ["WorldCore", "WorldStep"]


@dataclass
class _VehicleSlot:
    codec: AttitudeTargetCodec
    target: AttitudeTarget
    last_command_s: float = 0.0
    failsafe: bool = False
    lost: bool = False
    grounded: bool = False  # disarmed: motors stopped, the ground holds it, no command timeout
    #: Why the vehicle crashed (out of the flight for good: disarmed, its state frozen); "" if not.
    crashed: str = ""
    peaks: np.ndarray = field(default_factory=lambda: np.zeros(4))
    #: A MAVLink vehicle's ArduCopter rules (``None``: the target is flown as decoded).
    rules: ArduCopterRules | None = None
    mode: int = GUIDED_NOGPS
    params: dict[str, float] = field(default_factory=dict)


@dataclass
class WorldStep:
    """What one :meth:`WorldCore.step` produced."""

    publications: list[Publication] = field(default_factory=list)
    stop_reason: str = ""
    #: UAVs whose vehicle disarmed itself (landed in LAND mode) in this step.
    auto_disarmed: list[int] = field(default_factory=list)
    #: UAVs that crashed in this step (left their envelope, hit the ground): disarmed.
    crashed: list[int] = field(default_factory=list)


class WorldCore:
    """The simulated world: clock, N vehicles, command rules.

    A vehicle that leaves its envelope (:mod:`sil.simulation.envelope`) or hits the ground faster
    than :data:`~sil.simulation.ground.TOUCHDOWN_SPEED_MAX_M_S` has crashed, as ArduCopter's crash
    check would say: it is disarmed, its state frozen (the last one inside its envelope, or
    where it hit the ground) and its commands ignored; the others fly on.  The run stops when
    every vehicle has crashed.

    Parameters
    ----------
    scenario, tuning, n_uavs, kind, solver
        The run's configuration (the attitude loop follows ``kind``).
    fmu_path : Path, optional
        The plant FMU (built on first use when omitted).
    command_timeout_s : float
        Simulated seconds without a valid command after which a vehicle enters failsafe
        (level attitude, hover thrust), as ArduPilot's GUID_TIMEOUT.
    duration_s : float, optional
        Override of the scenario's duration.
    """

    def __init__(
        self,
        scenario: Scenario,
        tuning: Tuning,
        n_uavs: int,
        kind: ControllerKind,
        solver: SolverName = "active-set",
        fmu_path: Path | None = None,
        command_timeout_s: float = 3.0,
        duration_s: float | None = None,
    ) -> None:
        if n_uavs < 1:
            raise ValueError(f"a formation needs at least one UAV, got {n_uavs}")
        self.scenario, self.tuning, self.n_uavs = scenario, tuning, n_uavs
        self.period_s = tuning.translational_period_s
        duration = scenario.duration_s if duration_s is None else duration_s
        self.n_ticks = (
            math.floor(duration / self.period_s + 1e-9) if math.isfinite(duration) else 2**62
        )
        self.command_timeout_s = command_timeout_s
        initial = scenario.initial_positions(n_uavs)
        parameters = []
        for i in range(n_uavs):  # each UAV's true plant: drawn when the scenario says so
            p = scenario.uncertainty.plant(scenario.plant, i + 1).fmu_parameters()
            p.update(x0=initial[i, 0], y0=initial[i, 1], z0=initial[i, 2])
            p["h_internal"] = min(1e-3, tuning.attitude_period_s)
            parameters.append(p)
        self._plants: list[QuadrotorPlant] = open_fleet(n_uavs, fmu_path, parameters)
        graph = scenario.formation(n_uavs)
        self._offsets = np.array([graph.reference_offset(i) for i in range(n_uavs)])
        hover = scenario.nominal.hover_thrust_n
        self._failsafe_target = AttitudeTarget.level(hover, scenario.nominal.max_thrust_n)
        try:
            self._fleet = Fleet(self._plants, scenario, tuning, kind, solver)
            self._slots = [
                _VehicleSlot(
                    AttitudeTargetCodec(i + 1, scenario.plant.max_thrust_n),
                    self._failsafe_target,
                )
                for i in range(n_uavs)
            ]
        except BaseException:
            self.close()
            raise
        self.tick = 0
        self._state_topics = [uav_topic(i + 1, "state") for i in range(n_uavs)]
        self._inputs_topics = [uav_topic(i + 1, "inputs") for i in range(n_uavs)]
        #: Whether the 50 m tracking envelope applies (not for vehicles flown from outside).
        self.track_reference = True

    @property
    def time_s(self) -> float:
        """Simulation time of the current tick."""
        return self.tick * self.period_s

    @property
    def finished(self) -> bool:
        """All ticks flown."""
        return self.tick >= self.n_ticks

    def states(self) -> np.ndarray:
        """Current states, shape (N, 12)."""
        return self._fleet.states.copy()

    def publish_tick(self) -> list[Publication]:
        """The clock and every UAV's state at the current tick."""
        t = self.time_s
        out = [self.clock()]
        for i, slot in enumerate(self._slots):
            out.append(
                Publication(
                    self._state_topics[i],
                    state_payload(self.tick, t, i + 1, self._fleet.states[i], slot.failsafe,
                                  bool(slot.crashed)),
                )
            )
        return out

    def clock(self) -> Publication:
        """The clock message of the current tick."""
        return Publication("clock", clock_payload(self.tick, self.time_s))

    def state_batch(self) -> bytes:
        """Every UAV's state at the current tick in one payload (what goes on the wire)."""
        return state_batch_payload(
            self.tick, self.time_s, self._fleet.states, [slot.failsafe for slot in self._slots],
            self.crashed_flags(),
        )

    def crashed_flags(self) -> list[bool]:
        """Per UAV (UAV 1 first), whether it has crashed."""
        return [bool(slot.crashed) for slot in self._slots]

    def event(self, kind: str, text: str, uav: int = 0) -> Publication:
        """A run event at the current time."""
        return Publication("event", event_payload(self.time_s, kind, text, uav))

    def mark_lost(self, uav: int, reason: str) -> Publication | None:
        """UAV ``uav``'s controller is gone: failsafe from now on. ``None`` if already known."""
        slot = self._slots[uav - 1]
        if slot.lost:
            return None
        slot.lost = True
        slot.failsafe = True
        slot.target = self._failsafe_target
        return self.event("controller_lost", reason, uav)

    def set_grounded(self, uav: int, grounded: bool) -> None:
        """Stop UAV ``uav``'s motors (disarmed: the ground holds it), or start them (armed).

        A released vehicle flies the failsafe target (level, hover thrust) until its first
        command, and its command timeout starts now.  A crashed vehicle stays disarmed.
        """
        slot = self._slots[uav - 1]
        if slot.crashed:
            return
        slot.grounded = grounded
        slot.target = self._failsafe_target
        slot.last_command_s = self.time_s
        slot.failsafe = False
        self._fleet.set_motors(uav - 1, not grounded)

    def emulate_autopilots(self, parameters: dict[str, float]) -> None:
        """Fly every UAV as an ArduCopter-like MAVLink vehicle (:mod:`sil.simulation.autopilot`):
        thrust semantics, LAND mode, land detector; each starts with ``parameters``."""
        nominal = self.scenario.nominal
        for slot in self._slots:
            slot.rules = ArduCopterRules(nominal.mass_kg, nominal.g, nominal.max_thrust_n)
            slot.params = dict(parameters)

    def set_vehicle_status(self, uav: int, mode: int, params: dict[str, float]) -> None:
        """UAV ``uav``'s flight mode and parameters, as its MAVLink link last set them."""
        slot = self._slots[uav - 1]
        slot.mode, slot.params = mode, params

    def landed(self, uav: int) -> bool:
        """Whether UAV ``uav``'s land detector says it is landed (always, without rules)."""
        rules = self._slots[uav - 1].rules
        return True if rules is None else rules.landed

    def is_failsafe(self, uav: int) -> bool:
        """Whether UAV ``uav`` flies the failsafe target now."""
        return self._slots[uav - 1].failsafe

    def is_grounded(self, uav: int) -> bool:
        """Whether UAV ``uav`` is held on the ground."""
        return self._slots[uav - 1].grounded

    def crash_reason(self, uav: int) -> str:
        """Why and when UAV ``uav`` crashed ("" while it flies)."""
        return self._slots[uav - 1].crashed

    def is_lost(self, uav: int) -> bool:
        """Whether UAV ``uav``'s controller has been declared lost."""
        return self._slots[uav - 1].lost

    def step(self, commands: Mapping[int, bytes], report: bool = True) -> WorldStep:
        """Apply this tick's commands (1-based UAV -> attitude-target payload) and fly one period.

        A UAV without a (valid) command keeps its last target; past ``command_timeout_s`` it
        flies the failsafe target.  The step ends with the actuator report of every UAV
        (``report`` False: without them, for a run that logs nothing; its events are kept).
        """
        result = WorldStep()
        t = self.time_s
        before = self._fleet.states.copy()  # inside every flying vehicle's envelope
        for i, slot in enumerate(self._slots):
            uav = i + 1
            payload = commands.get(uav)
            if payload is not None and not slot.lost and not slot.crashed:
                accepted = self._accept(uav, slot, payload, result)
                if accepted is not None:
                    if slot.failsafe:
                        result.publications.append(
                            self.event("failsafe_exit", "commands resumed", uav)
                        )
                    slot.target, slot.last_command_s, slot.failsafe = accepted, t, False
            if slot.grounded:
                continue
            if not slot.failsafe and t - slot.last_command_s >= self.command_timeout_s:
                slot.failsafe, slot.target = True, self._failsafe_target
                result.publications.append(
                    self.event(
                        "failsafe",
                        f"no command for {t - slot.last_command_s:.2f} s: level, hover thrust",
                        uav,
                    )
                )
        flown = [self._flown_target(i, slot) for i, slot in enumerate(self._slots)]
        peaks = self._fleet.fly(flown, t)
        for index, error in self._fleet.plant_errors:
            self._crash(index, f"plant error: {error}", t, result)
        for touchdown in self._fleet.touchdowns:
            self._touched_down(touchdown, result)
        for i, slot in enumerate(self._slots):
            slot.peaks = peaks[i].copy()
            self._detect_landing(i, slot, result)
            if not report:
                continue
            result.publications.append(
                Publication(
                    self._inputs_topics[i],
                    inputs_payload(
                        self.tick, i + 1, slot.peaks, int(self._fleet.attitude_failures[i]),
                        slot.failsafe, int(self._fleet.attitude_softened[i]),
                        self._fleet.attitude_softening(i), self._fleet.state_peaks[i],
                        self._fleet.bound_excess[i], self.tuning.attitude_steps_per_tick,
                    ),
                )
            )
        self.tick += 1
        # A vehicle in failsafe hovers instead of tracking: only its physical envelope counts.
        tracked = np.array([not slot.failsafe and self.track_reference for slot in self._slots])
        leader = self.scenario.trajectory.sample(self.time_s).position_m
        flying = ~self._fleet.frozen
        for index, reason in fleet_out_of_bounds(self._fleet.states, leader + self._offsets,
                                                 tracked & flying, flying):
            self._crash(index, reason, self.time_s, result, before[index])
        if all(slot.crashed for slot in self._slots):
            result.stop_reason = f"every vehicle crashed (the last at t = {self.time_s:.2f} s)"
        return result

    def _crash(self, index: int, reason: str, time_s: float, result: WorldStep,
               state: np.ndarray | None = None) -> None:
        """Vehicle ``index`` is out of the flight since ``time_s``: disarmed, frozen at ``state``
        (already frozen when ``None``), its commands ignored from now on; one ``crashed``
        event, whose text is :meth:`crash_reason`."""
        slot = self._slots[index]
        slot.crashed = f"{reason} at t = {time_s:.2f} s"
        slot.grounded, slot.target = True, self._failsafe_target
        if state is not None:
            self._fleet.freeze(index, state)
        result.crashed.append(index + 1)
        result.publications.append(self.event("crashed", slot.crashed, index + 1))

    def _touched_down(self, touchdown: Touchdown, result: WorldStep) -> None:
        """A ``touchdown`` event, or a crash when it hit the ground (its vehicle stopped there)."""
        speed = touchdown.speed_m_s
        if touchdown.hard:
            self._crash(touchdown.index, f"hit the ground at {speed:.1f} m/s (touchdown "
                        f"speed {TOUCHDOWN_SPEED_MAX_M_S:g} m/s at most)", touchdown.time_s,
                        result)
        else:
            result.publications.append(self.event(
                "touchdown", f"at {speed:.2f} m/s, t = {touchdown.time_s:.2f} s",
                touchdown.index + 1))

    def _flown_target(self, index: int, slot: _VehicleSlot) -> AttitudeTarget:
        """What vehicle ``index`` flies this period: its target, through its rules if any."""
        if slot.rules is None or slot.grounded:
            return slot.target
        # The world's own target (no command since arming, or past the command timeout) is no
        # command: the rules hold the altitude, as ArduCopter's guided mode does.
        command = None if slot.target is self._failsafe_target else slot.target
        return slot.rules.flown_target(command, self._fleet.states[index], slot.mode,
                                       slot.params, self.period_s)

    def _detect_landing(self, index: int, slot: _VehicleSlot, result: WorldStep) -> None:
        """A vehicle with rules: update its land detector; in LAND mode, landed, it disarms."""
        if slot.rules is None or slot.crashed:
            return
        thrust = 0.0 if slot.grounded else float(slot.peaks[0])
        landing = slot.rules.end_period(self._fleet.states[index], thrust, self.period_s,
                                        slot.mode, not slot.grounded)
        if landing.landed:
            result.publications.append(self.event("landed", "land detector", index + 1))
        if landing.disarms:
            self.set_grounded(index + 1, True)
            result.auto_disarmed.append(index + 1)
            result.publications.append(self.event("disarmed", "landed in LAND mode", index + 1))

    def _accept(
        self, uav: int, slot: _VehicleSlot, payload: bytes, result: WorldStep
    ) -> AttitudeTarget | None:
        try:
            tick, sender, decoded = decode_attitude_target(payload, slot.codec)
        except (CodecError, ValueError) as exc:
            result.publications.append(self.event("command_rejected", str(exc), uav))
            return None
        problem = ""
        if decoded.target_system != uav or sender != uav:  # type: ignore[attr-defined]
            problem = f"addressed to system {decoded.target_system}"  # type: ignore[attr-defined]
        elif tick > self.tick:
            problem = f"command for future tick {tick}"
        if problem:
            result.publications.append(self.event("command_rejected", problem, uav))
            return None
        return decoded.target  # type: ignore[attr-defined]

    def applied_target(self, uav: int) -> AttitudeTarget:
        """The target UAV ``uav`` flew in the last step (as decoded from the wire)."""
        return self._slots[uav - 1].target

    def last_state_peaks(self, uav: int) -> np.ndarray:
        """Peak ``|vx|, |vy|, |vz|, |phi_dot|, |theta_dot|`` of UAV ``uav`` over the last step
        (attitude-loop rate)."""
        return self._fleet.state_peaks[uav - 1]

    def last_bound_excess(self, uav: int) -> np.ndarray:
        """UAV ``uav``'s time above the speed bound [s], its excess integral [m], and the same
        for the roll/pitch rate bound [s, rad], over the last step's attitude-loop samples."""
        return self._fleet.bound_excess[uav - 1]

    def last_attitude_softened(self, uav: int) -> int:
        """Attitude-loop steps of UAV ``uav`` in the last step whose state bounds were
        softened."""
        return int(self._fleet.attitude_softened[uav - 1])

    def last_peaks(self, uav: int) -> np.ndarray:
        """Peak ``|U1..U4|`` of UAV ``uav`` over the last step."""
        return self._slots[uav - 1].peaks

    def attitude_qp_failures(self) -> int:
        """Attitude-loop QPs that could not be solved, over all vehicles."""
        return int(self._fleet.attitude_failures.sum())

    def close(self) -> None:
        """Free the plant instances."""
        for plant in self._plants:
            plant.close()
