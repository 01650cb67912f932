"""A ground station's view: ``sil run --gcs`` and ``sil replay --gcs`` to a pymavlink listener on
real UDP, checked against the run's own log."""

from __future__ import annotations

import contextlib
import math
import os
import socket
import subprocess
import threading
import time
from collections import defaultdict
from pathlib import Path

import numpy as np
import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink2
from sil_processes import SIL, WORK_DIR

from bridge.frames import enu_to_ned, euler_to_quaternion_ned_frd
from bridge.frames import ned_euler_from_quaternion as ned_euler
from bridge.gcs import Home
from interfaces.ardupilot import GUIDED
from sil.logs.reader import read_log
from sil.wire.protocol import decode_state
from sil.wire.transport import free_loopback_port

PERIOD_S = 0.05
DURATION_S = 5.0


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


class Listener:
    """A GCS: pymavlink on ``udpin``, keeping every message per (system id, type)."""

    def __init__(self, port: int) -> None:
        self.link = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", dialect="common")
        # A lockstep run streams at ~20x real time: room for bursts while this thread is busy.
        self.link.port.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 8 * 1024 * 1024)
        self.messages: dict[tuple[int, str], list] = defaultdict(list)
        self._stop = threading.Event()
        self.last_arrival = time.monotonic()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        while not self._stop.is_set():
            message = self.link.recv_match(blocking=True, timeout=0.2)
            if message is not None and message.get_type() != "BAD_DATA":
                self.last_arrival = time.monotonic()
                self.messages[(message.get_srcSystem(), message.get_type())].append(message)

    def close(self, quiet_s: float = 0.5) -> None:
        """Stop once nothing has arrived for ``quiet_s`` (the backlog is read first)."""
        while time.monotonic() - self.last_arrival < quiet_s:
            time.sleep(0.05)
        self._stop.set()
        self._thread.join(5)
        self.link.close()


def sil(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([*SIL, *args], cwd=WORK_DIR, capture_output=True, text=True, timeout=300,
                          env=dict(os.environ))


def states_by_ms(log: Path, uav: int) -> dict[int, np.ndarray]:
    out = {}
    for m in read_log(log).messages([f"uav/{uav}/state"]):
        _, time_s, _, state, _, _ = decode_state(m.data)
        out[round(time_s * 1000)] = state
    return out


@pytest.fixture(scope="module")
def gcs_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Listener]:
    log = tmp_path_factory.mktemp("gcs") / "run.mcap"
    port = free_udp_port()
    listener = Listener(port)
    out = sil("run", "--uavs", "3", "--case", "1", "--duration", str(DURATION_S), "--log",
              str(log), "--gcs", f"udpout:127.0.0.1:{port}", "--gcs-rate", "20",
              "--listen", f"tcp/127.0.0.1:{free_loopback_port()}")
    listener.close()
    assert out.returncode == 0, out.stderr
    return log, listener


def test_every_uav_is_a_guided_armed_quadrotor(gcs_run: tuple[Path, Listener]) -> None:
    _, gcs = gcs_run
    systems = {system for system, _ in gcs.messages}
    assert systems == {1, 2, 3}
    for uav in systems:
        beats = gcs.messages[(uav, "HEARTBEAT")]
        assert len(beats) >= DURATION_S - 1
        for beat in beats:
            assert beat.type == mavlink2.MAV_TYPE_QUADROTOR
            assert beat.custom_mode == GUIDED
            assert beat.base_mode & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED
            assert beat.get_srcComponent() == 1
        assert gcs.messages[(uav, "SYS_STATUS")]
        ticks = round(DURATION_S / PERIOD_S)
        for kind in ("ATTITUDE", "ATTITUDE_QUATERNION", "LOCAL_POSITION_NED",
                     "GLOBAL_POSITION_INT"):
            assert len(gcs.messages[(uav, kind)]) == ticks, kind  # 20 Hz: every tick
        # The target comes from the controller's bundle, which may reach the bridge after the
        # world's next states (two sources): a tick may go out with the previous target, or
        # none at the start.
        assert len(gcs.messages[(uav, "ATTITUDE_TARGET")]) >= 0.9 * ticks


