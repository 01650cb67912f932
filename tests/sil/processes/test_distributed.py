"""The distributed run end to end: real ``sil`` processes, real Zenoh sessions, real MCAP logs.

``sil run`` starts a world (the Zenoh hub), one controller process per UAV and a recorder; some
tests start those pieces themselves (``sil world`` / ``sil controller`` / ``sil record``) to kill,
pause or duplicate one of them.  Every process is killed at teardown (``procs`` fixture).
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import signal
import socket
import threading
import time
from collections import defaultdict
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink2
from sil_processes import Proc, Processes, pids_with, unique_run_id, wait_until

from bridge.attitude_target import AttitudeTargetCodec
from sil.experiment.scenario_files import SCENARIO_DIR
from sil.logs.reader import read_log
from sil.simulation.timeliness import CommandCounts
from sil.wire.messages import Heartbeat, MavlinkFrame, RunEvent, Timing, VehicleState
from sil.wire.transport import free_loopback_port

MAX_THRUST_N = 11.23  # case 2's limits.thrust_max_n

PERIOD_S = 0.05  # the TS period of the default tuning (one tick)


class RunWatcher:
    """A Zenoh client in the test process that follows a run's clock and events.

    Attributes
    ----------
    ticks : list of (tick, monotonic arrival time)
    events : list of (kind, uav, text, monotonic arrival time)
    alive : set of str
        The liveliness tokens present (``world``, ``recorder``, ``controller/<i>``).
    """

    def __init__(self, endpoint: str, run_id: str) -> None:
        from sil.wire.messages import Clock, RunEvent
        from sil.wire.protocol import split_bundle
        from sil.wire.transport import Keys, open_session

        self._lock = threading.Lock()
        self.ticks: list[tuple[int, float]] = []
        self.events: list[tuple[str, int, str, float]] = []
        self.alive: set[str] = set()
        keys = Keys(run_id)
        self.session = open_session("client", connect=[endpoint])

        def on_world(sample) -> None:  # type: ignore[no-untyped-def]
            arrived = time.monotonic()
            for topic, _, payload in split_bundle(bytes(sample.payload)):
                if topic == "clock":
                    clock = Clock.FromString(payload)
                    with self._lock:
                        self.ticks.append((int(clock.tick), arrived))
                elif topic == "event":
                    event = RunEvent.FromString(payload)
                    with self._lock:
                        self.events.append((event.kind, int(event.uav), event.text, arrived))

        def on_alive(sample) -> None:  # type: ignore[no-untyped-def]
            import zenoh

            role = keys.relative(str(sample.key_expr)).removeprefix("alive/")
            with self._lock:
                if sample.kind == zenoh.SampleKind.PUT:
                    self.alive.add(role)
                else:
                    self.alive.discard(role)

        self._subscribers = [
            self.session.declare_subscriber(keys.world, on_world),
            self.session.liveliness().declare_subscriber(
                f"{keys.root}/alive/**", on_alive, history=True
            ),
        ]

    @property
    def last_tick(self) -> int:
        with self._lock:
            return self.ticks[-1][0] if self.ticks else -1

    def has_event(self, kind: str, uav: int) -> bool:
        with self._lock:
            return any((k, u) == (kind, uav) for k, u, *_ in self.events)

    def is_alive(self, role: str) -> bool:
        with self._lock:
            return role in self.alive

    def wait_for_tick(self, tick: int, timeout_s: float) -> bool:
        return wait_until(lambda: self.last_tick >= tick, timeout_s, step_s=0.01)

    def close(self) -> None:
        for subscriber in self._subscribers:
            with contextlib.suppress(Exception):
                subscriber.undeclare()
        with contextlib.suppress(Exception):
            self.session.close()


@pytest.fixture
def watchers() -> Iterator[Callable[[str, str], RunWatcher]]:
    """Factory of :class:`RunWatcher`; every one is closed at teardown."""
    made: list[RunWatcher] = []

    def make(endpoint: str, run_id: str) -> RunWatcher:
        watcher = RunWatcher(endpoint, run_id)
        made.append(watcher)
        return watcher

    try:
        yield make
    finally:
        for watcher in made:
            watcher.close()


def wait_for_listening(run: Proc, timeout_s: float = 60.0) -> None:
    """Wait until ``sil run`` relays its world's "listening on" line."""
    ok = wait_until(lambda: "listening on" in run.stderr() or run.popen.poll() is not None,
                    timeout_s)
    assert ok and "listening on" in run.stderr(), (
        f"world not listening (status {run.popen.poll()}): {run.stderr()[-2000:]}"
    )


