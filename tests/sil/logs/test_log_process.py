"""A flight log written by a process of its own (:mod:`sil.logs.log_process`): the same bytes as
written in the flight's thread, complete after the flight's process is killed (``kill -9``) or
interrupted, and the writer's errors (a full disk, a bad message) raised in the flight."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from sil_processes import WORK_DIR, wait_until
from test_disk_full import small_disk  # noqa: F401 - a fixture: a small tmpfs of its own

from sil.logs.log_process import LogProcess
from sil.logs.reader import read_log
from sil.logs.recording import DiskFullError, FlightRecorder
from sil.logs.tick_log import TickOrderedLog

PERIOD_S = 0.05
#: Flies Case 2 with 3 UAVs logged through a LogProcess to argv[1] for argv[2] s; says
#: "writer <pid>" once the log has started and "tick <k>" every 20 ticks.
FLIGHT = """
import os, sys
from pathlib import Path
from sil.logs.log_process import LogProcess
from sil.processes.recorder_node import open_run_log
from sil.simulation.closed_loop import fly_in_process
from sil.wire.runspec import RunSpec

spec = RunSpec.create(case=2, n_uavs=3, controller="impc", tuning="default",
                      solver="active-set", run_id="killed", duration_s=float(sys.argv[2]))
log = LogProcess(open_run_log(Path(sys.argv[1]), spec, {}))
print("writer", log.pid, flush=True)

def sink(tick, publications):
    for pub in publications:
        log.add(tick, pub.topic, pub.payload)
    log.flush_before(tick + 1)
    if tick % 20 == 0:
        print("tick", tick, flush=True)

fly_in_process(spec.scenario(), spec.tuning_object(), 3, "impc", duration_s=spec.duration_s,
               sink=sink)
log.close()
print("closed", flush=True)
"""


def _feed(duration_s: float = 3.0) -> list[tuple[int, list[tuple[str, bytes]]]]:
    """A real flight's publications, tick by tick (Case 2, 3 UAVs)."""
    from controller.tunings import get_tuning
    from sil.experiment.scenario_files import load_case
    from sil.simulation.closed_loop import fly_in_process

    ticks: list[tuple[int, list[tuple[str, bytes]]]] = []
    fly_in_process(load_case("2"), get_tuning("default"), 3, "impc", duration_s=duration_s,
                   sink=lambda k, pubs: ticks.append((k, [(p.topic, p.payload) for p in pubs])))
    return ticks


def _log(path: Path, chunk_size: int = 32 * 1024) -> TickOrderedLog:
    offsets = [[0.0, 0.0, 0.0], [2.0, 0.0, 0.0], [0.0, 2.0, 0.0]]
    recorder = FlightRecorder(path, metadata={"run": {"command_line": "test"}},
                              attachments={"scenario.toml": b"x = 1\n"}, n_uavs=3,
                              formation_offsets_m=offsets, chunk_size=chunk_size)
    return TickOrderedLog(recorder, PERIOD_S)


def _write(log: TickOrderedLog | LogProcess,
           ticks: list[tuple[int, list[tuple[str, bytes]]]]) -> None:
    """The calls of ``sil run --inprocess``'s sink, with one message of tick 10 handed in late
    (at tick 12) and the last tick left for :meth:`close` to write."""
    late = ticks[10][1][-1]
    for k, publications in ticks:
        for topic, payload in publications:
            if (k, (topic, payload)) != (10, late):
                log.add(k, topic, payload)
        if k == 12:
            log.add(10, *late)
        if k < ticks[-1][0]:
            log.flush_before(k + 1)
    log.close()


def test_the_writer_process_writes_the_bytes_of_the_flights_thread(tmp_path: Path) -> None:
    ticks = _feed()
    in_thread, in_process = tmp_path / "thread.mcap", tmp_path / "process.mcap"
    _write(_log(in_thread), ticks)
    writer = LogProcess(_log(in_process))
    assert writer.pid > 0
    _write(writer, ticks)
    assert writer.pid == 0 and writer.writer_cpu_s > 0.0  # written by the child, reaped
    assert in_thread.read_bytes() == in_process.read_bytes()
    log = read_log(in_process)
    assert not log.truncated and not log.warnings
    clocks = sum(topic == "clock" for _, publications in ticks for topic, _ in publications)
    assert log.channels["/clock"].count == clocks > 50


