"""Every simulated UAV as a MAVLink system of its own on ground-station links.

System id = UAV id, component 1 (the autopilot).  Each UAV sends, on every link:

==========================  ===============  =================================================
message                     rate             content
==========================  ===============  =================================================
HEARTBEAT                   1 Hz             MAV_TYPE_QUADROTOR, ArduPilot autopilot, armed,
                                             custom mode 4 (GUIDED); MAV_STATE_CRITICAL in
                                             failsafe
SYS_STATUS                  1 Hz             sensors present and healthy, a full battery
ATTITUDE                    ``rate_hz``      roll, pitch, yaw of FRD in NED, body rates (FRD)
ATTITUDE_QUATERNION         ``rate_hz``      the same as a quaternion
LOCAL_POSITION_NED          ``rate_hz``      position and velocity, local NED from the origin
GLOBAL_POSITION_INT         ``rate_hz``      the same from the home position (flat earth)
ATTITUDE_TARGET             ``rate_hz``      the last SET_ATTITUDE_TARGET the UAV received
==========================  ===============  =================================================

``time_boot_ms`` is the simulation time.  Frames are converted in :mod:`bridge.frames` only.

The stream is telemetry only: what ground stations send is read (``udpin`` learns from it where
to send) and otherwise ignored.  With a signing key (:mod:`bridge.signing`) every message is
signed, and what ground stations send is checked: unsigned or wrongly signed messages are
counted (:attr:`GcsTelemetry.drops`), and a ``udpin`` endpoint streams only to the senders of
correctly signed ones (without a key, to every address that sent it anything).  ``tcp`` and
``tcpin`` endpoints are :class:`bridge.mavlink_link.MavlinkStream` ends: a ``tcpin`` endpoint
serves several ground stations at once.
"""

from __future__ import annotations

import contextlib
import math
import time
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink2

from bridge.frames import (
    enu_to_ned,
    euler_rates_to_body_rates,
    euler_to_quaternion_ned_frd,
    flu_to_frd,
    ned_euler_from_quaternion,
)
from bridge.geodetic import displaced
from bridge.mavlink_link import LinkError, MavlinkStream, new_parser, pack, parse_endpoint
from bridge.signing import Signing
from interfaces.ardupilot import GUIDED, GUIDED_MODES

__all__ = [
    "GcsError",
    "GcsTelemetry",
    "Home",
    "attitude_target_message",
    "state_messages",
    "status_messages",
]

#: ArduCopter's GUIDED custom mode: what a GCS shows for a vehicle flown by a companion.
_AUTOPILOT_COMPONENT = 1
_SENSORS = (
    mavlink2.MAV_SYS_STATUS_SENSOR_3D_GYRO | mavlink2.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | mavlink2.MAV_SYS_STATUS_SENSOR_3D_MAG | mavlink2.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
    | mavlink2.MAV_SYS_STATUS_SENSOR_GPS | mavlink2.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
    | mavlink2.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
    | mavlink2.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
)


class GcsError(ValueError):
    """A ground-station endpoint that cannot be opened."""


@dataclass(frozen=True)
class Home:
    """Where the local origin is on Earth (default: PX4 SITL's home in Zurich)."""

    lat_deg: float = 47.397742
    lon_deg: float = 8.545594
    alt_m: float = 488.0

    @classmethod
    def parse(cls, text: str) -> Home:
        """``"LAT,LON,ALT"`` in degrees and metres (AMSL)."""
        try:
            lat, lon, alt = (float(v) for v in text.split(","))
        except ValueError:
            raise GcsError(f"home must be LAT,LON,ALT (degrees, metres), got {text!r}") from None
        if not (-90.0 < lat < 90.0 and -180.0 <= lon <= 180.0 and math.isfinite(alt)):
            raise GcsError(f"home {text!r} is not on Earth")
        return cls(lat, lon, alt)

    def lat_lon(self, north_m: float, east_m: float) -> tuple[float, float]:
        """Latitude and longitude [deg] of a local NED offset (ArduPilot's flat earth,
        :mod:`bridge.geodetic`)."""
        return displaced(self.lat_deg, self.lon_deg, north_m, east_m)

    def moved(self, north_m: float, east_m: float, up_m: float = 0.0) -> Home:
        """The point ``north_m``, ``east_m``, ``up_m`` from this one."""
        return Home(*self.lat_lon(north_m, east_m), self.alt_m + up_m)