def start_listening_run(procs: Processes, run_id: str, log_path: Path,
                        *args: str) -> tuple[Proc, str]:
    """``sil run ARGS --json`` logging to ``log_path``, its world on a free loopback port;
    returns it once it listens, and the endpoint."""
    endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
    run = procs.start("sil run", "run", *args, "--log", str(log_path), "--run-id", run_id,
                      "--listen", endpoint, "--json")
    wait_for_listening(run)
    return run, endpoint


def wait_for_ready(world: Proc, timeout_s: float = 60.0) -> None:
    """Wait for ``sil world``'s ``ready`` line on stdout."""
    ok = wait_until(lambda: "ready " in world.stdout() or world.popen.poll() is not None,
                    timeout_s)
    assert ok and "ready " in world.stdout(), (
        f"world not ready (status {world.popen.poll()}): {world.stderr()[-2000:]}"
    )


# ------------------------------------------------------------------------------ helpers
def events_of(log_path: Path) -> list[RunEvent]:
    return [RunEvent.FromString(m.data) for m in read_log(log_path).messages(["event"])]


def payloads_by_topic(log_path: Path) -> dict[str, list[tuple[int, bytes]]]:
    """Every channel's ``(log time, payload)`` sequence."""
    out: dict[str, list[tuple[int, bytes]]] = defaultdict(list)
    for message in read_log(log_path).messages():
        out[message.topic].append((message.log_time_ns, message.data))
    return dict(out)


def states_of(log_path: Path, uav: int) -> list[VehicleState]:
    return [VehicleState.FromString(m.data)
            for m in read_log(log_path).messages([f"uav/{uav}/state"])]


def timings_of(log_path: Path, uav: int) -> list[Timing]:
    return [Timing.FromString(m.data) for m in read_log(log_path).messages([f"uav/{uav}/timing"])]


def attitude_ticks(log_path: Path, uav: int) -> list[int]:
    return [int(MavlinkFrame.FromString(m.data).tick)
            for m in read_log(log_path).messages([f"uav/{uav}/attitude_target"])]


def assert_one_line_error(proc: Proc) -> str:
    """Exit 2 with exactly one non-empty stderr line and no traceback."""
    lines = proc.stderr_lines()
    assert proc.popen.returncode == 2, (proc.popen.returncode, proc.stderr())
    assert "Traceback" not in proc.stderr(), proc.stderr()
    assert len(lines) == 1, f"expected one stderr line, got {len(lines)}:\n{proc.stderr()}"
    return lines[0]


def start_pieces(
    procs: Processes, run_id: str, log: Path, *world_args: str, uavs: int = 3
) -> tuple[str, Proc, Proc, dict[int, Proc]]:
    """``sil world`` on a free port, ``sil record`` and one ``sil controller`` per UAV."""
    endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
    world = procs.start("world", "world", "--listen", endpoint, "--run-id", run_id, "--case",
                        "2", "--uavs", str(uavs), *world_args)
    wait_for_ready(world)
    recorder = procs.start("recorder", "record", "--connect", endpoint, "--run", run_id,
                           "--log", str(log))
    controllers = {
        uav: procs.start(f"controller {uav}", "controller", "--uav", str(uav), "--connect",
                         endpoint, "--run", run_id)
        for uav in range(1, uavs + 1)
    }
    return endpoint, world, recorder, controllers


def controller_pids(run_id: str, uav: int) -> list[int]:
    """PIDs of the ``sil controller`` processes of UAV ``uav`` in run ``run_id``."""
    out = []
    for pid in pids_with(run_id):
        with contextlib.suppress(OSError):
            cmdline = Path(f"/proc/{pid}/cmdline").read_bytes().split(b"\0")
            if b"controller" in cmdline and cmdline[cmdline.index(b"--uav") + 1] == b"%d" % uav:
                out.append(pid)
    return out


def assert_nothing_left(run_id: str, timeout_s: float = 5.0) -> None:
    assert wait_until(lambda: not pids_with(run_id), timeout_s), (
        f"processes of run {run_id} still running: {pids_with(run_id)}"
    )


