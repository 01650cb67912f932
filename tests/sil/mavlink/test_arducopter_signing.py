"""MAVLink 2 signing with a real ArduCopter SITL (issue 22, 7), set up as docs/mavlink.md says: a
ground station on its first channel (SERIAL0, where ArduPilot takes unsigned messages) sends
SETUP_SIGNING; from then on its SERIAL1 refuses what is not signed (SERIAL0 still takes it), and
our pilot's side, signing with the same key (``bridge/signing.py`` against ArduPilot's C
implementation), is answered and hears the vehicle.  Skipped, saying why, without the binary."""

from __future__ import annotations

import time
from pathlib import Path

from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink2
from sil_processes import wait_until
from test_arducopter import free_instances

from bridge.signing import key_from_passphrase, timestamp_now
from sil.mavlink.sitl import DEFAULT_REFERENCE, SitlFleet
from sil.mavlink.vehicle_client import VehicleClient

KEY = key_from_passphrase("formation-sil: the SITL's passphrase")
_VERSION = (mavlink2.MAV_CMD_REQUEST_MESSAGE, mavlink2.MAVLINK_MSG_ID_AUTOPILOT_VERSION)


def _answered(link: mavutil.mavfile, system: int, seconds: float) -> bool:
    """Ask for AUTOPILOT_VERSION (unsigned) for ``seconds``: whether a COMMAND_ACK came."""
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        link.mav.command_long_send(system, 1, _VERSION[0], 0, _VERSION[1], 0, 0, 0, 0, 0, 0)
        message = link.recv_match(type="COMMAND_ACK", blocking=True, timeout=0.3)
        if message is not None and message.command == _VERSION[0]:
            return True
    return False


def _connect(port: int) -> mavutil.mavfile:
    # SITL opens SERIAL1 once its SERIAL0 has a client: retry until then.
    deadline = time.monotonic() + 30.0
    while True:
        try:
            return mavutil.mavlink_connection(f"tcp:127.0.0.1:{port}", source_system=250,
                                              source_component=190)
        except OSError:
            if time.monotonic() > deadline:
                raise
            time.sleep(0.2)


def test_a_signed_arducopter_answers_our_signed_pilot_and_no_unsigned_client(
        arducopter: Path) -> None:
    first = free_instances(1)
    home = ",".join(f"{v:g}" for v in DEFAULT_REFERENCE)
    with SitlFleet(arducopter, [home], first_instance=first) as fleet:
        sitl = fleet.instances[0]
        serial0 = _connect(sitl.port)
        try:
            assert serial0.wait_heartbeat(timeout=60) is not None
            serial1 = _connect(sitl.port + 2)
            try:
                assert _answered(serial1, sitl.sysid, 10.0), "SERIAL1 answers nothing unsigned"
            finally:
                serial1.close()
            # MAVProxy's `signing setup PASSPHRASE`, on the channel ArduPilot trusts.
            serial0.mav.setup_signing_send(sitl.sysid, 1, list(KEY), timestamp_now())

            def signs() -> bool:
                beat = serial0.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5)
                return beat is not None and bool(beat.get_header().incompat_flags & 1)

            assert wait_until(signs, 20.0), "ArduCopter does not sign after SETUP_SIGNING"
            assert _answered(serial0, sitl.sysid, 10.0)  # channel 0 still takes unsigned ones
            serial1 = _connect(sitl.port + 2)
            try:
                assert not _answered(serial1, sitl.sysid, 4.0), "SERIAL1 took an unsigned command"
            finally:
                serial1.close()
            pilot = VehicleClient(1, f"tcp:127.0.0.1:{sitl.port + 2}", lambda *_: None, KEY)
            try:
                assert pilot.wait_for(lambda: pilot.heartbeat is not None, 30.0)
                assert pilot.system == sitl.sysid
                assert pilot.command(*_VERSION) == mavlink2.MAV_RESULT_ACCEPTED
                assert not {"unsigned", "bad_signature", "stale_timestamp"} & set(
                    pilot.stream.drops), pilot.stream.drops
            finally:
                pilot.close()
        finally:
            serial0.close()
