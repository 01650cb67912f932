"""MAVLink 2 signing (issue 22, 7) on our vehicle links, the pilot's side and the GCS stream, over
real TCP and UDP sockets; the peer's signatures are made and checked by pymavlink's own signing,
not by ours."""

from __future__ import annotations

import argparse
import select
import socket
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink2
from sil_processes import wait_until

from bridge.gcs import GcsTelemetry
from bridge.mavlink_link import IDLE_PEER_S, MAX_PEERS, MavlinkStream
from bridge.signing import (
    SigningError,
    add_signing_key_option,
    key_from_passphrase,
    read_key_file,
    signing_key_args,
    signing_key_from_args,
    timestamp_now,
)
from bridge.vehicle_links import VehicleLink
from sil.mavlink.vehicle_client import VehicleClient, VehicleError
from sil.wire.transport import free_loopback_port

KEY = key_from_passphrase("formation-sil: a passphrase for the tests")
OTHER_KEY = key_from_passphrase("another passphrase")
PERIOD_S = 0.05
_ORIGIN = (mavlink2.MAV_CMD_REQUEST_MESSAGE, mavlink2.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN)


def packer(key: bytes | None, link_id: int = 1, timestamp: int | None = None,
           system: int = 255, component: int = 190) -> mavlink2.MAVLink:
    """pymavlink's packer of a ground station, signing with ``key`` (pymavlink's own signing)."""
    mav = mavlink2.MAVLink(None, srcSystem=system, srcComponent=component)
    if key is not None:
        mav.signing.secret_key, mav.signing.sign_outgoing = key, True
        mav.signing.link_id = link_id
        mav.signing.timestamp = timestamp_now() if timestamp is None else timestamp
    return mav


def parser(key: bytes | None) -> mavlink2.MAVLink:
    """pymavlink's robust parser, checking signatures with ``key``."""
    mav = mavlink2.MAVLink(None)
    mav.robust_parsing = True
    mav.signing.secret_key = key
    return mav


def request(mav: mavlink2.MAVLink, force_mavlink1: bool = False) -> bytes:
    message = mavlink2.MAVLink_command_long_message(1, 1, _ORIGIN[0], 0, _ORIGIN[1], 0, 0, 0,
                                                    0, 0, 0)
    return bytes(message.pack(mav, force_mavlink1=force_mavlink1))


class Client:
    """A ground station's raw TCP socket; what it hears, parsed by pymavlink with a key."""

    def __init__(self, port: int, key: bytes | None) -> None:
        self.sock = socket.create_connection(("127.0.0.1", port))
        self.parser = parser(key)
        self.heard: list = []

    def pump(self) -> list:
        while select.select([self.sock], [], [], 0.02)[0]:
            data = self.sock.recv(65536)
            if not data:
                break
            self.heard += self.parser.parse_buffer(data) or []
        return self.heard

    def kinds(self) -> list[str]:
        return [m.get_type() for m in self.pump()]

    def close(self) -> None:
        self.sock.close()


@pytest.fixture
def vehicle() -> Iterator[VehicleLink]:
    """UAV 1 as a MAVLink vehicle with the signing key."""
    arms: list[bool] = []
    link = VehicleLink(1, f"tcpin:127.0.0.1:{free_loopback_port()}", PERIOD_S,
                       lambda _, armed: arms.append(armed), lambda *_: None,
                       signing_key=KEY)
    try:
        yield link
    finally:
        link.close()