# ------------------------------------------------------------------------------ 1. nominal run
def test_three_uav_case2_run_logs_every_tick(procs: Processes, run_id: str, tmp_path: Path):
    duration = 10.0
    ticks = round(duration / PERIOD_S)
    log_path = tmp_path / "run.mcap"
    run = procs.run("sil run", "run", "--uavs", "3", "--case", "2", "--duration", "10",
                    "--log", str(log_path), "--json", "--run-id", run_id, timeout_s=90)
    assert run.popen.returncode == 0, run.stderr()
    summary = json.loads(run.stdout().strip().splitlines()[-1])
    assert summary["completed"] is True and summary["stop_reason"] == ""
    assert summary["log"] == str(log_path)
    assert any("end" in e and "completed" in e for e in summary["events"])
    assert [u["uav"] for u in summary["uavs"]] == [1, 2, 3]

    log = read_log(log_path)
    assert not log.truncated and not log.warnings
    counts = {topic: info.count for topic, info in log.channels.items()}
    assert counts["/clock"] == ticks
    for uav in (1, 2, 3):
        for leaf in ("state", "attitude_target", "diag", "inputs"):
            assert counts[f"/uav/{uav}/{leaf}"] == ticks, (uav, leaf, counts)
        assert [s.tick for s in states_of(log_path, uav)] == list(range(ticks))
        assert attitude_ticks(log_path, uav) == list(range(ticks))

    # SET_ATTITUDE_TARGET frames, addressed to their own UAV, everything used, unit quaternion.
    for uav in (1, 2, 3):
        codec = AttitudeTargetCodec(uav, MAX_THRUST_N)
        parser = mavlink2.MAVLink(None)
        for message in log.messages([f"uav/{uav}/attitude_target"]):
            frame = MavlinkFrame.FromString(message.data)
            assert frame.uav == uav
            decoded = codec.decode(frame.frame)
            assert decoded.target_system == uav and decoded.source_system == uav
            assert decoded.type_mask == 0
            raw = parser.decode(bytearray(frame.frame))
            assert raw.get_type() == "SET_ATTITUDE_TARGET"
            assert abs(float(np.linalg.norm(raw.q)) - 1.0) < 1e-5

    # HEARTBEAT of an onboard controller at 1 Hz of simulated time.
    every = round(1.0 / PERIOD_S)
    for uav in (1, 2, 3):
        beats = [Heartbeat.FromString(m.data)
                 for m in log.messages([f"uav/{uav}/heartbeat"])]
        assert [b.tick for b in beats] == list(range(0, ticks, every))
        parser = mavlink2.MAVLink(None)
        for beat in beats:
            raw = parser.decode(bytearray(beat.frame))
            assert raw.get_type() == "HEARTBEAT"
            assert raw.type == mavlink2.MAV_TYPE_ONBOARD_CONTROLLER
            assert raw.get_srcSystem() == uav

    # Metadata and the scenario attachment.
    command_line = log.metadata["run"]["command_line"]
    assert command_line.startswith("sil run --uavs 3 --case 2 --duration 10"), command_line
    assert run_id in command_line
    assert re.fullmatch(r"[0-9a-f]{40}(-dirty)?", log.metadata["run"]["git_revision"])
    versions = log.metadata["versions"]
    for package in ("python", "formation-sil", "eclipse-zenoh", "mcap", "numpy"):
        assert versions.get(package) not in (None, "", "not installed"), versions
    assert log.attachments["scenario.toml"] == (SCENARIO_DIR / "case2.toml").read_bytes()
    assert [e.kind for e in events_of(log_path)] == ["end"]


# ------------------------------------------------------------------------------ 2. determinism
def _comparable(log_path: Path) -> dict[str, list[tuple[int, bytes]]]:
    return {topic: seq for topic, seq in payloads_by_topic(log_path).items()
            if not re.fullmatch(r"/uav/[0-9]+/timing", topic)}


def test_runs_are_deterministic_and_equal_the_inprocess_run(procs: Processes, run_id: str,
                                                            tmp_path: Path):
    common = ("run", "--uavs", "3", "--case", "2", "--duration", "4", "--json")
    logs = [tmp_path / f"{name}.mcap" for name in ("a", "b", "inprocess")]
    runs = [
        procs.start("run a", *common, "--log", str(logs[0]), "--run-id", run_id),
        procs.start("run inprocess", *common, "--log", str(logs[2]), "--run-id", run_id,
                    "--inprocess"),
    ]
    for proc in runs:  # the in-process run flies while the first distributed one does
        assert proc.wait(90) == 0, proc.stderr()
    second = procs.run("run b", *common, "--log", str(logs[1]), "--run-id", run_id, timeout_s=90)
    assert second.popen.returncode == 0, second.stderr()

    a, b, inprocess = (_comparable(p) for p in logs)
    assert set(a) == set(b) == set(inprocess)
    assert len(a["/clock"]) == 80
    for topic in sorted(a):
        assert a[topic] == b[topic], f"{topic} differs between two distributed runs"
        assert a[topic] == inprocess[topic], f"{topic} differs between distributed and in-process"
    timing = {t: len(s) for t, s in payloads_by_topic(logs[0]).items() if t.endswith("/timing")}
    assert timing == {f"/uav/{u}/timing": 80 for u in (1, 2, 3)}


