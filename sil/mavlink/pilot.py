"""One controller flying an external MAVLink vehicle (``sil fly``): an autopilot SITL or ours.

The pilot of UAV ``i`` connects to its vehicle, announces itself (HEARTBEAT, onboard controller,
1 Hz, from start to end), asks for the telemetry it needs (SET_MESSAGE_INTERVAL: ATTITUDE and
LOCAL_POSITION_NED once per TS period), waits until the vehicle is ready, sets the mode
(ArduCopter GUIDED_NOGPS, or PX4 OFFBOARD), arms, takes off to its start point, flies the
scenario, lands and disarms — on Ctrl-C too.  Its own state comes from the vehicle's telemetry
(converted in :mod:`bridge.frames`), its neighbours' from their pilots over Zenoh, and it
streams SET_ATTITUDE_TARGET at the control rate.  Every tick it publishes a bundle (state,
diagnostics, timing, the SET_ATTITUDE_TARGET sent) on ``uav/<i>/tick``, which ``sil fly`` logs.

Ticks follow the vehicle's clock: tick ``k`` of a phase is the telemetry sample whose
``time_boot_ms`` is ``k`` TS periods after the phase began, so a vehicle simulated faster than
real time is flown at its own pace.

Thrust semantics (``thrust_mode``):

``thrust``
    the field is the collective thrust normalised by the maximum thrust: PX4, our own
    vehicles, and ArduPilot with GUID_OPTIONS bit 3 set ("SetAttitudeTarget interprets thrust
    as thrust") — ArduPilot then scales it by its own maximum, so ``MOT_THST_HOVER`` must match
    ``m g / U1_max``;
    With ``hover_throttle`` (``--hover-throttle``, ArduPilot's MOT_THST_HOVER or a calibrated
    hover) the field is ``U1 / (m g) * hover_throttle`` instead, so that the vehicle's own hover
    throttle holds the paper's vehicle's hover thrust;
``climb-rate``
    ArduPilot's default reading: 0.5 holds the altitude, 0 and 1 ask for the full descent and
    climb rate (PILOT_SPEED_DN / PILOT_SPEED_UP, 2.5 m/s by default); the pilot sends the
    vertical speed its TS command would reach one period later.
"""

from __future__ import annotations

import math
import threading
import time
from dataclasses import replace
from typing import Any

import numpy as np
import zenoh
from pymavlink.dialects.v20 import common as mavlink2

from bridge.frames import (
    body_rates_to_euler_rates,
    frd_to_flu,
    ned_to_enu,
    quaternion_from_ned_euler,
    quaternion_ned_frd_to_euler,
)
from bridge.mavlink_link import MavlinkStream
from controller.scenario import Scenario
from controller.trajectory import PiecewiseLinear, Trajectory
from interfaces.types import AttitudeTarget
from sil.run.lockstep import ControllerCore
from sil.run.messages import MavlinkFrame, VehicleState, message_class
from sil.run.protocol import bundle_payload, event_payload, split_bundle, state_payload
from sil.run.runspec import RunSpec
from sil.run.transport import Keys

__all__ = ["THRUST_MODES", "Pilot", "PilotError", "state_from_telemetry"]

THRUST_MODES = ("thrust", "climb-rate")
_ARDUPILOT, _PX4 = mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA, mavlink2.MAV_AUTOPILOT_PX4
_GUIDED_NOGPS = 20
_PX4_OFFBOARD = 6  # main mode, PX4 custom mode encoding
_CLIMB_RATE_MAX_M_S = 2.5
_LINK_LOST_S = 2.0
_TAKEOFF_TOLERANCE_M = 0.3
_LANDED_CLEARANCE_M = 0.25


class PilotError(RuntimeError):
    """The vehicle cannot be flown (no answer, refused mode or arming)."""


