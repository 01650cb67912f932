"""Our simulated UAVs as MAVLink vehicles (``sil world --mavlink``), ArduCopter-like.

UAV ``i`` listens on its own TCP endpoint, laid out like ArduPilot SITL instances
(``tcp:127.0.0.1:5760 + 10 (i - 1)``), as system ``i``, component 1.  It

- streams HEARTBEAT and SYS_STATUS at 1 Hz and ATTITUDE, ATTITUDE_QUATERNION,
  LOCAL_POSITION_NED, GLOBAL_POSITION_INT, ATTITUDE_TARGET at 10 Hz by default, each changeable
  with MAV_CMD_SET_MESSAGE_INTERVAL;
- accepts COMMAND_LONG MAV_CMD_COMPONENT_ARM_DISARM (disarming only once its land detector has
  declared the landing, or when forced with 21196, as ArduPilot) and MAV_CMD_DO_SET_MODE, and
  SET_MODE; answers MAV_CMD_REQUEST_MESSAGE for HOME_POSITION and GPS_GLOBAL_ORIGIN; answers
  every COMMAND_LONG with a COMMAND_ACK;
- serves its parameters over the parameter protocol (PARAM_REQUEST_READ, PARAM_REQUEST_LIST,
  PARAM_SET, answered with PARAM_VALUE), with ArduCopter's names and defaults: GUID_OPTIONS,
  MOT_THST_HOVER, WPNAV_SPEED_UP, WPNAV_SPEED_DN, ATC_ANGLE_BOOST, LAND_SPEED, ...; what they
  mean for the thrust field, LAND mode and the land detector is the world's
  (:mod:`sil.simulation.autopilot`);
- streams EXTENDED_SYS_STATE (landed state) with the telemetry;
- accepts SET_ATTITUDE_TARGET in GUIDED (4) or GUIDED_NOGPS (20) while armed, with ArduPilot's
  rules: the quaternion must be unit length within 1e-3, "ignore throttle" is refused, every
  field must be finite.  No command for ``command_timeout_s`` (ArduPilot's GUID_TIMEOUT, 3 s)
  and the vehicle levels itself and holds its altitude (the world's failsafe, flown by
  :mod:`sil.simulation.autopilot` with a climb rate of 0, as ArduCopter).

Refused or malformed input is dropped and counted per reason (:attr:`VehicleLink.drops`), never
raised.  The endpoint serves several clients at once, as ArduPilot answers every ground station
on its links (:class:`bridge.mavlink_link.MavlinkStream`): telemetry goes to all of them, the
answer to a request to whoever asked.  Without a signing key any client on the port may command
the vehicle, as any ground station on an unsigned ArduPilot link may; one rule is ours: a
vehicle in the air is force-disarmed only by its pilot (the client that armed it, or that flies
it since that client went away) while the pilot's connection is open; another client's forced
disarm is denied (``force_disarm_not_pilot``) and the pilot's connection is never given to a
newcomer.  With a key (``signing_key``) only messages signed with it are taken (the others are
counted: ``unsigned``, ``bad_signature``, ``stale_timestamp``), everything sent is signed, and
any client holding the key may force-disarm, as on a signed ArduPilot.  The key is the
operator's (a key file); SETUP_SIGNING is refused (``setup_signing``).  A disarmed vehicle's
motors stop and the ground holds it.  A vehicle that crashed (the world's verdict:
:meth:`VehicleLink.set_crashed`) says so as ArduCopter does (STATUSTEXT "Crash: Disarming"),
is disarmed, reports MAV_STATE_CRITICAL and refuses to arm again.
"""

from __future__ import annotations

import math
import threading
from collections import Counter
from collections.abc import Callable
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from bridge.gcs import Home, attitude_target_message, state_messages, status_messages
from bridge.mavlink_link import MavlinkStream, parse_endpoint
from interfaces.ardupilot import GUIDED_MODES, LAND, STABILIZE

__all__ = ["GUIDED_MODES", "VehicleLink", "unknown_params_text", "vehicle_endpoint"]