# ------------------------------------------------------------------------------ 3. lost controller
def test_killed_controller_fails_safe_and_the_others_fly_on(procs: Processes, run_id: str,
                                                            tmp_path: Path, watchers):
    log_path = tmp_path / "run.mcap"
    # 10 s, not 20: hovering level in case 2's constant disturbance, UAV 2 drifts 50 m from
    # its reference in ~14 s and the envelope check then stops the whole run.
    ticks = round(10 / PERIOD_S)
    endpoint, world, recorder, controllers = start_pieces(
        procs, run_id, log_path, "--duration", "10", "--tick-timeout", "5")
    watcher = watchers(endpoint, run_id)
    assert watcher.wait_for_tick(40, timeout_s=60), "the run did not start"
    killed_at = watcher.last_tick  # the world is at this tick or later
    controllers[2].signal(signal.SIGKILL)
    assert controllers[2].wait(5) == -signal.SIGKILL

    assert world.wait(60) == 0, world.stderr()
    assert recorder.wait(30) == 0, recorder.stderr()
    for uav in (1, 3):
        assert controllers[uav].wait(30) == 0, controllers[uav].stderr()

    log = read_log(log_path)
    assert not log.truncated
    lost = [e for e in events_of(log_path) if e.kind == "controller_lost"]
    assert [e.uav for e in lost] == [2], lost
    lost_tick = round(lost[0].time_s / PERIOD_S)
    assert killed_at <= lost_tick < ticks
    assert events_of(log_path)[-1].kind == "end" and events_of(log_path)[-1].text == "completed"
    states = states_of(log_path, 2)
    assert len(states) == ticks
    assert all(s.failsafe for s in states[lost_tick + 1:]), "UAV 2 not in failsafe after the loss"
    assert not any(s.failsafe for s in states[:killed_at])
    for uav in (1, 3):
        got = attitude_ticks(log_path, uav)
        missing = sorted(set(range(ticks)) - set(got))
        assert got == list(range(ticks)), (
            f"UAV {uav}: attitude targets of ticks {missing} not in the log "
            f"(diag count {log.channels[f'/uav/{uav}/diag'].count}, world exit 0)"
        )
        assert not any(s.failsafe for s in states_of(log_path, uav))
    # The log tells the story (sil info) and every command sent still follows from the states.
    info = procs.run("info", "info", str(log_path), "--json")
    assert info.popen.returncode == 0, info.stderr()
    faults = json.loads(info.stdout())["faults"]
    assert [(f["kind"], f["uav"]) for f in faults] == [("controller_lost", 2)]
    verify = procs.run("verify", "replay", "--verify", str(log_path))
    assert verify.popen.returncode == 0, verify.stdout() + verify.stderr()
    assert "0 different" in verify.stdout() and "reproduced without a recorded one" in \
        verify.stdout()


def test_killed_controller_with_fail_fast_stops_the_run(procs: Processes, run_id: str,
                                                        tmp_path: Path, watchers):
    log_path = tmp_path / "run.mcap"
    endpoint, world, recorder, controllers = start_pieces(
        procs, run_id, log_path, "--duration", "20", "--tick-timeout", "5", "--fail-fast")
    watcher = watchers(endpoint, run_id)
    assert watcher.wait_for_tick(40, timeout_s=60), "the run did not start"
    controllers[2].signal(signal.SIGKILL)

    status = world.wait(30)
    recorder.wait(30)
    for uav in (1, 3):
        controllers[uav].wait(30)
    kinds = [(e.kind, e.uav) for e in events_of(log_path)]
    assert ("controller_lost", 2) in kinds, kinds
    assert read_log(log_path).channels["/clock"].count < round(20 / PERIOD_S)
    assert status == 1, f"world exit {status} (expected 1, run stopped); events {kinds}"
    end = events_of(log_path)[-1]
    assert end.kind == "end" and end.text == "stopped", end


def test_hung_controller_with_fail_fast_stops_the_run(procs: Processes, run_id: str,
                                                      tmp_path: Path, watchers):
    """Lockstep: a paused controller is declared hung after --tick-timeout; fail-fast stops."""
    log_path = tmp_path / "run.mcap"
    endpoint, world, recorder, controllers = start_pieces(
        procs, run_id, log_path, "--duration", "20", "--tick-timeout", "1", "--fail-fast")
    watcher = watchers(endpoint, run_id)
    assert watcher.wait_for_tick(40, timeout_s=60), "the run did not start"
    controllers[2].signal(signal.SIGSTOP)
    try:
        status = world.wait(30)
        assert recorder.wait(30) == 0, recorder.stderr()
    finally:
        controllers[2].signal(signal.SIGCONT)
    events = events_of(log_path)
    kinds = [(e.kind, e.uav) for e in events]
    assert status == 1, (status, kinds)
    assert ("controller_lost", 2) in kinds and ("stopped", 0) in kinds, kinds
    assert "hung" in next(e.text for e in events if e.kind == "controller_lost")
    assert (events[-1].kind, events[-1].text) == ("end", "stopped")


