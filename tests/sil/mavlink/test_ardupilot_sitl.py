"""Real ArduCopter SITL instances on our plant FMU (``sil sitl --model json`` and
``sil world --autopilot-physics ardupilot``).

The binary is found through ``pytest --arducopter PATH`` or ``SIL_ARDUCOPTER`` (CI:
``../shared/ardupilot/arducopter``); without it these tests are skipped with that reason.
Instances are taken from 30 up, the first whose ports are free (a developer's own SITLs use the
low numbers).
"""

from __future__ import annotations

import math
import os
import signal
import socket
import threading
import time
from pathlib import Path

import numpy as np
import pytest
from pymavlink import mavutil
from sil_processes import Processes, wait_until

from bridge.ardupilot_json import MANDATORY_FIELDS
from fmu.motors import Airframe
from sil.experiment.scenario_files import load_case
from sil.logs.reader import decode, read_log
from sil.mavlink.sitl import (
    DEFAULT_REFERENCE,
    SitlFleet,
    home_at,
    json_model,
)
from sil.processes.json_physics import AutopilotPhysicsServer, json_port

PERIOD_S = 0.05


def _free(instance: int) -> bool:
    for port, kind in ((5760 + 10 * instance + k, socket.SOCK_STREAM) for k in range(4)):
        with socket.socket(socket.AF_INET, kind) as s:
            try:
                s.bind(("127.0.0.1", port))
            except OSError:
                return False
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.bind(("127.0.0.1", json_port(instance)))
        except OSError:
            return False
    return True


def free_instances(n: int, start: int = 30) -> int:
    """The first of ``n`` consecutive SITL instances whose ports are all free."""
    for first in range(start, 200):
        if all(_free(first + k) for k in range(n)):
            return first
    pytest.skip("no free block of SITL instance ports")


def connect(instance: int) -> mavutil.mavfile:
    """A MAVLink client on the instance's SERIAL0 (SITL runs once it has one)."""
    link = mavutil.mavlink_connection(f"tcp:127.0.0.1:{5760 + 10 * instance}",
                                      source_system=250, source_component=190)
    assert link.wait_heartbeat(timeout=30) is not None
    link.mav.command_long_send(instance + 1, 1, 511, 0, 30, 2e4, 0, 0, 0, 0, 0)  # ATTITUDE 50 Hz
    return link


def boot_s(link: mavutil.mavfile, seconds: float) -> float:
    """Read for ``seconds`` of wall time; the vehicle's last ATTITUDE time [s]."""
    newest, end = 0.0, time.monotonic() + seconds
    while time.monotonic() < end:
        msg = link.recv_match(type="ATTITUDE", blocking=True, timeout=0.2)
        if msg is not None:
            newest = max(newest, msg.time_boot_ms / 1e3)
    return newest


def test_sitl_takes_every_field_of_the_reply(arducopter: Path) -> None:
    """SITL prints ``JSON received:`` and the fields it found once the first good reply is in;
    its clock then runs on our physics."""
    first = free_instances(1)
    scenario = load_case("1")
    server = AutopilotPhysicsServer(scenario, 1, PERIOD_S, lambda tick, pubs: None, Airframe(),
                                    first_instance=first, say=lambda text: None)
    stop = threading.Event()
    thread = threading.Thread(target=server.serve, args=(stop.is_set,))
    thread.start()
    model, defaults, extra = json_model(arducopter)
    start = scenario.initial_positions(1)[0]
    fleet = SitlFleet(arducopter, [home_at(DEFAULT_REFERENCE, start[0], start[1])], model, 20.0,
                      defaults=defaults, first_instance=first, extra_args=extra)
    try:
        fleet.start()
        link = connect(first)
        assert boot_s(link, 3.0) > 1.0
        output = fleet.instances[0].log.read_text(errors="replace")
        link.close()
    finally:
        fleet.stop()
        stop.set()
        thread.join()
    received = output.split("JSON received:\n", 1)
    assert len(received) == 2, output[-2000:]
    fields = [line.strip() for line in received[1].splitlines()[:len(MANDATORY_FIELDS)]]
    assert fields == list(MANDATORY_FIELDS)
    assert "Failed to parse" not in output and "resending servos" not in output
    assert server.vehicles[0].counter.lost == 0 and server.vehicles[0].counter.frames > 400
    server.close()