_FORCE_DISARM = 21196.0
_THROTTLE_IGNORE = mavlink2.ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE
_ATTITUDE_IGNORE = mavlink2.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE
_PARAM_REAL32 = mavlink2.MAV_PARAM_TYPE_REAL32
#: Names of unknown parameters told apart in :attr:`VehicleLink.unknown_params`.
_UNKNOWN_NAMES_KEPT = 32
_INTEGER_PARAMS = {"GUID_OPTIONS": mavlink2.MAV_PARAM_TYPE_INT32,
                   "ATC_ANGLE_BOOST": mavlink2.MAV_PARAM_TYPE_INT8,
                   "ARMING_CHECK": mavlink2.MAV_PARAM_TYPE_INT32,
                   "DISARM_DELAY": mavlink2.MAV_PARAM_TYPE_INT8,
                   "LAND_SPEED": mavlink2.MAV_PARAM_TYPE_INT16}
#: message id -> default interval [s]
_STREAMS = {
    mavlink2.MAVLINK_MSG_ID_HEARTBEAT: 1.0,
    mavlink2.MAVLINK_MSG_ID_SYS_STATUS: 1.0,
    mavlink2.MAVLINK_MSG_ID_ATTITUDE: 0.1,
    mavlink2.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: 0.1,
    mavlink2.MAVLINK_MSG_ID_LOCAL_POSITION_NED: 0.1,
    mavlink2.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: 0.1,
    mavlink2.MAVLINK_MSG_ID_ATTITUDE_TARGET: 0.1,
    mavlink2.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: 0.1,
}


def vehicle_endpoint(base: str, uav: int) -> str:
    """UAV ``uav``'s endpoint: ``tcpin:HOST:PORT + 10 (uav - 1)`` from ``tcp:HOST:PORT``.

    Raises
    ------
    bridge.mavlink_link.LinkError
        ``base`` is not ``tcp:HOST:PORT``.
    """
    _, host, port = parse_endpoint(base, ("tcp",))
    return f"tcpin:{host}:{port + 10 * (uav - 1)}"