def state_from_telemetry(attitude: Any, local: Any) -> np.ndarray:
    """The simulator state (ENU / FLU, :mod:`interfaces.types`) from ATTITUDE and
    LOCAL_POSITION_NED."""
    q = quaternion_from_ned_euler(attitude.roll, attitude.pitch, attitude.yaw)
    phi, theta, psi = quaternion_ned_frd_to_euler(q)
    omega_flu = frd_to_flu(np.array([attitude.rollspeed, attitude.pitchspeed, attitude.yawspeed]))
    rates = body_rates_to_euler_rates(phi, theta, omega_flu)
    position = ned_to_enu(np.array([local.x, local.y, local.z], dtype=float))
    velocity = ned_to_enu(np.array([local.vx, local.vy, local.vz], dtype=float))
    return np.array([*position, *velocity, phi, theta, psi, *rates], dtype=float)


def _hold(scenario: Scenario, point: np.ndarray) -> Scenario:
    """The scenario with its reference held at ``point`` (the leader's), for take-off / landing."""
    axes = [PiecewiseLinear.from_rows([[0.0, float(v), 0.0]]) for v in point]
    return replace(scenario, trajectory=Trajectory(*axes))


class Pilot:
    """Fly UAV ``uav`` of ``spec`` through the MAVLink vehicle at ``endpoint``.

    Parameters
    ----------
    uav : int
    endpoint : str
        ``tcp:HOST:PORT`` of the vehicle (or ``tcpin:`` to wait for it).
    spec : RunSpec
    session : zenoh.Session
        Connected to ``sil fly``'s hub.
    thrust_mode : {"thrust", "climb-rate"}
    stop : threading.Event
        Set (Ctrl-C) to cut the flight short: the pilot then lands and disarms.
    """

    def __init__(self, uav: int, endpoint: str, spec: RunSpec, session: zenoh.Session,
                 thrust_mode: str, stop: threading.Event,
                 hover_throttle: float | None = None) -> None:
        self.uav, self.spec, self.stop = uav, spec, stop
        self.scenario, self.tuning = spec.scenario(), spec.tuning_object()
        self.period_s = self.tuning.translational_period_s
        self.stream = MavlinkStream(endpoint, uav, mavlink2.MAV_COMP_ID_ONBOARD_COMPUTER)
        self.keys = Keys(spec.run_id)
        self.session = session
        self.publisher = session.declare_publisher(self.keys.controller(uav))
        self.thrust_mode = thrust_mode
        self.hover_throttle = hover_throttle
        self.vehicle_system = 0
        self.autopilot = _ARDUPILOT
        self._attitude: Any = None
        self._local: Any = None
        self._heartbeat: Any = None
        self._last_heard = 0.0
        self._acks: dict[int, int] = {}
        self._neighbours: dict[int, np.ndarray] = {}
        self._lock = threading.Lock()
        self._link_reported_lost = False
        self.events: list[str] = []
        self._subscriber = session.declare_subscriber(self.keys.all_controllers, self._on_bundle)
        self._go = threading.Event()
        self._go_tick = 0

        def on_go(sample: zenoh.Sample) -> None:
            try:
                self._go_tick = int(bytes(sample.payload))
            except ValueError:
                return
            self._go.set()

        self._go_subscriber = session.declare_subscriber(f"{self.keys.root}/go", on_go)
        self._beating = threading.Event()
        self._beat_thread = threading.Thread(target=self._heartbeats, daemon=True)
        self._beat_thread.start()

    # ------------------------------------------------------------------ plumbing
    def _on_bundle(self, sample: zenoh.Sample) -> None:
        try:
            parts = split_bundle(bytes(sample.payload))
        except Exception:  # not a bundle: ignored
            return
        for topic, _, payload in parts:
            if topic.endswith("/state"):
                message = VehicleState.FromString(payload)
                if message.uav != self.uav:
                    with self._lock:
                        self._neighbours[int(message.uav)] = np.array(
                            [message.x, message.y, message.z]
                        )

    def _heartbeats(self) -> None:
        beat = mavlink2.MAVLink_heartbeat_message(
            mavlink2.MAV_TYPE_ONBOARD_CONTROLLER, mavlink2.MAV_AUTOPILOT_INVALID, 0, 0,
            mavlink2.MAV_STATE_ACTIVE, 3,
        )
        while not self._beating.wait(1.0 if self._last_heard else 0.2):
            self.stream.send(beat)

    def _event(self, kind: str, text: str, tick: int = 0) -> None:
        self.events.append(f"{kind}: {text}")
        payload = event_payload(tick * self.period_s, kind, text, self.uav)
        self.publisher.put(bundle_payload([("event", tick, payload)]))

    def _pump(self, timeout_s: float = 0.02) -> bool:
        """Read what arrived; True when a new LOCAL_POSITION_NED came with it."""
        fresh = False
        for message in self.stream.poll(timeout_s):
            sender = message.get_srcSystem()
            if self.vehicle_system and sender != self.vehicle_system:
                self.stream.drops["other_system"] += 1
                continue
            kind = message.get_type()
            if kind == "HEARTBEAT":
                if message.type in (mavlink2.MAV_TYPE_GCS, mavlink2.MAV_TYPE_ONBOARD_CONTROLLER):
                    continue
                if not self.vehicle_system:
                    self.vehicle_system = sender
                    self.autopilot = message.autopilot
                self._heartbeat = message
                self._last_heard = time.monotonic()
            elif kind == "COMMAND_ACK":
                self._acks[int(message.command)] = int(message.result)
            elif kind == "ATTITUDE":
                if _finite(message.roll, message.pitch, message.yaw, message.rollspeed,
                           message.pitchspeed, message.yawspeed):
                    self._attitude = message
                else:
                    self.stream.drops["nan"] += 1
            elif kind == "LOCAL_POSITION_NED":
                if _finite(message.x, message.y, message.z, message.vx, message.vy, message.vz):
                    self._local = message
                    fresh = True
                else:
                    self.stream.drops["nan"] += 1
        self._watch_link()
        return fresh

    def _watch_link(self) -> None:
        if not self._last_heard:
            return
        silent = time.monotonic() - self._last_heard > _LINK_LOST_S
        if silent and not self._link_reported_lost:
            self._link_reported_lost = True
            self._event("link_lost", f"no HEARTBEAT for {_LINK_LOST_S:g} s; reconnecting")
        elif not silent and self._link_reported_lost:
            self._link_reported_lost = False
            self._event("link_back", f"vehicle {self.vehicle_system} heard again")

    def _command(self, command: int, *params: float, timeout_s: float = 5.0) -> int:
        """Send a COMMAND_LONG until it is acknowledged; its result."""
        padded = [*params, *([0.0] * (7 - len(params)))]
        deadline = time.monotonic() + timeout_s
        self._acks.pop(command, None)
        while time.monotonic() < deadline:
            self.stream.send(mavlink2.MAVLink_command_long_message(
                self.vehicle_system, 1, command, 0, *padded))
            end = time.monotonic() + 0.5
            while time.monotonic() < end:
                self._pump(0.05)
                if command in self._acks:
                    return self._acks.pop(command)
        raise PilotError(f"UAV {self.uav}: no COMMAND_ACK for command {command} "
                         f"from vehicle {self.vehicle_system}")

    # ------------------------------------------------------------------ the flight
    def connect(self, timeout_s: float = 30.0) -> None:
        """Wait for the vehicle's heartbeat, ask for telemetry, wait for the first samples."""
        deadline = time.monotonic() + timeout_s
        while not self._heartbeat:
            if time.monotonic() > deadline or self.stop.is_set():
                raise PilotError(f"UAV {self.uav}: no vehicle heartbeat on {self.stream.endpoint}"
                                 f" within {timeout_s:g} s")
            self._pump(0.1)
        interval_us = self.period_s * 1e6
        for msgid in (mavlink2.MAVLINK_MSG_ID_ATTITUDE, mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED):
            self._command(mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL, msgid, interval_us)
        while self._attitude is None or self._local is None:
            if time.monotonic() > deadline or self.stop.is_set():
                raise PilotError(f"UAV {self.uav}: no ATTITUDE / LOCAL_POSITION_NED from the "
                                 "vehicle")
            self._pump(0.1)
        self._event("connected", f"vehicle {self.vehicle_system} on {self.stream.endpoint}")

    def arm_in_guided(self) -> None:
        """Set GUIDED_NOGPS (ArduPilot) or OFFBOARD (PX4), then arm."""
        if self.autopilot == _PX4:
            # PX4 enters OFFBOARD only while setpoints stream (> 2 Hz): one second of level,
            # zero-thrust targets first.
            idle = mavlink2.MAVLink_set_attitude_target_message(
                0, self.vehicle_system, 1, 0, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, 0.0)
            for _ in range(20):
                self.stream.send(idle)
                self._pump(self.period_s)
            mode = (mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, _PX4_OFFBOARD, 0)
        else:
            mode = (mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, _GUIDED_NOGPS)
        if self._command(mavlink2.MAV_CMD_DO_SET_MODE, *mode) != mavlink2.MAV_RESULT_ACCEPTED:
            raise PilotError(f"UAV {self.uav}: the vehicle refused the guided mode")
        if self._command(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 1) != mavlink2.MAV_RESULT_ACCEPTED:
            raise PilotError(f"UAV {self.uav}: the vehicle refused to arm")
        self._event("armed", "GUIDED_NOGPS" if self.autopilot != _PX4 else "OFFBOARD")

    def _core(self, scenario: Scenario) -> ControllerCore:
        core = ControllerCore(self.uav, self.spec.n_uavs, scenario, self.tuning,
                              self.spec.controller, self.spec.solver)  # type: ignore[arg-type]
        core.link.target_system = self.vehicle_system
        if self.thrust_mode == "climb-rate":
            core.target_map = self._climb_rate
        elif self.hover_throttle is not None:
            core.target_map = self._hover_scaled
        return core

    def _hover_scaled(self, target: AttitudeTarget, state: np.ndarray) -> AttitudeTarget:
        """True thrust on an autopilot whose hover throttle is known: ``U1 / (m g) * hover``."""
        hover_n = self.scenario.nominal.hover_thrust_n
        field = min(1.0, max(0.0, target.thrust_n / hover_n * self.hover_throttle))
        return replace(target, thrust_n=field * target.max_thrust_n)

    def _climb_rate(self, target: AttitudeTarget, state: np.ndarray) -> AttitudeTarget:
        m, g = self.scenario.nominal.mass_kg, self.scenario.nominal.g
        accel = target.thrust_n * math.cos(target.roll_rad) * math.cos(target.pitch_rad) / m - g
        climb = float(state[5]) + accel * self.period_s
        field = 0.5 + 0.5 * max(-1.0, min(1.0, climb / _CLIMB_RATE_MAX_M_S))
        return replace(target, thrust_n=field * target.max_thrust_n)

    def _fly_phase(self, core: ControllerCore, ticks: int | None, tick_offset: int,
                   done: Any = None) -> int:
        """Track ``core``'s reference; returns the ticks flown.  ``done(k, state)`` may end it."""
        start_ms: int | None = None
        k_last = -1
        while True:
            if not self._pump(0.05):
                if self.stop.is_set() and done is None:
                    return k_last + 1
                continue
            local, attitude = self._local, self._attitude
            if start_ms is None:
                start_ms = local.time_boot_ms
            k = round((local.time_boot_ms - start_ms) / (self.period_s * 1000.0))
            if k <= k_last:
                continue
            if ticks is not None and k >= ticks:
                return k_last + 1
            state = state_from_telemetry(attitude, local)
            with self._lock:
                others = dict(self._neighbours)
            states = {j: np.concatenate([others.get(j, state[:3]), np.zeros(9)])
                      for j in core.sources}
            states[self.uav] = state
            publications = core.on_tick(k, states)
            frame_payload = publications[-1].payload
            self.stream.write(bytes(MavlinkFrame.FromString(frame_payload).frame))
            tick = tick_offset + k
            parts = [(f"uav/{self.uav}/state", tick,
                      state_payload(tick, tick * self.period_s, self.uav, state, False))]
            parts += [(pub.topic, tick, _retick(pub.topic, pub.payload, tick))
                      for pub in publications]
            self.publisher.put(bundle_payload(parts))
            k_last = k
            if done is not None and done(k, state):
                return k + 1
            if self.stop.is_set() and done is None:
                return k + 1

    def fly(self) -> dict[str, Any]:
        """The whole sequence; returns what happened (ticks per phase, drops)."""
        graph = self.scenario.formation(self.spec.n_uavs)
        offset = graph.reference_offset(self.uav - 1)
        start = self.scenario.trajectory.sample(0.0).position_m
        self.connect()
        self.arm_in_guided()
        takeoff_core = self._core(_hold(self.scenario, start))

        ready = False

        def at_start(k: int, state: np.ndarray) -> bool:
            # Hold the start point until every pilot is there: sil fly then says "go", and all
            # begin the scenario together (their neighbours' references are of the same time).
            nonlocal ready
            near = np.linalg.norm(state[:3] - (start + offset)) < _TAKEOFF_TOLERANCE_M
            if not ready and ((k * self.period_s >= 0.5 and near
                               and np.linalg.norm(state[3:6]) < 0.3) or k * self.period_s > 20.0):
                ready = True
                self._event("ready", "at the start point", k)
            return self._go.is_set() or self.stop.is_set()

        self._event("takeoff", f"to the start point {np.round(start + offset, 3).tolist()}")
        takeoff = self._fly_phase(takeoff_core, None, 0, at_start)
        # Every pilot's scenario starts at the same log tick, given with "go".
        base = max(self._go_tick, takeoff)
        n = round((self.spec.duration_s or self.scenario.duration_s) / self.period_s)
        self._event("flying", f"the scenario, {n} ticks", base)
        flown = self._fly_phase(self._core(self.scenario), n, base) if not self.stop.is_set() \
            else 0
        land_point = self.scenario.trajectory.sample(flown * self.period_s).position_m.copy()
        ground = float(self.scenario.initial_positions(self.spec.n_uavs)[self.uav - 1, 2])
        land_point[2] = ground - offset[2]
        self._event("landing", "descending to the ground", base + flown)

        def landed(k: int, state: np.ndarray) -> bool:
            return (state[2] - ground < _LANDED_CLEARANCE_M and abs(state[5]) < 0.3) \
                or k * self.period_s > 30.0

        self.stop.clear()  # a Ctrl-C ends the flight, not the landing
        landing = self._fly_phase(self._core(_hold(self.scenario, land_point)), None,
                                  base + flown, landed)
        result = self._command(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, 0)
        self._event("disarmed" if result == mavlink2.MAV_RESULT_ACCEPTED else "disarm_refused",
                    f"after landing (result {result})", base + flown + landing)
        return {"takeoff_ticks": takeoff, "flight_ticks": flown, "landing_ticks": landing,
                "drops": dict(self.stream.drops), "connects": self.stream.connects}

    def close(self) -> None:
        """Stop the heartbeats, close the link and the Zenoh declarations."""
        self._beating.set()
        self._beat_thread.join(timeout=2.0)
        self._subscriber.undeclare()
        self._go_subscriber.undeclare()
        self.publisher.undeclare()
        self.stream.close()


def _finite(*values: float) -> bool:
    return all(math.isfinite(v) for v in values)


def _retick(topic: str, payload: bytes, tick: int) -> bytes:
    """The payload with its ``tick`` field set to the log's tick (phases count from 0)."""
    leaf = topic.rsplit("/", 1)[1]
    name = {"diag": "ControllerDiagnostics", "timing": "Timing", "heartbeat": "Heartbeat",
            "attitude_target": "MavlinkFrame"}[leaf]
    message = message_class(name).FromString(payload)
    message.tick = tick
    return message.SerializeToString(deterministic=True)