# ------------------------------------------------------------------------------ 4. Ctrl-C
def test_sigint_to_sil_run_finalises_the_log_and_leaves_nothing(procs: Processes, run_id: str,
                                                                tmp_path: Path, watchers):
    log_path = tmp_path / "run.mcap"
    endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
    run = procs.start("sil run", "run", "--uavs", "3", "--case", "2", "--duration", "60",
                      "--log", str(log_path), "--run-id", run_id, "--listen", endpoint, "--json")
    wait_for_listening(run)
    watcher = watchers(endpoint, run_id)
    assert watcher.wait_for_tick(40, timeout_s=60), "the run did not start"
    children = [pid for pid in pids_with(run_id) if pid != run.pid]
    assert len(children) == 5, children  # world, recorder, 3 controllers
    sent = time.monotonic()
    run.signal(signal.SIGINT)
    assert run.wait(15) == 130, run.stderr()
    assert time.monotonic() - sent < 10.0
    log = read_log(log_path)
    assert log.truncated is False
    end = events_of(log_path)[-1]
    assert (end.kind, end.text) == ("end", "interrupted")
    assert 40 <= log.channels["/clock"].count < round(60 / PERIOD_S)
    assert_nothing_left(run_id)
    assert not [pid for pid in children if Path(f"/proc/{pid}").exists()]


# ------------------------------------------------------------------------------ 5. second claim
def test_second_controller_for_a_flown_uav_is_refused(procs: Processes, run_id: str,
                                                      tmp_path: Path, watchers):
    log_path = tmp_path / "run.mcap"
    endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
    ticks = round(30 / PERIOD_S)
    # Paced (6 s of wall time): lockstep would be over before the intruder has started up.
    run = procs.start("sil run", "run", "--uavs", "3", "--case", "2", "--duration", "30",
                      "--realtime", "5", "--log", str(log_path), "--run-id", run_id,
                      "--listen", endpoint, "--json")
    wait_for_listening(run)
    watcher = watchers(endpoint, run_id)
    assert watcher.wait_for_tick(10, timeout_s=60), "the run did not start"
    intruder = procs.run("intruder", "controller", "--uav", "1", "--connect", endpoint,
                         "--run", run_id, timeout_s=30)
    assert watcher.last_tick < ticks - 1, "the run ended before the intruder claimed UAV 1"
    line = assert_one_line_error(intruder)
    assert "refused" in line and "UAV 1" in line, line
    assert run.wait(60) == 0, run.stderr()
    summary = json.loads(run.stdout().strip().splitlines()[-1])
    assert summary["completed"] is True
    refused = [e for e in events_of(log_path) if e.kind == "claim_refused"]
    assert [e.uav for e in refused] == [1], refused
    # The rightful controller flew on to the end: a command for every tick, but for the states
    # it skipped when it fell behind the wall clock (it answers the newest; a loaded machine).
    flown = attitude_ticks(log_path, 1)
    skipped = max((t.states_skipped for t in timings_of(log_path, 1)), default=0)
    assert flown == sorted(set(flown)) and flown[-1] >= ticks - 1 - skipped, flown[-5:]
    assert ticks - len(flown) <= skipped, (ticks, len(flown), skipped)


def test_second_claim_during_startup_is_refused_and_logged(procs: Processes, run_id: str,
                                                           tmp_path: Path, watchers):
    """A duplicate that arrives while the world still waits for UAV 3's controller."""
    log_path = tmp_path / "run.mcap"
    endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
    world = procs.start("world", "world", "--listen", endpoint, "--run-id", run_id, "--case",
                        "2", "--uavs", "3", "--duration", "1")
    wait_for_ready(world)
    watcher = watchers(endpoint, run_id)
    recorder = procs.start("recorder", "record", "--connect", endpoint, "--run", run_id,
                           "--log", str(log_path))
    first = {uav: procs.start(f"controller {uav}", "controller", "--uav", str(uav),
                              "--connect", endpoint, "--run", run_id) for uav in (1, 2)}
    assert wait_until(lambda: watcher.is_alive("controller/1"), 30)
    intruder = procs.run("intruder", "controller", "--uav", "1", "--connect", endpoint,
                         "--run", run_id, timeout_s=30)
    line = assert_one_line_error(intruder)
    assert "refused" in line and "UAV 1" in line, line
    third = procs.start("controller 3", "controller", "--uav", "3", "--connect", endpoint,
                        "--run", run_id)
    # The world cannot know which of the two was the run's own: the run flies to its end,
    # then says so and fails (issue 22, 3: a refused legitimate controller fails loudly).
    assert world.wait(60) == 1, world.stderr()
    assert "a claim of UAV 1 was refused" in world.stderr()
    for proc in (recorder, third, *first.values()):
        assert proc.wait(30) == 0, (proc.name, proc.stderr())
    kinds = [(e.kind, e.uav) for e in events_of(log_path)]
    assert ("claim_refused", 1) in kinds, f"refusal not logged; events {kinds}"
    assert ("contested", 0) in kinds and ("end", 0) in kinds, kinds
    assert [e.text for e in events_of(log_path) if e.kind == "end"] == ["stopped"]