class VehicleLink:
    """UAV ``uav`` as a MAVLink vehicle on ``endpoint`` (``tcpin:HOST:PORT``).

    Parameters
    ----------
    uav : int
    endpoint : str
    period_s : float
        The TS period: telemetry intervals are whole numbers of it.
    on_arm : callable
        ``on_arm(uav, armed)``, from the link's thread.
    on_command : callable
        ``on_command(uav, frame_bytes)`` for every accepted SET_ATTITUDE_TARGET.
    home : Home
        Where the world's origin is on Earth.
    parameters : dict, optional
        Its parameters and their initial values (name -> value).
    origin_m : array of shape (3,), optional
        Where the vehicle's local frame (its EKF origin, and home) is in the world's frame (ENU)
        [m]: its telemetry is relative to it, as a real vehicle's is to where it booted
        (default: the world's origin).
    signing_key : bytes, optional
        The MAVLink 2 signing key (32 bytes, :func:`bridge.signing.read_key_file`): only
        messages signed with it are taken, and everything sent is signed.
    """

    def __init__(
        self,
        uav: int,
        endpoint: str,
        period_s: float,
        on_arm: Callable[[int, bool], None],
        on_command: Callable[[int, bytes], None],
        home: Home | None = None,
        parameters: dict[str, float] | None = None,
        origin_m: np.ndarray | None = None,
        signing_key: bytes | None = None,
    ) -> None:
        self.uav, self.period_s = uav, period_s
        self.origin_m = np.zeros(3) if origin_m is None else np.asarray(origin_m, dtype=float)
        east, north, up = (float(v) for v in self.origin_m)
        #: The local frame's origin on Earth (GPS_GLOBAL_ORIGIN, HOME_POSITION).
        self.home = (home or Home()).moved(north, east, up)
        self.stream = MavlinkStream(endpoint, uav, 1, signing_key=signing_key)
        self.drops = self.stream.drops
        self.armed, self.mode = False, STABILIZE
        #: The client flying the vehicle (its connection's number): the one that armed it, or,
        #: once that one is gone, the next whose SET_ATTITUDE_TARGET it flies.  None disarmed.
        self.pilot: int | None = None
        #: Whether the world's land detector says the vehicle is landed (disarm allowed).
        self.landed = True
        #: Why the vehicle crashed ("" while it flies): it stays disarmed.
        self.crashed = ""
        #: Its parameters (the world reads them every tick).
        self.params: dict[str, float] = dict(parameters or {})
        #: Requests (read or set) naming a parameter it does not have, per name: not a fault of
        #: the link (a pilot asks an ArduCopter's settings; ArduCopter stays silent the same way).
        self.unknown_params: Counter[str] = Counter()
        self._on_arm, self._on_command = on_arm, on_command
        self._every = {msgid: self._ticks(interval) for msgid, interval in _STREAMS.items()}
        self._last_frame: bytes | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._serve, name=f"vehicle-{uav}", daemon=True)
        self._thread.start()

    def _ticks(self, interval_s: float) -> int:
        return max(1, round(interval_s / self.period_s))

    # ------------------------------------------------------------------ incoming
    def _serve(self) -> None:
        while not self._stop.is_set():
            for peer, message in self.stream.poll_from(0.05):
                try:
                    self._handle(peer, message)
                except Exception:  # a message we cannot make sense of: dropped
                    self.drops["malformed"] += 1

    def _for_me(self, message: Any) -> bool:
        target = getattr(message, "target_system", None)
        if target is None or target in (0, self.uav):
            return True
        self.drops["other_system"] += 1
        return False

    def _handle(self, peer: int, message: Any) -> None:
        kind = message.get_type()
        if kind == "HEARTBEAT" or kind.startswith("UNKNOWN") or not self._for_me(message):
            return
        if kind == "COMMAND_LONG":
            self._command_long(peer, message)
        elif kind == "SET_MODE":
            self.mode = int(message.custom_mode)
        elif kind == "SET_ATTITUDE_TARGET":
            self._attitude_target(peer, message)
        elif kind == "PARAM_REQUEST_READ":
            self._param_read(peer, message)
        elif kind == "PARAM_REQUEST_LIST":
            for name in sorted(self.params):
                self._send_param(name, peer)
        elif kind == "PARAM_SET":
            self._param_set(message)
        elif kind == "SETUP_SIGNING":
            # The key is the operator's, from a file; a client on the port cannot set one (and
            # lock the others out), nor remove it.  ArduPilot refuses it while armed.
            self.drops["setup_signing"] += 1

    # ------------------------------------------------------------------ parameters
    def _param_name(self, raw: Any) -> str:
        name = raw.decode(errors="replace") if isinstance(raw, bytes) else str(raw)
        return name.split("\x00", 1)[0]

    def _unknown_param(self, name: str) -> None:
        """Count a request for a parameter this vehicle does not have (at most
        :data:`_UNKNOWN_NAMES_KEPT` names are told apart: a client choosing names cannot grow
        the count without bound)."""
        if name not in self.unknown_params and len(self.unknown_params) >= _UNKNOWN_NAMES_KEPT:
            name = "others"
        self.unknown_params[name] += 1

    def _send_param(self, name: str, to: int | None = None) -> None:
        """PARAM_VALUE of ``name`` to client ``to`` (its request), or to every client (a change:
        ArduPilot tells every ground station)."""
        names = sorted(self.params)
        self.stream.send(mavlink2.MAVLink_param_value_message(
            name.encode(), float(self.params[name]), _INTEGER_PARAMS.get(name, _PARAM_REAL32),
            len(names), names.index(name)), to)

    def _param_read(self, peer: int, m: Any) -> None:
        names = sorted(self.params)
        name = self._param_name(m.param_id)
        if m.param_index >= 0:
            if m.param_index >= len(names):
                self._unknown_param(f"#{m.param_index}")
                return
            name = names[m.param_index]
        if name not in self.params:
            self._unknown_param(name)  # ArduPilot stays silent too
            return
        self._send_param(name, peer)

    def _param_set(self, m: Any) -> None:
        name = self._param_name(m.param_id)
        if name not in self.params:
            self._unknown_param(name)
            return
        if not math.isfinite(m.param_value):
            self.drops["nan"] += 1
            return
        value = float(m.param_value)
        self.params[name] = float(round(value)) if name in _INTEGER_PARAMS else value
        self._send_param(name)

    def _command_long(self, peer: int, m: Any) -> None:
        accepted, denied = mavlink2.MAV_RESULT_ACCEPTED, mavlink2.MAV_RESULT_DENIED

        def ack(result: int) -> None:
            self.stream.send(mavlink2.MAVLink_command_ack_message(m.command, result), peer)

        if not all(math.isfinite(v) for v in (m.param1, m.param2, m.param3, m.param4, m.param5,
                                               m.param6, m.param7)):
            ack(denied)
            return
        if m.command == mavlink2.MAV_CMD_COMPONENT_ARM_DISARM:
            ack(self._arm_disarm(peer, m.param1 > 0.5, m.param2 == _FORCE_DISARM))
        elif m.command == mavlink2.MAV_CMD_DO_SET_MODE:
            self.mode = int(m.param2)
            ack(accepted)
        elif m.command == mavlink2.MAV_CMD_SET_MESSAGE_INTERVAL:
            msgid, interval_us = int(m.param1), m.param2
            if msgid not in _STREAMS:
                ack(denied)
                return
            if interval_us < 0:
                self._every[msgid] = 0  # disabled
            elif interval_us == 0:
                self._every[msgid] = self._ticks(_STREAMS[msgid])
            else:
                self._every[msgid] = self._ticks(interval_us / 1e6)
            ack(accepted)
        elif m.command == mavlink2.MAV_CMD_REQUEST_MESSAGE:
            messages = {mavlink2.MAVLINK_MSG_ID_HOME_POSITION: self._home_position,
                        mavlink2.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN: self._origin}
            make = messages.get(int(m.param1))
            if make is None:
                ack(denied)
                return
            ack(accepted)
            self.stream.send(make(), peer)
        else:
            ack(mavlink2.MAV_RESULT_UNSUPPORTED)

    def _arm_disarm(self, peer: int, arm: bool, forced: bool) -> int:
        """MAV_CMD_COMPONENT_ARM_DISARM from client ``peer``: its MAV_RESULT.

        ArduPilot's rules: a crashed vehicle does not arm again, a disarm in the air needs the
        force (21196).  Ours, without a key: a forced disarm in the air comes from the pilot, or
        from anyone once the pilot's connection is gone (any client may still switch to LAND).
        What it answers is what the world does: an arm sent before the world's first tick is
        kept by the world and flown from that tick on.
        """
        if arm and self.crashed:
            return mavlink2.MAV_RESULT_FAILED  # out of the flight for good
        if not arm and self.armed and not self.landed:
            if not forced:
                return mavlink2.MAV_RESULT_FAILED  # ArduPilot: not landed
            pilot = self.pilot
            if self.stream.signing is None and pilot is not None and pilot != peer \
                    and self.stream.is_attached(pilot):
                self.drops["force_disarm_not_pilot"] += 1
                return mavlink2.MAV_RESULT_DENIED
        if arm and not self.armed:
            self._fly_by(peer)
        elif not arm:
            self._fly_by(None)
        if arm != self.armed:
            self.armed = arm
            self._on_arm(self.uav, arm)
        return mavlink2.MAV_RESULT_ACCEPTED

    def _fly_by(self, peer: int | None) -> None:
        """Client ``peer`` is the vehicle's pilot now (None: nobody's, disarmed)."""
        self.pilot = peer
        self.stream.protected = peer

    def _origin(self) -> Any:
        home = self.home
        return mavlink2.MAVLink_gps_global_origin_message(
            round(home.lat_deg * 1e7), round(home.lon_deg * 1e7), round(home.alt_m * 1000.0), 0)

    def _home_position(self) -> Any:
        home = self.home
        return mavlink2.MAVLink_home_position_message(
            round(home.lat_deg * 1e7), round(home.lon_deg * 1e7), round(home.alt_m * 1000.0),
            0.0, 0.0, 0.0, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0)

    def set_disarmed(self) -> None:
        """The vehicle disarmed itself (landed in LAND mode)."""
        self.armed = False
        self._fly_by(None)

    def set_crashed(self, reason: str) -> None:
        """The world took the vehicle out of the flight (``reason``): disarmed for good, and
        said to the peer as ArduCopter's crash check says it (from the world's thread)."""
        self.crashed, self.armed = reason, False
        self._fly_by(None)
        if self.stream.connected:
            text = f"Crash: Disarming: {reason}"[:50].encode()
            self.stream.send(mavlink2.MAVLink_statustext_message(
                mavlink2.MAV_SEVERITY_EMERGENCY, text))

    def _attitude_target(self, peer: int, m: Any) -> None:
        values = [*m.q, m.body_roll_rate, m.body_pitch_rate, m.body_yaw_rate, m.thrust]
        if not all(math.isfinite(v) for v in values):
            self.drops["nan"] += 1
        elif abs(math.sqrt(sum(v * v for v in m.q)) - 1.0) > 1e-3:
            self.drops["bad_quaternion"] += 1
        elif m.type_mask & (_THROTTLE_IGNORE | _ATTITUDE_IGNORE):
            self.drops["throttle_ignored" if m.type_mask & _THROTTLE_IGNORE
                       else "attitude_ignored"] += 1
        elif not self.armed:
            self.drops["disarmed"] += 1
        elif self.mode not in GUIDED_MODES:
            self.drops["not_guided"] += 1
        else:
            pilot = self.pilot
            if pilot is None or (pilot != peer and not self.stream.is_attached(pilot)):
                self._fly_by(peer)  # its pilot went away: whoever flies it now is
            frame = bytes(m.get_msgbuf())
            self._last_frame = frame
            self._on_command(self.uav, frame)

    # ------------------------------------------------------------------ outgoing
    def send_tick(self, tick: int, time_s: float, state: np.ndarray, failsafe: bool) -> None:
        """The telemetry due at ``tick`` (from the world's thread)."""
        if not self.stream.connected:
            return
        boot_ms = round(time_s * 1000.0) & 0xFFFFFFFF
        due = {msgid for msgid, every in self._every.items() if every and tick % every == 0}
        out: list[Any] = []
        if due & {mavlink2.MAVLINK_MSG_ID_HEARTBEAT, mavlink2.MAVLINK_MSG_ID_SYS_STATUS}:
            critical = failsafe or bool(self.crashed)
            out += [m for m in status_messages(critical, self.armed, self.mode) if m.id in due]
        if due - {mavlink2.MAVLINK_MSG_ID_HEARTBEAT, mavlink2.MAVLINK_MSG_ID_SYS_STATUS}:
            local = np.concatenate([state[:3] - self.origin_m, state[3:]])
            out += [m for m in state_messages(boot_ms, local, self.home) if m.id in due]
            if mavlink2.MAVLINK_MSG_ID_ATTITUDE_TARGET in due and self._last_frame is not None:
                target = attitude_target_message(boot_ms, self._last_frame)
                if target is not None:
                    out.append(target)
            if mavlink2.MAVLINK_MSG_ID_EXTENDED_SYS_STATE in due:
                out.append(mavlink2.MAVLink_extended_sys_state_message(
                    mavlink2.MAV_VTOL_STATE_MC, self._landed_state()))
        for message in out:
            self.stream.send(message)

    def _landed_state(self) -> int:
        if not self.armed or self.landed:
            return mavlink2.MAV_LANDED_STATE_ON_GROUND
        if self.mode == LAND:
            return mavlink2.MAV_LANDED_STATE_LANDING
        return mavlink2.MAV_LANDED_STATE_IN_AIR

    def close(self) -> None:
        """Stop serving and close the endpoint."""
        self._stop.set()
        self._thread.join(timeout=2.0)
        self.stream.close()


def unknown_params_text(counts: Counter[str]) -> str:
    """What :attr:`VehicleLink.unknown_params` means, in one line for the operator."""
    names = ", ".join(f"{name} {n}" for name, n in sorted(counts.items()))
    return (f"was asked for parameters it does not have: {names} (not a fault: a pilot reads an "
            "ArduCopter's settings, and like ArduCopter this vehicle stays silent; the pilot "
            "then uses its defaults)")