def test_a_signing_vehicle_takes_only_messages_signed_with_its_key(vehicle: VehicleLink
                                                                   ) -> None:
    """Unsigned (MAVLink 2 and 1), wrongly signed, replayed and stale messages are dropped and
    counted; a forged future timestamp does not block the key holder's stream (the signature is
    checked first); SETUP_SIGNING changes nothing; what the vehicle sends is signed."""
    client = Client(vehicle.stream.port, KEY)
    drops = vehicle.drops
    try:
        client.sock.sendall(request(packer(None)))
        assert wait_until(lambda: drops["unsigned"] == 1, 10.0), drops
        client.sock.sendall(request(packer(None), force_mavlink1=True))
        assert wait_until(lambda: drops["unsigned"] == 2, 10.0), drops
        client.sock.sendall(request(packer(OTHER_KEY)))
        assert wait_until(lambda: drops["bad_signature"] == 1, 10.0), drops
        signed = request(packer(KEY))
        client.sock.sendall(signed)
        assert wait_until(lambda: client.kinds().count("GPS_GLOBAL_ORIGIN") == 1, 10.0)
        client.sock.sendall(signed)  # the same bytes again: a replay
        assert wait_until(lambda: drops["stale_timestamp"] == 1, 10.0), drops
        # A stream the vehicle has not heard, its timestamps two minutes old: a recording.
        client.sock.sendall(request(packer(KEY, link_id=7, timestamp=timestamp_now(
            lambda: time.time() - 120.0))))
        assert wait_until(lambda: drops["stale_timestamp"] == 2, 10.0), drops
        # A forger's frame on the key holder's stream (link 1), a year ahead, wrongly signed:
        # refused for its signature, and the key holder's next frame is still taken.
        client.sock.sendall(request(packer(OTHER_KEY, timestamp=timestamp_now(
            lambda: time.time() + 3.2e7))))
        assert wait_until(lambda: drops["bad_signature"] == 2, 10.0), drops
        keyholder = packer(KEY)
        client.sock.sendall(request(keyholder))
        assert wait_until(lambda: client.kinds().count("GPS_GLOBAL_ORIGIN") == 2, 10.0)
        # SETUP_SIGNING, even signed with the key, sets no key: the operator's file does.
        setup = mavlink2.MAVLink_setup_signing_message(1, 1, list(OTHER_KEY), 0)
        client.sock.sendall(bytes(setup.pack(keyholder)))
        assert wait_until(lambda: drops["setup_signing"] == 1, 10.0), drops
        client.sock.sendall(request(keyholder))
        assert wait_until(lambda: client.kinds().count("GPS_GLOBAL_ORIGIN") == 3, 10.0)
        vehicle.send_tick(0, 0.0, np.zeros(12), False)
        assert wait_until(lambda: "HEARTBEAT" in client.kinds(), 10.0)
        assert client.kinds().count("COMMAND_ACK") == 3
        assert "BAD_DATA" not in client.kinds()  # pymavlink checked every signature
        assert all(m.get_signed() for m in client.heard)
        assert dict(drops) == {"unsigned": 2, "bad_signature": 2, "stale_timestamp": 2,
                               "setup_signing": 1}
        wrong_key = parser(OTHER_KEY)
        vehicle.send_tick(0, 0.0, np.zeros(12), False)
        frame = b""
        while select.select([client.sock], [], [], 1.0)[0] and len(frame) < 100:
            frame += client.sock.recv(65536)
        assert {m.get_type() for m in wrong_key.parse_buffer(frame) or []} == {"BAD_DATA"}
    finally:
        client.close()


def test_clients_that_cannot_sign_hold_no_place_on_a_signing_vehicle(vehicle: VehicleLink
                                                                     ) -> None:
    """Every place taken by clients sending unsigned HEARTBEATs without pause: to the vehicle
    they say nothing valid, so after IDLE_PEER_S a key holder takes one of their places."""
    strangers = [Client(vehicle.stream.port, None) for _ in range(MAX_PEERS)]
    beat = mavlink2.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3)
    unsigned = packer(None)
    pilot = VehicleClient(1, f"tcp:127.0.0.1:{vehicle.stream.port}", lambda *_: None, KEY)
    try:
        def served() -> bool:
            for stranger in strangers:
                stranger.sock.sendall(bytes(beat.pack(unsigned)))
            pilot.pump(0.05)
            vehicle.send_tick(0, 0.0, np.zeros(12), False)
            return pilot.heartbeat is not None

        assert wait_until(served, IDLE_PEER_S + 10.0)
        assert vehicle.drops["idle_peer_replaced"] >= 1 and vehicle.drops["unsigned"] > 0
    finally:
        pilot.close()
        for stranger in strangers:
            stranger.close()


def test_a_pilot_with_the_key_flies_a_signing_vehicle_and_no_other(vehicle: VehicleLink) -> None:
    """The pilot's side: with the key its commands are answered; without it they are not; with
    the key, an unsigned vehicle's telemetry is not heard (a vehicle that cannot sign could be
    anyone)."""
    endpoint = f"tcp:127.0.0.1:{vehicle.stream.port}"
    pilot = VehicleClient(1, endpoint, lambda *_: None, KEY)
    try:
        pilot.system = 1
        assert pilot.command(*_ORIGIN) == mavlink2.MAV_RESULT_ACCEPTED
        assert wait_until(lambda: pilot.pump(0.05) or pilot.origin is not None, 10.0)
        assert pilot.stream.drops["unsigned"] == 0
    finally:
        pilot.close()
    stranger = VehicleClient(1, endpoint, lambda *_: None)
    try:
        stranger.system = 1
        with pytest.raises(VehicleError):
            stranger.command(*_ORIGIN, timeout_s=1.5)
        assert vehicle.drops["unsigned"] >= 1
    finally:
        stranger.close()
    unsigned_vehicle = MavlinkStream(f"tcpin:127.0.0.1:{free_loopback_port()}", 1, 1)
    careful = VehicleClient(1, f"tcp:127.0.0.1:{unsigned_vehicle.port}", lambda *_: None, KEY)
    try:
        def refused() -> bool:
            unsigned_vehicle.poll(0.0)
            unsigned_vehicle.send(mavlink2.MAVLink_heartbeat_message(
                mavlink2.MAV_TYPE_QUADROTOR, mavlink2.MAV_AUTOPILOT_ARDUPILOTMEGA, 0, 0, 3, 3))
            careful.pump(0.05)
            return careful.stream.drops["unsigned"] >= 3

        assert wait_until(refused, 10.0)
        assert careful.heartbeat is None and careful.system == 0
    finally:
        careful.close()
        unsigned_vehicle.close()