# ------------------------------------------------------------------------------ 6. world killed
def test_killed_world_makes_everyone_exit(procs: Processes, run_id: str, tmp_path: Path,
                                          watchers):
    log_path = tmp_path / "run.mcap"
    endpoint, world, recorder, controllers = start_pieces(
        procs, run_id, log_path, "--duration", "60")
    watcher = watchers(endpoint, run_id)
    assert watcher.wait_for_tick(40, timeout_s=60), "the run did not start"
    world.signal(signal.SIGKILL)
    world.wait(5)
    killed = time.monotonic()
    for proc in (recorder, *controllers.values()):
        status = proc.wait(10)
        assert status == 3, (proc.name, status, proc.stderr())  # 3: the world was lost
        assert "the world is gone" in proc.stderr(), proc.stderr()
    assert time.monotonic() - killed < 8.0
    log = read_log(log_path)  # finalised or truncated: readable either way
    messages = list(log.messages())
    clock = [m for m in messages if m.topic == "/clock"]
    assert len(clock) < round(60 / PERIOD_S)
    assert events_of(log_path)[-1].kind == "world_lost"  # the recorder says why it ends
    assert_nothing_left(run_id)


def _child(run_id: str, role: str) -> int:
    pids = [pid for pid in pids_with(f"-m sil.cli {role} ") if pid in pids_with(run_id)]
    assert len(pids) == 1, (role, pids)
    return pids[0]


@pytest.mark.parametrize("role", ["world", "record"])
def test_a_killed_process_is_named_with_its_signal_and_exit_3(procs: Processes, run_id: str,
                                                              tmp_path: Path, watchers,
                                                              role: str) -> None:
    """Issue 15, 12: SIGKILL to the world or the recorder of a ``sil run``: one line says which
    process died and how, the exit status is 3, the log is readable, and it says why it ends
    where the other process can (the recorder logs the world's loss; the world, losing its
    recorder, says so and flies on)."""
    log_path = tmp_path / "run.mcap"
    run, endpoint = start_listening_run(procs, run_id, log_path, "--uavs", "3", "--case", "1",
                                        "--duration", "20", "--realtime", "4")
    watcher = watchers(endpoint, run_id)
    assert watcher.wait_for_tick(40, timeout_s=60), "the run did not start"
    os.kill(_child(run_id, role), signal.SIGKILL)
    assert run.wait(90) == 3, run.stderr()
    who = "the world" if role == "world" else "the recorder"
    assert f"sil run: {who} was killed by SIGKILL (signal 9)" in run.stderr(), run.stderr()
    assert "Traceback" not in run.stderr()
    events = events_of(log_path)  # readable to its last chunk
    if role == "world":
        assert events[-1].kind == "world_lost"
    else:
        assert "the recorder is gone" in run.stderr()
        assert watcher.last_tick >= round(20 / PERIOD_S) - 2  # the world flew on to the end
    assert_nothing_left(run_id)


# ------------------------------------------------------------------------------ 7. bad input
BAD_SCENARIO = (SCENARIO_DIR / "case2.toml").read_text() + "\n[bogus]\nwhat = 1\n"


@pytest.mark.parametrize("case", ["case7", "uavs0", "no-scenario", "unknown-key", "bad-log",
                                  "busy-port"])
def test_bad_input_is_one_line_and_exit_2(procs: Processes, tmp_path: Path, case: str):
    run_id = unique_run_id(f"bad-{case}")
    procs.run_ids.append(run_id)
    args = ["run", "--duration", "2", "--run-id", run_id, "--log", str(tmp_path / "x.mcap")]
    holder = None
    if case == "case7":
        args += ["--case", "7"]
    elif case == "uavs0":
        args += ["--uavs", "0"]
    elif case == "no-scenario":
        args += ["--scenario", "/nonexistent.toml"]
    elif case == "unknown-key":
        scenario = tmp_path / "bad.toml"
        scenario.write_text(BAD_SCENARIO)
        args += ["--scenario", str(scenario)]
    elif case == "bad-log":
        args[args.index("--log") + 1] = "/proc/forbidden/x.mcap"
    else:
        holder = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        holder.bind(("127.0.0.1", 0))
        holder.listen()
        args += ["--listen", f"tcp/127.0.0.1:{holder.getsockname()[1]}"]
    try:
        proc = procs.run(case, *args, timeout_s=60)
    finally:
        if holder is not None:
            holder.close()
    line = assert_one_line_error(proc)
    assert line.startswith("sil run: error: ") or line.startswith("sil: error: "), line
    expected = {"case7": "invalid choice: '7'", "uavs0": "--uavs",
                "no-scenario": "/nonexistent.toml",
                "unknown-key": "bogus", "bad-log": "/proc/forbidden/x.mcap",
                "busy-port": "tcp/127.0.0.1:"}[case]
    assert expected in line, line
    assert_nothing_left(run_id)