def test_a_bad_message_is_raised_in_the_flight_and_the_log_ends_complete(
        tmp_path: Path) -> None:
    ticks = _feed(1.0)
    path = tmp_path / "bad.mcap"
    writer = LogProcess(_log(path))
    for topic, payload in ticks[0][1]:
        writer.add(0, topic, payload)
    writer.flush_before(1)
    writer.add(1, "uav/9/state", ticks[0][1][0][1])  # UAV 9 of 3
    deadline = time.monotonic() + 10
    with pytest.raises(ValueError, match=r"UAVs are numbered 1\.\.3"):
        while time.monotonic() < deadline:  # said by the child, raised a call or two later
            writer.flush_before(2)
            time.sleep(0.01)
    assert writer.closed
    writer.add(2, *ticks[0][1][0])  # dropped, as by a closed log
    writer.close()
    log = read_log(path)
    assert not log.truncated and not log.warnings
    assert log.channels["/clock"].count == 1


def _clock_ticks(path: Path) -> list[int]:
    return [round(m.log_time_ns / (PERIOD_S * 1e9)) for m in read_log(path).messages(["clock"])]


def _gone(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return True
    return state in ("Z", "X")  # a zombie has exited (nothing here may reap an orphan)


@pytest.mark.parametrize("how", [signal.SIGKILL, signal.SIGINT], ids=["kill-9", "ctrl-c"])
def test_a_flight_killed_or_interrupted_mid_run_leaves_a_complete_log(
        tmp_path: Path, how: signal.Signals) -> None:
    """``kill -9`` of the flight: its writer ends the log with every tick it was handed, and
    exits; Ctrl-C (SIGINT to the whole process group) interrupts the flight, not the writer,
    which ends the log as the flight unwinds."""
    path = tmp_path / "killed.mcap"
    flight = subprocess.Popen([sys.executable, "-c", FLIGHT, str(path), "60"], cwd=WORK_DIR,
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                              start_new_session=True)
    try:
        assert flight.stdout is not None
        writer = int(flight.stdout.readline().split()[1])
        for line in flight.stdout:
            if line.startswith("tick") and int(line.split()[1]) >= 200:
                break
        if how == signal.SIGKILL:
            flight.kill()
        else:
            os.killpg(flight.pid, signal.SIGINT)
        flight.wait(30)
        assert wait_until(lambda: _gone(writer), 30), "the writer process did not end"
    finally:
        if flight.poll() is None:
            flight.kill()
        flight.wait()
    if how == signal.SIGKILL:
        assert flight.returncode == -signal.SIGKILL
    else:
        assert "KeyboardInterrupt" in (flight.stderr.read() if flight.stderr else "")
    log = read_log(path)
    assert not log.truncated and not log.warnings and not log.corrupt_chunks, log.warnings
    ticks = _clock_ticks(path)
    assert len(ticks) > 200 and ticks == list(range(len(ticks)))  # every tick, none missing
    assert len(ticks) < 1200  # stopped mid-run
    for uav in (1, 2, 3):
        assert log.channels[f"/uav/{uav}/state"].count in (len(ticks), len(ticks) + 1)


def test_a_full_disk_is_raised_in_the_flight_with_a_complete_log(
        small_disk: Path) -> None:  # noqa: F811 - the fixture
    ticks = _feed(20.0)  # 0.93 MiB: more than the disk has room for, with the reserve
    path = small_disk / "full.mcap"
    writer = LogProcess(_log(path, chunk_size=256 * 1024))
    with pytest.raises(DiskFullError, match=r"the disk is full: the flight log .* ends at t = "):
        _write(writer, ticks)
    assert writer.closed
    writer.close()
    log = read_log(path)
    assert not log.truncated and not log.warnings, log.warnings
    last = list(log.messages(["event"]))[-1]
    assert b"disk_full" in last.data


if __name__ == "__main__":
    sys.exit(pytest.main([__file__]))
