"""Ctrl-C and SIGTERM at every moment of a run's start-up and end (issue 15, item 8).

Each moment has one outcome: exit 130 within seconds, one line on stderr and no traceback, the
log either absent or a readable MCAP that says why it ends, and no process of the run left.
The moments are reached by watching the run from outside (its stderr, its log file), not by
sleeping for a guessed time.  Both signals take the same path once ours (the entry point sets
one handler for both); the slower moments are tried with one each, for the suite's time.
"""

from __future__ import annotations

import contextlib
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from sil_processes import SIL, WORK_DIR, Proc, Processes, wait_until
from test_distributed import assert_nothing_left, events_of

from sil.logs.reader import read_log

STOP_SIGNALS = [signal.SIGINT, signal.SIGTERM]


def _catches(pid: int, signum: int) -> bool:
    """Whether process ``pid`` has a handler for ``signum`` (its ``SigCgt`` mask)."""
    try:
        status = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return False
    mask = next(line.split()[1] for line in status.splitlines() if line.startswith("SigCgt:"))
    return bool(int(mask, 16) >> (signum - 1) & 1)


def _threads(pid: int) -> list[str]:
    """The names of process ``pid``'s threads (Zenoh's runtime names its own)."""
    names = []
    for task in Path(f"/proc/{pid}/task").glob("*"):
        with contextlib.suppress(OSError):
            names.append((task / "comm").read_text().strip())
    return names


def _start_run(procs: Processes, run_id: str, log_path: Path) -> Proc:
    return procs.start("sil run", "run", "--uavs", "3", "--case", "2", "--duration", "5",
                       "--log", str(log_path), "--run-id", run_id)


def _assert_stopped_cleanly(run: Proc, sent: float, run_id: str) -> None:
    status = run.wait(20)
    took = time.monotonic() - sent
    stderr = run.stderr()
    assert status == 130, stderr
    assert took < 5.0, f"exit took {took:.1f} s"
    assert "Traceback" not in stderr and "KeyboardInterrupt" not in stderr, stderr
    assert_nothing_left(run_id)


def _assert_log_absent_or_says_why(log_path: Path) -> None:
    """The log does not exist, or is a readable MCAP whose last event says why it ends."""
    if not log_path.exists():
        return
    log = read_log(log_path)
    assert not log.truncated and not log.warnings, log.warnings
    kinds = [(e.kind, e.text) for e in events_of(log_path)]
    assert kinds and kinds[-1][0] in ("end", "recorder_stopped", "world_lost"), kinds
    info = subprocess.run([*SIL, "info", str(log_path)], capture_output=True, text=True,
                          timeout=60, cwd=WORK_DIR)
    assert info.returncode == 0, info.stderr
    assert "completed" not in info.stdout.splitlines()[1], info.stdout  # stopped, not completed


@pytest.mark.parametrize("signum", STOP_SIGNALS, ids=lambda s: signal.Signals(s).name)
def test_a_signal_while_sil_loads_is_one_line_and_exit_130(procs: Processes, run_id: str,
                                                          tmp_path: Path, signum: int) -> None:
    """Within its imports, as soon as it has a handler (the first ~0.02 s are the
    interpreter's own, before any line of ours can run: there the signal's default action
    ends it, before anything is written)."""
    log_path = tmp_path / "run.mcap"
    run = _start_run(procs, run_id, log_path)
    # SIGTERM's handler is ours (Python installs one for SIGINT itself, before our first line).
    assert wait_until(lambda: _catches(run.pid, signal.SIGTERM), 30, step_s=0.001)
    sent = time.monotonic()
    run.signal(signum)
    _assert_stopped_cleanly(run, sent, run_id)
    assert run.stderr_lines() == ["sil run: interrupted"], run.stderr()
    assert not log_path.exists()


@pytest.mark.parametrize("signum", [signal.SIGTERM], ids=lambda s: signal.Signals(s).name)
def test_a_signal_once_the_world_listens_leaves_no_log_or_a_readable_one(
        procs: Processes, run_id: str, tmp_path: Path, signum: int) -> None:
    """The world listens; the recorder and the controllers are still connecting."""
    log_path = tmp_path / "run.mcap"
    run = _start_run(procs, run_id, log_path)
    assert wait_until(lambda: "listening on" in run.stderr(), 60), run.stderr()
    sent = time.monotonic()
    run.signal(signum)
    _assert_stopped_cleanly(run, sent, run_id)
    lines = run.stderr_lines()
    assert len(lines) == 2, lines  # the world's endpoint, then how the run ended
    if not log_path.exists():
        assert lines[-1] == ("sil run: interrupted before the recorder opened the log: no log "
                             "written")
    _assert_log_absent_or_says_why(log_path)