# ------------------------------------------------------------------------------ 8. realtime
def test_realtime_paces_the_flight_to_the_wall_clock(procs: Processes, run_id: str,
                                                     tmp_path: Path, watchers):
    log_path = tmp_path / "run.mcap"
    run, endpoint = start_listening_run(procs, run_id, log_path, "--uavs", "3", "--case", "2",
                                        "--duration", "4", "--realtime", "5")
    watcher = watchers(endpoint, run_id)
    assert run.wait(60) == 0, run.stderr()
    assert json.loads(run.stdout().strip().splitlines()[-1])["completed"] is True
    ticks = dict(watcher.ticks)
    ends = [t for kind, _, _, t in watcher.events if kind == "end"]
    assert 0 in ticks and ends, (sorted(ticks)[:3], watcher.events)
    # 80 ticks at 5x real time: 0.8 s from tick 0's clock to the end.
    assert ends[0] - ticks[0] >= 0.8 - 0.02, ends[0] - ticks[0]
    assert read_log(log_path).channels["/clock"].count == 80


def test_paused_controller_enters_failsafe_in_realtime(procs: Processes, run_id: str,
                                                       tmp_path: Path, watchers):
    log_path = tmp_path / "run.mcap"
    endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
    run = procs.start("sil run", "run", "--uavs", "3", "--case", "2", "--duration", "6",
                      "--realtime", "2", "--command-timeout", "0.5", "--log", str(log_path),
                      "--run-id", run_id, "--listen", endpoint, "--json")
    wait_for_listening(run)
    watcher = watchers(endpoint, run_id)
    assert wait_until(lambda: len(controller_pids(run_id, 2)) == 1, 30)
    pid = controller_pids(run_id, 2)[0]
    assert watcher.wait_for_tick(20, timeout_s=60), "the run did not start"
    try:
        os.kill(pid, signal.SIGSTOP)
        paused_tick = watcher.last_tick
        assert wait_until(lambda: watcher.has_event("failsafe", 2), 5.0), watcher.events
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.kill(pid, signal.SIGCONT)
    assert run.wait(60) == 0, run.stderr()
    failsafe = [e for e in events_of(log_path) if e.kind == "failsafe"]
    assert [e.uav for e in failsafe] == [2], failsafe
    # Paused at tick >= 20 (1 s): failsafe after 0.5 s of simulated time without commands.
    assert 1.0 <= failsafe[0].time_s <= paused_tick * PERIOD_S + 0.5 + 0.3, failsafe
    assert any(s.failsafe for s in states_of(log_path, 2))
    assert not any(s.failsafe for s in states_of(log_path, 1))