def _udp(port: int | None = None) -> socket.socket:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", port or 0))
    sock.setblocking(False)
    return sock


def _datagrams(sock: socket.socket) -> list[bytes]:
    out = []
    while True:
        try:
            out.append(sock.recv(65536))
        except BlockingIOError:
            return out


def test_the_gcs_stream_signs_and_streams_only_to_signed_ground_stations() -> None:
    """``udpin`` with a key: a ground station sending unsigned or wrongly signed messages is
    counted and sent nothing; one whose messages are signed with the key gets the telemetry,
    signed (pymavlink checks it; with another key it reads nothing); ``tcpin`` serves two
    ground stations at once."""
    port, tcp_port = free_loopback_port(), free_loopback_port()
    telemetry = GcsTelemetry([f"udpin:127.0.0.1:{port}", f"tcpin:127.0.0.1:{tcp_port}"], 2,
                             PERIOD_S, 20.0, signing_key=KEY)
    stranger, forger, station = _udp(), _udp(), _udp()
    tcp_stations = [Client(tcp_port, KEY), Client(tcp_port, KEY)]
    states = np.zeros((2, 12))
    beat = mavlink2.MAVLink_heartbeat_message(mavlink2.MAV_TYPE_GCS, 8, 0, 0, 0, 3)
    tick = 0

    def stream() -> None:
        nonlocal tick
        telemetry.send(tick, tick * PERIOD_S, states, [False, False], [None, None])
        tick += 1

    try:
        stranger.sendto(bytes(beat.pack(packer(None))), ("127.0.0.1", port))
        forger.sendto(bytes(beat.pack(packer(OTHER_KEY))), ("127.0.0.1", port))
        station.sendto(bytes(beat.pack(packer(KEY))), ("127.0.0.1", port))
        assert wait_until(lambda: stream() or telemetry.drops["bad_signature"] == 1, 10.0)
        assert telemetry.drops["unsigned"] == 1
        for _ in range(25):
            stream()
        assert _datagrams(stranger) == [] and _datagrams(forger) == []
        frames = b"".join(_datagrams(station))
        messages = parser(KEY).parse_buffer(frames) or []
        kinds = {(m.get_srcSystem(), m.get_type()) for m in messages}
        assert {(1, "HEARTBEAT"), (2, "HEARTBEAT"), (1, "LOCAL_POSITION_NED")} <= kinds, kinds
        assert all(m.get_signed() for m in messages)
        assert {m.get_type() for m in parser(OTHER_KEY).parse_buffer(frames) or []} == {
            "BAD_DATA"}
        assert wait_until(lambda: stream() or all(
            "LOCAL_POSITION_NED" in c.kinds() for c in tcp_stations), 10.0)
        assert all("BAD_DATA" not in c.kinds() for c in tcp_stations)
    finally:
        telemetry.close()
        for sock in (stranger, forger, station):
            sock.close()
        for client in tcp_stations:
            client.close()


def test_a_key_file_holds_a_passphrase_only_its_owner_reads(tmp_path: Path) -> None:
    """The key is SHA-256 of the file's first line (as MAVProxy's ``signing setup``); a file
    others may read, an empty one or a missing one is refused in one line; the commands'
    ``--signing-key-file`` reads it, and hands its path (never the key) to child processes."""
    path = tmp_path / "key"
    path.write_text("correct horse battery staple\n")
    path.chmod(0o600)
    assert read_key_file(path) == key_from_passphrase("correct horse battery staple")
    assert len(read_key_file(path)) == 32
    command = argparse.ArgumentParser()
    add_signing_key_option(command)
    args = command.parse_args(["--signing-key-file", str(path)])
    assert signing_key_from_args(args) == read_key_file(path)
    assert signing_key_args(args) == ["--signing-key-file", str(path)]
    unsigned = command.parse_args([])
    assert signing_key_from_args(unsigned) is None and signing_key_args(unsigned) == []
    path.chmod(0o644)
    with pytest.raises(SigningError, match="chmod 600"):
        read_key_file(path)
    path.write_text("\n")
    path.chmod(0o600)
    with pytest.raises(SigningError, match="empty"):
        read_key_file(path)
    with pytest.raises(SigningError, match="cannot read"):
        read_key_file(tmp_path / "missing")
