"""``sil fly`` against real ArduCopter SITL instances (``sil sitl``), three at once, speed-up 3.

The binary is ArduPilot's, never part of the project: it is found through ``--arducopter PATH``
(pytest option) or ``$SIL_ARDUCOPTER`` (``.ci/run`` points it at ``../shared/ardupilot/``); the
tests skip, saying so, where neither names one.  The parameters the flights need (GUID_OPTIONS
8: the thrust field is a thrust; ARMING_CHECK 0: no GPS-lock checks for GUIDED_NOGPS) are set by
``sil fly --param`` over MAVLink.  A ground station on each instance's second MAVLink port
(SERIAL1) watches the vehicles independently of the pilots: their places on Earth, their
attitude and armed state.

Bounds (issue 14): tracking RMS <= 0.2 m per UAV, formation RMS <= 0.1 m, TS ticks with softened
state bounds <= 10 %, the speed bound held, no sustained oscillation (over the last 20 s, the
tilt's standard deviation <= 1 deg and the horizontal error's <= 2 cm: a flight that
wobbled as the issue reported had 5.5 deg and 16 cm, one that does not 0.1 deg and 2 mm).
"""

from __future__ import annotations

import json
import math
import os
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest
from pymavlink import mavutil
from sil_processes import WORK_DIR, Processes, pids_with, wait_until

from bridge.geodetic import north_east_offset
from sil.experiment.scenario_files import load_case
from sil.wire.results import PHASES

SPEEDUP = 3  # 5 flies as well on an idle machine; 3 leaves the pilots room under load
FLY_PARAMS = ("--param", "GUID_OPTIONS=8", "--param", "ARMING_CHECK=0")


def free_instances(count: int) -> int:
    """A first SITL ``--instance`` whose ports (5760 + 10 I .. + 9) are free for ``count``."""
    for first in range(40, 400, count):
        try:
            socks = []
            for i in range(first, first + count):
                for port in range(5760 + 10 * i, 5770 + 10 * i):
                    sock = socket.socket()
                    sock.bind(("127.0.0.1", port))
                    socks.append(sock)
        except OSError:
            continue
        finally:
            for sock in socks:
                sock.close()
        return first
    raise RuntimeError("no free SITL instance block")


@dataclass
class Watch:
    """A ground station on each vehicle's SERIAL1: positions on Earth, attitude, armed."""

    ports: list[int]
    globals_: list[list[tuple[float, float, float, float]]] = field(default_factory=list)
    attitude: list[list[tuple[float, float, float]]] = field(default_factory=list)
    armed: list[bool] = field(default_factory=list)
    _stop: threading.Event = field(default_factory=threading.Event)

    def __post_init__(self) -> None:
        self.globals_ = [[] for _ in self.ports]
        self.attitude = [[] for _ in self.ports]
        self.armed = [False for _ in self.ports]
        self._threads = [threading.Thread(target=self._run, args=(i,), daemon=True)
                         for i in range(len(self.ports))]
        for thread in self._threads:
            thread.start()

    def _connect(self, i: int) -> mavutil.mavfile | None:
        # SITL opens SERIAL1 once its SERIAL0 has a client (the pilot): retry until then.
        while not self._stop.is_set():
            try:
                return mavutil.mavlink_connection(f"tcp:127.0.0.1:{self.ports[i]}",
                                                  source_system=250, source_component=190)
            except OSError:
                self._stop.wait(0.2)
        return None

    def _run(self, i: int) -> None:
        link = self._connect(i)
        if link is None:
            return
        last_request = 0.0
        try:
            while not self._stop.is_set():
                if time.monotonic() - last_request > 2.0:
                    last_request = time.monotonic()
                    for msgid in (33, 30):  # GLOBAL_POSITION_INT, ATTITUDE at 10 Hz
                        link.mav.command_long_send(0, 0, 511, 0, msgid, 100000, 0, 0, 0, 0, 0)
                message = link.recv_match(blocking=True, timeout=0.2)
                if message is None:
                    continue
                kind = message.get_type()
                now = time.monotonic()
                if kind == "GLOBAL_POSITION_INT":
                    self.globals_[i].append((now, message.lat / 1e7, message.lon / 1e7,
                                             message.alt / 1e3))
                elif kind == "ATTITUDE":
                    self.attitude[i].append((now, message.roll, message.pitch))
                elif kind == "HEARTBEAT" and message.type == 2:
                    self.armed[i] = bool(message.base_mode & 128)
        finally:
            link.close()

    def close(self) -> None:
        self._stop.set()
        for thread in self._threads:
            thread.join(5.0)