def test_a_paused_controller_is_logged_held_then_late_for_its_uav_only(
        procs: Processes, run_id: str, tmp_path: Path, watchers) -> None:
    """UAV 2's controller stopped (SIGSTOP) for 1 s of wall time at 2x: 40 ticks go by without
    its commands (2 s of simulated time, less than the 3 s command timeout).  The log says so
    with one burst (onset, closing with counts, totals) and the summary shows the totals."""
    log_path = tmp_path / "run.mcap"
    run, endpoint = start_listening_run(procs, run_id, log_path, "--uavs", "2", "--case", "1",
                                        "--duration", "8", "--realtime", "2")
    watcher = watchers(endpoint, run_id)
    assert wait_until(lambda: len(controller_pids(run_id, 2)) == 1, 30)
    pid = controller_pids(run_id, 2)[0]
    assert watcher.wait_for_tick(40, timeout_s=60), "the run did not start"
    try:
        os.kill(pid, signal.SIGSTOP)
        stopped_tick = watcher.last_tick
        time.sleep(1.0)
    finally:
        os.kill(pid, signal.SIGCONT)
    resumed_tick = watcher.last_tick
    assert run.wait(60) == 0, run.stderr()
    paused_ticks = resumed_tick - stopped_tick  # ~40: 1 s at 2x, 20 ticks per simulated s
    assert 36 <= paused_ticks <= 46, (stopped_tick, resumed_tick)

    events = events_of(log_path)
    # UAV 2's burst begins when it was stopped (a hiccup of this shared machine elsewhere in
    # the run may make a burst of a tick or two, of either UAV: those are not the pause's).
    bursts = [e for e in events if e.kind in ("commands_late", "commands_on_time")]
    onsets = [i for i, e in enumerate(bursts) if (e.kind, e.uav) == ("commands_late", 2)
              and abs(e.time_s / PERIOD_S - stopped_tick) <= 3]
    assert len(onsets) == 1, (stopped_tick, bursts)
    onset = bursts[onsets[0]]
    closing = next(e for e in bursts[onsets[0]:] if (e.kind, e.uav) == ("commands_on_time", 2))
    assert onset.text.endswith("no command: the previous target held"), onset.text
    assert closing.text.startswith("on time again from tick "), closing.text
    pause = CommandCounts.from_text(closing.text)
    # Held from the stop until its first answer after the resume.
    assert paused_ticks - 4 <= pause.held <= paused_ticks + 4, (pause, paused_ticks)
    assert pause.longest_hold_ticks == pause.held and pause.failsafe == 0, pause
    # The rule: a controller that falls behind answers the newest state and skips the rest.
    # The pause's backlog is skipped by the controller (counted in its timing), so the world
    # gets a command or two for the paused ticks, not one per tick, and none flown stale.
    skipped_by_controller = max(timing.states_skipped for timing in timings_of(log_path, 2))
    assert paused_ticks - 6 <= skipped_by_controller <= paused_ticks + 2, (
        skipped_by_controller, paused_ticks)
    assert pause.late + pause.skipped <= 3, pause
    assert pause.most_late_ticks <= 3, pause
    assert "skipped" in run.stderr() and "older states to answer the newest" in run.stderr()
    totals = {e.uav: CommandCounts.from_text(e.text) for e in events
              if e.kind == "command_totals"}
    assert set(totals) == {1, 2}, totals
    assert totals[2].held >= pause.held and totals[2].longest_hold_ticks == pause.held, totals
    assert totals[1].held + totals[1].late <= 2, totals  # UAV 1 flew on: its own commands
    assert not [e for e in events if e.kind == "failsafe"]

    summary = json.loads(run.stdout().strip().splitlines()[-1])
    assert [row["commands"] for row in summary["uavs"]] == [totals[1].as_dict(),
                                                            totals[2].as_dict()]
    assert summary["world_overruns"]["ticks"] == 160
    info = procs.run("info", "info", str(log_path), timeout_s=60)
    assert info.popen.returncode == 0, info.stderr()
    table = info.stdout()[info.stdout().index("commands not on time"):]
    row = next(line for line in table.splitlines() if re.match(r"\W+2\W", line))
    assert [int(n) for n in re.findall(r"\d+", row)] == [2, *totals[2].as_dict().values()], row


def test_sigint_to_an_in_process_run_stops_between_ticks_with_a_readable_log(
    procs: Processes, tmp_path: Path
) -> None:
    """Ctrl-C lands between two ticks, never inside a log write; repeated at different moments."""
    for attempt, delay_s in enumerate((2.5, 3.2, 3.9)):
        log_path = tmp_path / f"inprocess-{attempt}.mcap"
        # 12 UAVs: a flight of several seconds, so that the signal lands mid-flight
        run = procs.start(f"sil run {attempt}", "run", "--inprocess", "--case", "2",
                          "--uavs", "12", "--log", str(log_path), "--json")
        time.sleep(delay_s)
        assert run.popen.poll() is None, run.stderr()  # type: ignore[attr-defined]
        run.signal(signal.SIGINT)
        assert run.wait(30) == 130, run.stderr()
        log = read_log(log_path)
        assert log.truncated is False, attempt
        assert 0 < log.channels["/clock"].count < round(60 / PERIOD_S)


def test_a_controller_finds_the_only_run_without_its_id(procs: Processes, run_id: str,
                                                        tmp_path: Path) -> None:
    """``sil controller`` without ``--run`` discovers the one run it reaches (the world
    answers a ``sil/*/info`` query under its own run's key, not the wildcard's)."""
    endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
    world = procs.start("world", "world", "--listen", endpoint, "--run-id", run_id, "--case",
                        "1", "--uavs", "1", "--duration", "1")
    wait_for_ready(world)
    recorder = procs.start("recorder", "record", "--connect", endpoint, "--run", run_id,
                           "--log", str(tmp_path / "found.mcap"))
    controller = procs.start("controller", "controller", "--uav", "1", "--connect", endpoint)
    assert world.wait(60) == 0, world.stderr()
    assert controller.wait(30) == 0, controller.stderr()
    assert recorder.wait(30) == 0, recorder.stderr()
    assert attitude_ticks(tmp_path / "found.mcap", 1) == list(range(20))