class GcsTelemetry:
    """MAVLink telemetry of N simulated UAVs to one or more ground-station endpoints.

    Parameters
    ----------
    endpoints : sequence of str
        pymavlink connection strings: ``udpout:HOST:PORT``, ``udpin:HOST:PORT``,
        ``tcp:HOST:PORT``, ``tcpin:HOST:PORT``.
    n_uavs : int
    period_s : float
        The TS period (one tick).
    rate_hz : float
        Rate of the attitude and position messages (at most one per tick).
    home : Home
    signing_key : bytes, optional
        The MAVLink 2 signing key (32 bytes, :func:`bridge.signing.read_key_file`).

    Raises
    ------
    GcsError
        An endpoint that pymavlink cannot open.
    """

    def __init__(self, endpoints: Sequence[str], n_uavs: int, period_s: float,
                 rate_hz: float = 10.0, home: Home | None = None,
                 signing_key: bytes | None = None) -> None:
        self.home = home or Home()
        self.signing = Signing(signing_key) if signing_key is not None else None
        self.links: list[Any] = []
        self._drops: Counter[str] = Counter()
        self._parsers: dict[int, Any] = {}  # id(link) -> its byte stream's parser (udpout)
        for endpoint in endpoints:
            try:
                kind, _, _ = parse_endpoint(endpoint, ("udpout", "udpin", "tcp", "tcpin"))
            except LinkError as exc:
                self.close()
                raise GcsError(f"GCS endpoint: {exc}") from None
            try:
                if kind in ("tcp", "tcpin"):
                    link: Any = MavlinkStream(endpoint, 0, 0, signing_key=signing_key)
                else:
                    link = mavutil.mavlink_connection(endpoint)
            except Exception as exc:  # socket errors, bad host names
                self.close()
                raise GcsError(f"cannot open GCS endpoint {endpoint!r}: {exc}") from None
            self.links.append(link)
        self._mav = [
            mavlink2.MAVLink(None, srcSystem=uav, srcComponent=_AUTOPILOT_COMPONENT)
            for uav in range(1, n_uavs + 1)
        ]
        self._every = max(1, round(1.0 / (rate_hz * period_s)))
        self._heartbeat_every = max(1, round(1.0 / period_s))

    def send(self, tick: int, time_s: float, states: np.ndarray, failsafe: Sequence[bool],
             targets: Sequence[bytes | None]) -> None:
        """The messages due at ``tick`` for every UAV.

        Parameters
        ----------
        states : ndarray of shape (n, 12)
            Simulator states (ENU / FLU, :mod:`interfaces.types`).
        failsafe : sequence of bool
        targets : sequence of bytes or None
            Each UAV's last SET_ATTITUDE_TARGET frame (for ATTITUDE_TARGET).
        """
        boot_ms = round(time_s * 1000.0) & 0xFFFFFFFF
        self._listen()
        for i, mav in enumerate(self._mav):
            out: list[object] = []
            if tick % self._heartbeat_every == 0:
                out += status_messages(failsafe[i])
            if tick % self._every == 0:
                out += state_messages(boot_ms, states[i], self.home)
                frame = targets[i] if i < len(targets) else None
                if frame is not None:
                    target = attitude_target_message(boot_ms, frame)
                    if target is not None:
                        out.append(target)
            for message in out:
                data = pack(message, mav, self.signing)
                for link in self.links:
                    with contextlib.suppress(OSError):  # a GCS that went away: the run goes on
                        link.write(data)

    @property
    def drops(self) -> Counter[str]:
        """What ground stations sent that was refused, by reason (with a key: ``unsigned``,
        ``bad_signature``, ``stale_timestamp``; ``bad_data``, ``connection_refused`` ...)."""
        total = Counter(self._drops)
        for link in self.links:
            if isinstance(link, MavlinkStream):
                total.update(link.drops)
        return total

    def _listen(self) -> None:
        """Read (and ignore) what ground stations sent: ``udpin`` learns where to send from it,
        ``tcpin`` accepts its connections so; with a key, what is not signed with it is
        counted, and teaches ``udpin`` nothing."""
        for link in self.links:
            if isinstance(link, MavlinkStream):
                link.poll(0.0)
                continue
            for _ in range(100):
                try:
                    if not self._receive(link):
                        break
                except OSError:
                    break

    def _receive(self, link: Any) -> bool:
        """One datagram from a UDP ``link``; whether there was one."""
        if self.signing is None:
            return bool(link.recv())
        if not link.udp_server:  # udpout: the ground station's address is ours to know
            data = link.recv()
            if data:
                parser = self._parsers.setdefault(id(link), new_parser())
                self._signed(parser.parse_buffer(data) or [])
            return bool(data)
        try:
            data, sender = link.port.recvfrom(65535)
        except (BlockingIOError, InterruptedError):
            return False
        if self._signed(new_parser().parse_buffer(data) or []):  # a datagram: whole frames
            link.clients.add(sender)  # where pymavlink's udpin sends
            link.clients_last_alive[sender] = time.time()
        return True

    def _signed(self, messages: list[Any]) -> bool:
        """Check ``messages`` with the key, counting the refused; whether one was accepted."""
        assert self.signing is not None
        accepted = False
        for message in messages:
            refused = "bad_data" if message.get_type() == "BAD_DATA" \
                else self.signing.check(message)
            if refused:
                self._drops[refused] += 1
            else:
                accepted = True
        return accepted

    def close(self) -> None:
        """Close every link."""
        for link in self.links:
            with contextlib.suppress(OSError):
                link.close()
        self.links = []