@dataclass
class Fleet:
    """``sil sitl`` instances and their watch."""

    process: subprocess.Popen
    first: int
    count: int
    watch: Watch

    def endpoints(self, uavs: int | None = None) -> list[str]:
        return [arg for i in range(uavs or self.count)
                for arg in ("--autopilot", f"tcp:127.0.0.1:{5760 + 10 * (self.first + i)}")]

    def alive(self) -> bool:
        return self.process.poll() is None


def start_fleet(binary: Path, count: int, *extra: str) -> Fleet:
    first = free_instances(count)
    out = WORK_DIR / f"sitl-{first}.out"
    process = subprocess.Popen(
        [sys.executable, "-m", "sil.cli", "sitl", "--binary", str(binary), "--uavs", str(count),
         "--speedup", str(SPEEDUP), "--first-instance", str(first), *extra],
        stdout=out.open("w"), stderr=subprocess.STDOUT, cwd=WORK_DIR, start_new_session=True,
    )
    assert wait_until(lambda: out.read_text().count("UAV ") >= count or process.poll() is not None,
                      60.0), out.read_text()
    assert process.poll() is None, out.read_text()
    watch = Watch([5762 + 10 * (first + i) for i in range(count)])
    return Fleet(process, first, count, watch)


def stop_fleet(fleet: Fleet) -> None:
    fleet.watch.close()
    if fleet.process.poll() is None:
        fleet.process.send_signal(signal.SIGTERM)
        try:
            fleet.process.wait(30)
        except subprocess.TimeoutExpired:
            os.killpg(fleet.process.pid, signal.SIGKILL)
            fleet.process.wait(10)
    instances = [f"--instance {fleet.first + i} " for i in range(fleet.count)]
    assert wait_until(lambda: not any(pids_with(text) for text in instances), 20.0), \
        "an ArduCopter instance outlived sil sitl"


@pytest.fixture(scope="module")
def fleet(arducopter: Path) -> Iterator[Fleet]:
    """Three instances, each at its Case 1 start point (different homes)."""
    started = start_fleet(arducopter, 3)
    try:
        yield started
    finally:
        stop_fleet(started)


def fly(procs: Processes, fleet: Fleet, log: Path, *args: str, uavs: int | None = None,
        timeout_s: float = 300.0) -> tuple[int, dict, str]:
    run = procs.run("fly", "fly", *fleet.endpoints(uavs), *FLY_PARAMS, "--log", str(log),
                    "--json", *args, timeout_s=timeout_s)
    lines = run.stdout().strip().splitlines()
    return run.popen.returncode, json.loads(lines[-1]) if lines else {}, run.stderr()


def test_a_misconfigured_arducopter_is_refused_before_take_off(procs: Processes, fleet: Fleet,
                                                               tmp_path: Path) -> None:
    """GUID_OPTIONS 0 (ArduPilot's default: the thrust field is a climb rate) with --thrust-mode
    thrust: refused with the reason, nothing armed."""
    code, report, err = fly(procs, fleet, tmp_path / "refused.mcap", "--case", "1",
                            "--param", "GUID_OPTIONS=0", "--thrust-mode", "thrust", uavs=1)
    assert code == 1, err
    assert "configure failed: GUID_OPTIONS = 0 makes ArduPilot read the thrust field as a " \
           "climb rate" in err, err
    assert "arm" not in report["phases"]["1"]
    assert not fleet.watch.armed[0]