def test_positions_and_attitudes_match_the_log_in_ned(gcs_run: tuple[Path, Listener]) -> None:
    log, gcs = gcs_run
    home = Home()
    for uav in (1, 2, 3):
        states = states_by_ms(log, uav)
        for local in gcs.messages[(uav, "LOCAL_POSITION_NED")]:
            state = states[local.time_boot_ms]
            np.testing.assert_allclose([local.x, local.y, local.z], enu_to_ned(state[:3]),
                                       atol=1e-5)
            np.testing.assert_allclose([local.vx, local.vy, local.vz], enu_to_ned(state[3:6]),
                                       atol=1e-5)
        for fix in gcs.messages[(uav, "GLOBAL_POSITION_INT")]:
            north, east, down = enu_to_ned(states[fix.time_boot_ms][:3])
            lat, lon = home.lat_lon(north, east)
            assert abs(fix.lat - lat * 1e7) <= 1 and abs(fix.lon - lon * 1e7) <= 1
            assert fix.relative_alt == round(-down * 1000)
            assert fix.alt == round((home.alt_m - down) * 1000)
        quaternions = {m.time_boot_ms: m for m in gcs.messages[(uav, "ATTITUDE_QUATERNION")]}
        for att in gcs.messages[(uav, "ATTITUDE")]:
            q = quaternions[att.time_boot_ms]
            np.testing.assert_allclose(ned_euler((q.q1, q.q2, q.q3, q.q4)),
                                       (att.roll, att.pitch, att.yaw), atol=1e-5)
            phi, theta, psi = states[att.time_boot_ms][6:9]
            expected = ned_euler(euler_to_quaternion_ned_frd(phi, theta, psi))
            np.testing.assert_allclose((att.roll, att.pitch, att.yaw), expected, atol=1e-6)
            # ENU yaw 0 faces east: a NED heading of +90 degrees.
            assert abs(att.yaw - (math.pi / 2 - psi)) < 1e-5


def test_replay_gives_the_ground_station_the_same_flight(gcs_run: tuple[Path, Listener]) -> None:
    log, live = gcs_run
    port = free_udp_port()
    listener = Listener(port)
    out = sil("replay", str(log), "--speed", "10", "--gcs", f"udpout:127.0.0.1:{port}",
              "--gcs-rate", "20", "--listen", f"tcp/127.0.0.1:{free_loopback_port()}")
    listener.close()
    assert out.returncode == 0, out.stdout + out.stderr
    for uav in (1, 2, 3):
        for kind in ("LOCAL_POSITION_NED", "ATTITUDE", "GLOBAL_POSITION_INT", "HEARTBEAT"):
            replayed = [m.to_dict() for m in listener.messages[(uav, kind)]]
            assert replayed == [m.to_dict() for m in live.messages[(uav, kind)]], (uav, kind)


@pytest.mark.parametrize("endpoint", ["bogus:127.0.0.1:1", "udpout:no-such-host.invalid:5"])
def test_bad_gcs_endpoint_is_one_line_and_exit_2(endpoint: str, tmp_path: Path) -> None:
    out = sil("run", "--uavs", "2", "--case", "1", "--duration", "1", "--log",
              str(tmp_path / "x.mcap"), "--gcs", endpoint)
    assert out.returncode == 2, out.stdout + out.stderr
    lines = [line for line in out.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and "GCS endpoint" in lines[0] and "Traceback" not in out.stderr


def test_garbage_into_a_gcs_endpoint_changes_nothing(tmp_path: Path) -> None:
    """A GCS endpoint we listen on (udpin) gets fuzzed while the run streams to it."""
    port = free_udp_port()
    log = tmp_path / "fuzzed.mcap"
    proc = subprocess.Popen(
        [*SIL, "run", "--uavs", "2", "--case", "1", "--duration", "10", "--realtime", "5",
         "--log", str(log), "--gcs", f"udpin:127.0.0.1:{port}",
         "--listen", f"tcp/127.0.0.1:{free_loopback_port()}"],
        cwd=WORK_DIR, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
    )
    fuzz = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    gcs = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", dialect="common")
    heard = 0
    try:
        deadline = time.monotonic() + 60
        while proc.poll() is None and time.monotonic() < deadline:
            for _ in range(20):
                with contextlib.suppress(OSError):
                    fuzz.sendto(os.urandom(int.from_bytes(os.urandom(1), "big") + 1),
                                ("127.0.0.1", port))
            gcs.mav.heartbeat_send(mavlink2.MAV_TYPE_GCS, mavlink2.MAV_AUTOPILOT_INVALID,
                                   0, 0, 0)  # so that udpin knows where to send
            message = gcs.recv_match(blocking=True, timeout=0.1)
            heard += message is not None and message.get_type() == "HEARTBEAT"
        _, err = proc.communicate(timeout=60)
    finally:
        fuzz.close()
        gcs.close()
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err
    assert "Traceback" not in err
    assert heard > 0
    assert read_log(log).channels["/uav/1/state"].count == round(10 / PERIOD_S)