def status_messages(failsafe: bool, armed: bool = True, custom_mode: int = GUIDED
                    ) -> list[object]:
    """HEARTBEAT (quadrotor, ArduPilot, the mode and armed state) and SYS_STATUS."""
    base = (mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink2.MAV_MODE_FLAG_STABILIZE_ENABLED
            | (mavlink2.MAV_MODE_FLAG_GUIDED_ENABLED if custom_mode in GUIDED_MODES else 0)
            | (mavlink2.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0))
    if failsafe:
        state = mavlink2.MAV_STATE_CRITICAL
    else:
        state = mavlink2.MAV_STATE_ACTIVE if armed else mavlink2.MAV_STATE_STANDBY
    return [
        mavlink2.MAVLink_heartbeat_message(
            mavlink2.MAV_TYPE_QUADROTOR, mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA, base,
            custom_mode, state, 3,
        ),
        mavlink2.MAVLink_sys_status_message(
            _SENSORS, _SENSORS, _SENSORS, 100, 12600, -1, 100, 0, 0, 0, 0, 0, 0,
        ),
    ]


def state_messages(boot_ms: int, state: np.ndarray, home: Home) -> list[object]:
    """ATTITUDE, ATTITUDE_QUATERNION, LOCAL_POSITION_NED and GLOBAL_POSITION_INT of a state."""
    phi, theta, psi = (float(v) for v in state[6:9])
    q = euler_to_quaternion_ned_frd(phi, theta, psi)
    roll, pitch, yaw = ned_euler_from_quaternion(q)
    p, q_rate, r = (float(v) for v in flu_to_frd(
        euler_rates_to_body_rates(phi, theta, state[9:12])
    ))
    north, east, down = (float(v) for v in enu_to_ned(np.asarray(state[0:3], dtype=float)))
    vn, ve, vd = (float(v) for v in enu_to_ned(np.asarray(state[3:6], dtype=float)))
    lat, lon = home.lat_lon(north, east)
    heading = round(math.degrees(yaw) % 360.0 * 100.0) % 36000
    return [
        mavlink2.MAVLink_attitude_message(boot_ms, roll, pitch, yaw, p, q_rate, r),
        mavlink2.MAVLink_attitude_quaternion_message(
            boot_ms, *(float(v) for v in q), p, q_rate, r, [1.0, 0.0, 0.0, 0.0]
        ),
        mavlink2.MAVLink_local_position_ned_message(boot_ms, north, east, down, vn, ve, vd),
        mavlink2.MAVLink_global_position_int_message(
            boot_ms, round(lat * 1e7), round(lon * 1e7),
            round((home.alt_m - down) * 1000.0), round(-down * 1000.0),
            _cm(vn), _cm(ve), _cm(vd), heading,
        ),
    ]


def _cm(v: float) -> int:
    return max(-32768, min(32767, round(v * 100.0)))


_PARSER = mavlink2.MAVLink(None)
_PARSER.robust_parsing = False


def attitude_target_message(boot_ms: int, frame: bytes) -> object | None:
    """ATTITUDE_TARGET echoing a received SET_ATTITUDE_TARGET frame (``None`` if invalid)."""
    try:
        message = _PARSER.decode(bytearray(frame))
    except Exception:  # pymavlink raises MAVError and struct errors on bad frames
        return None
    if message.get_type() != "SET_ATTITUDE_TARGET":
        return None
    return mavlink2.MAVLink_attitude_target_message(
        boot_ms, message.type_mask, message.q, message.body_roll_rate,
        message.body_pitch_rate, message.body_yaw_rate, message.thrust,
    )