def test_three_arducopters_fly_case1_close_to_the_sil(procs: Processes, fleet: Fleet,
                                                      tmp_path: Path) -> None:
    """Every phase succeeds (disarm by the land detector included), the bounds above hold, and
    the ground station sees the triangle on Earth where the vehicles landed (from
    GLOBAL_POSITION_INT, not the pilots' frame)."""
    code, report, err = fly(procs, fleet, tmp_path / "case1.mcap", "--case", "1")
    assert code == 0, err
    assert report["completed"], report["stop_reason"]
    for uav in ("1", "2", "3"):
        phases = report["phases"][uav]
        assert list(phases) == list(PHASES), phases
        assert all(text.startswith("ok") for text in phases.values()), phases
        assert "ATC_INPUT_TC 0.15" in phases["configure"]  # read, not assumed
    ticks = 800
    for metrics in report["uavs"]:
        assert metrics["rms_tracking_m"] <= 0.2, metrics
        assert metrics["rms_formation_m"] <= 0.1, metrics
        assert metrics["softened_ticks"] <= 0.1 * ticks, metrics
        assert metrics["speed"]["held"], metrics["speed"]
        assert metrics["oscillation"]["tilt_std_rad"] <= math.radians(1.0), metrics
        assert metrics["oscillation"]["error_std_m"] <= 0.02, metrics
    # On Earth, after the landing (vertical, at the scenario's last point): each vehicle's place
    # relative to UAV 1 is its formation offset.  Measured on the ground, where the vehicles
    # are still: in flight the instances' clocks, each running at the speed-up on its own, may
    # be a few ticks apart at one wall-clock instant, worth decimetres at 1 m/s.
    watch = fleet.watch
    assert wait_until(lambda: not any(watch.armed), 10.0)  # all disarmed at the end
    time.sleep(1.0)  # a last GLOBAL_POSITION_INT on the ground
    graph = load_case("1").formation(3)
    final = [g[-1] for g in watch.globals_]
    for i in (1, 2):
        north, east = north_east_offset(final[0][1], final[0][2], final[i][1], final[i][2])
        offset = graph.reference_offset(i)
        assert math.hypot(east - offset[0], north - offset[1]) < 0.3, (i, east, north, offset)


def test_a_pilot_killed_mid_flight_leaves_its_arducopter_to_guid_timeout(
        procs: Processes, fleet: Fleet, tmp_path: Path) -> None:
    """SIGKILL to UAV 2's pilot in the scenario: ArduCopter holds its last target for
    GUID_TIMEOUT (3 s), then levels and holds its altitude; sil fly reports the pilot and exits
    1; UAVs 1 and 3 land and disarm."""
    run_id = "killed-arducopter"
    run = procs.start("fly", "fly", *fleet.endpoints(), *FLY_PARAMS, "--case", "1",
                      "--duration", "20", "--run-id", run_id, "--log",
                      str(tmp_path / "killed.mcap"))
    assert wait_until(lambda: "the scenario begins" in run.stderr(), 120.0), run.stderr()
    time.sleep(4.0 / SPEEDUP * 2)  # a few seconds of vehicle time into the scenario
    pilots = pids_with(f"pilot --uav 2 --autopilot tcp:127.0.0.1:{5760 + 10 * (fleet.first + 1)}")
    assert pilots
    for pid in pilots:
        os.kill(pid, signal.SIGKILL)
    killed_at = time.monotonic()
    assert run.wait(240) == 1, run.stderr()
    err = run.stderr()
    assert "sil fly: failed: UAV 2: pilot killed by signal 9 during scenario" in err, err
    # ArduCopter on its own after GUID_TIMEOUT: level, in the air, still armed.
    attitude = np.array(fleet.watch.attitude[1])
    later = attitude[attitude[:, 0] > killed_at + 6.0 / SPEEDUP]
    assert len(later) > 0
    assert np.abs(later[:, 1:]).max() < math.radians(3.0)
    assert fleet.watch.armed[1]
    assert not fleet.watch.armed[0] and not fleet.watch.armed[2]