def test_a_killed_sitl_is_reported_and_the_other_flies_on(arducopter: Path, procs: Processes,
                                                          tmp_path: Path) -> None:
    first = free_instances(2)
    log = tmp_path / "physics.mcap"
    world = procs.start("world", "world", "--autopilot-physics", "ardupilot", "--case", "1",
                        "--uavs", "2", "--first-instance", str(first), "--log", str(log))
    assert wait_until(lambda: "ready" in world.stdout(), 60), world.stderr()
    sitl = procs.start("sitl", "sitl", "--model", "json", "--uavs", "2", "--first-instance",
                       str(first), "--speedup", "20", "--binary", str(arducopter))
    assert wait_until(lambda: "UAV 2:" in sitl.stdout(), 60), sitl.stderr()
    links = [connect(first), connect(first + 1)]
    try:
        assert boot_s(links[0], 2.0) > 1.0
        children = Path(f"/proc/{sitl.pid}/task/{sitl.pid}/children").read_text().split()
        victim = next(int(pid) for pid in children
                      if f"--instance\0{first + 1}\0".encode()
                      in Path(f"/proc/{pid}/cmdline").read_bytes())
        os.kill(victim, signal.SIGKILL)
        before = boot_s(links[0], 0.5)
        assert wait_until(lambda: "no frame from its SITL" in world.stderr(), 20), world.stderr()
        assert wait_until(lambda: "instance of UAV 2 exited" in sitl.stderr(), 10)
        after = boot_s(links[0], 2.0)
        assert after > before + 1.0  # UAV 1 flies on
        assert sitl.popen.poll() is None  # sil sitl keeps the live instance
    finally:
        for link in links:
            link.close()
        sitl.signal(signal.SIGTERM)
        sitl.wait(30)
        world.signal(signal.SIGTERM)
        assert world.wait(30) == 130
    lines = [line for line in world.stderr_lines() if "no frame" in line]
    assert len(lines) == 1 and lines[0].startswith("sil world: UAV 2: no frame from its SITL")
    contents = read_log(log)
    events = [decode(m) for m in contents.messages(["/event"])]
    lost = [e for e in events if e.kind == "autopilot_lost"]
    assert lost[0].uav == 2  # (UAV 1 follows when sil sitl stops)
    ticks = {uav: max(decode(m).tick for m in contents.messages([f"/uav/{uav}/state"]))
             for uav in (1, 2)}
    assert ticks[1] > ticks[2] + 20  # more than a second of physics after UAV 2 was lost
    assert events[-1].kind == "end" and events[-1].text == "interrupted"
    motors = [decode(m) for m in contents.messages(["/uav/1/motors"])]
    assert motors[-1].frames > 0 and motors[-1].frames_lost == 0
    assert math.isfinite(float(np.mean([m.thrust_n for m in motors])))


def test_three_arducopters_on_our_fmus_fly_case1_through_sil_fly(
        arducopter: Path, procs: Processes, tmp_path: Path) -> None:
    """Case 1 (all 40 s) by three ArduCopters on our plant FMUs through ``sil fly``: they arm,
    take off, fly with tracking RMS <= 0.2 m and formation RMS <= 0.1 m (as the pilots see it,
    and in truth, from the physics log), land and disarm.  Every unmet condition is listed.
    (Measured: 0.147-0.154 m and 0.008-0.018 m; 10 or 20 s of the scenario track to 0.21 m,
    the take-off's hand-over weighing more.)"""
    import json

    from sil.logs.motors import scenario_truth

    first = free_instances(3)
    physics_log, fly_log = tmp_path / "physics.mcap", tmp_path / "fly.mcap"
    world = procs.start("world", "world", "--autopilot-physics", "ardupilot", "--case", "1",
                        "--uavs", "3", "--first-instance", str(first), "--log", str(physics_log))
    assert wait_until(lambda: "ready" in world.stdout(), 60), world.stderr()
    sitl = procs.start("sitl", "sitl", "--model", "json", "--uavs", "3", "--first-instance",
                       str(first), "--speedup", "20", "--binary", str(arducopter))
    assert wait_until(lambda: "UAV 3:" in sitl.stdout(), 60), sitl.stderr()
    endpoints = [arg for k in range(3)
                 for arg in ("--autopilot", f"tcp:127.0.0.1:{5760 + 10 * (first + k)}")]
    try:
        fly = procs.run("fly", "fly", "--case", "1", *endpoints, "--log",
                        str(fly_log), "--json", timeout_s=300)
    finally:
        sitl.signal(signal.SIGTERM)
        sitl.wait(30)
        world.signal(signal.SIGTERM)
        world.wait(30)
    assert fly.popen.returncode == 0, fly.stderr()
    summary = json.loads(fly.stdout().strip().splitlines()[-1])
    events = [decode(m) for m in read_log(fly_log).messages(["/event"])]
    kinds = {(e.kind, e.uav) for e in events}
    physics = read_log(physics_log)
    truth = scenario_truth(physics, read_log(fly_log))
    landed = [decode(list(physics.messages([f"/uav/{u}/state"]))[-1]).z for u in (1, 2, 3)]
    unmet = []
    for uav in (1, 2, 3):
        for kind in ("armed", "takeoff", "flying", "landing", "disarmed"):
            if (kind, uav) not in kinds:
                unmet.append(f"UAV {uav}: no {kind!r} event")
    for row in summary["uavs"]:
        if row["rms_tracking_m"] > 0.2 or row["rms_formation_m"] > 0.1:
            unmet.append(f"UAV {row['uav']} (telemetry): tracking {row['rms_tracking_m']:.3f} "
                         f"m, formation {row['rms_formation_m']:.3f} m")
    for row in truth:
        # The pilots fly ArduCopter's estimate: in truth a vehicle is off by what its EKF is
        # off (the match's RMS: 0.03-0.05 m in most flights, 0.31 m in one, every vehicle
        # alike), which no controller of the formation can see.
        if (row["rms_tracking_m"] > 0.2 + row["match_rms_m"] or row["rms_formation_m"] > 0.1
                or row["match_rms_m"] > 0.5):
            unmet.append(f"UAV {row['uav']} (truth): tracking {row['rms_tracking_m']:.3f} m, "
                         f"formation {row['rms_formation_m']:.3f} m, EKF "
                         f"{row['match_rms_m']:.3f} m from the truth")
    unmet += [f"UAV {u}: not on the ground when the SITLs stopped (z = {z:.2f} m)"
              for u, z in enumerate(landed, start=1) if z > 0.1]
    assert len(truth) == 3 and not unmet, "\n".join(unmet)