@pytest.mark.parametrize("signum", [signal.SIGINT], ids=lambda s: signal.Signals(s).name)
def test_a_signal_as_the_log_is_opened_leaves_a_readable_log(procs: Processes, run_id: str,
                                                             tmp_path: Path,
                                                             signum: int) -> None:
    log_path = tmp_path / "run.mcap"
    run = _start_run(procs, run_id, log_path)
    assert wait_until(log_path.exists, 60, step_s=0.002), run.stderr()
    sent = time.monotonic()
    run.signal(signum)
    _assert_stopped_cleanly(run, sent, run_id)
    assert log_path.stat().st_size > 0
    _assert_log_absent_or_says_why(log_path)


def test_the_world_stopped_before_its_first_tick_ends_its_log_interrupted(
        procs: Processes, run_id: str, tmp_path: Path) -> None:
    """A world waiting for a controller that never comes, with a recorder: the log holds no
    tick, says "interrupted" (it said "completed"), and its summary is a line, not a crash."""
    from sil.wire.transport import Keys, free_loopback_port, open_session

    endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
    log_path = tmp_path / "run.mcap"
    world = procs.start("world", "world", "--listen", endpoint, "--run-id", run_id,
                        "--uavs", "1", "--case", "1")
    assert wait_until(lambda: "listening on" in world.stderr(), 60), world.stderr()
    recorder = procs.start("recorder", "record", "--connect", endpoint, "--run", run_id,
                           "--log", str(log_path))
    session = open_session("client", connect=[endpoint])
    try:  # the recorder's token comes after its subscriptions: it will hear the world's end
        assert wait_until(lambda: bool(list(session.liveliness().get(
            Keys(run_id).alive("recorder"), timeout=1.0))), 60), recorder.stderr()
    finally:
        session.close()
    world.signal(signal.SIGINT)
    assert world.wait(20) == 130, world.stderr()
    assert recorder.wait(20) == 0, recorder.stderr()
    assert [(e.kind, e.text) for e in events_of(log_path)][-1] == ("end", "interrupted")
    info = subprocess.run([*SIL, "info", str(log_path)], capture_output=True, text=True,
                          timeout=60, cwd=WORK_DIR)
    assert info.returncode == 0, info.stderr
    assert "metrics per UAV: none, no tick was flown (the run ended interrupted)" in info.stdout


@pytest.mark.parametrize("role", ["controller", "record"])
def test_a_process_connecting_to_an_absent_world_stops_at_once(procs: Processes,
                                                               tmp_path: Path,
                                                               role: str) -> None:
    """Zenoh's connect blocks for 10 s in Rust, where Python runs no handler: the open is
    waited for in a way a signal interrupts."""
    from sil.wire.transport import free_loopback_port

    args = (["--uav", "1"] if role == "controller" else ["--log", str(tmp_path / "x.mcap")])
    proc = procs.start(role, role, "--connect", f"tcp/127.0.0.1:{free_loopback_port()}",
                       "--run", "nobody-home", *args)
    # Zenoh's network thread exists: the process is inside the connect.
    assert wait_until(lambda: "net-0" in _threads(proc.pid), 30), proc.stderr()
    time.sleep(0.5)
    assert proc.popen.poll() is None, proc.stderr()
    sent = time.monotonic()
    proc.signal(signal.SIGTERM)
    assert proc.wait(20) == 130, proc.stderr()
    assert time.monotonic() - sent < 2.0
    assert proc.stderr_lines() == [f"sil {role}: interrupted"], proc.stderr()
    assert not (tmp_path / "x.mcap").exists()


@pytest.mark.parametrize("delay_s", [0.0, 0.005, 0.02])
def test_a_signal_after_the_summary_is_the_run_status_not_a_kill(tmp_path: Path,
                                                                  delay_s: float) -> None:
    """The summary printed, the process ending: a SIGTERM now ends it with the run's status
    (0), or as interrupted (130) if it lands in the summary's last write, never by the signal
    itself (it was -15, with nothing said, in the 0.17 s of the interpreter's teardown)."""
    log_path = tmp_path / "run.mcap"
    run = subprocess.Popen([*SIL, "run", "--inprocess", "--uavs", "1", "--case", "1",
                            "--duration", "0.5", "--log", str(log_path)],
                           stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                           cwd=WORK_DIR)
    try:
        assert run.stdout is not None and run.stderr is not None
        for line in run.stdout:
            if line.startswith("log: "):  # the summary's last line
                time.sleep(delay_s)
                run.send_signal(signal.SIGTERM)
                break
        status = run.wait(20)
        stderr = run.stderr.read()
    finally:
        run.kill()
        run.wait()
    assert status in (0, 130), (status, stderr)
    assert "Traceback" not in stderr, stderr
    assert read_log(log_path).channels["/clock"].count == 10


if __name__ == "__main__":
    sys.exit(pytest.main([__file__]))
