"""A disk that fills during a run (issue 15, item 10), on a small tmpfs of its own.

The outcome is one line per process that saw it, a documented exit status (3), and a log that
ends complete where the disk filled (a reserve held past its end lets it finish: summary,
footer and a ``disk_full`` event), so it reads without a warning.  In the distributed run the
world flies on unrecorded and says so; the in-process run stops there.  A disk too full to start
a log leaves no file.  The tests need to mount a tmpfs (root, or CAP_SYS_ADMIN) and skip, saying
so, where they cannot.
"""

from __future__ import annotations

import subprocess
import uuid
from collections.abc import Iterator
from pathlib import Path

import pytest
from sil_processes import SIL, WORK_DIR, Processes
from test_distributed import assert_nothing_left, events_of

from sil.logs.reader import read_log

#: Case 2 with 3 UAVs writes 0.93 MiB in 20 s; the log's reserve is 0.75 MiB.
ROOM = "1500k"
TOO_SMALL = "400k"


def _mount(size: str) -> Iterator[Path]:
    where = Path("/tmp") / f"sil-disk-full-{uuid.uuid4().hex[:8]}"
    where.mkdir()
    mounted = subprocess.run(["mount", "-t", "tmpfs", "-o", f"size={size}", "tmpfs", str(where)],
                             capture_output=True, text=True)
    if mounted.returncode != 0:
        where.rmdir()
        pytest.skip(f"cannot mount a {size} tmpfs here (needs root or CAP_SYS_ADMIN): "
                    f"{mounted.stderr.strip()}")
    try:
        yield where
    finally:
        subprocess.run(["umount", "-l", str(where)], capture_output=True)
        where.rmdir()


@pytest.fixture
def small_disk() -> Iterator[Path]:
    """A tmpfs with room for most of a 20 s Case 2 log, not all of it."""
    yield from _mount(ROOM)


@pytest.fixture
def full_disk() -> Iterator[Path]:
    """A tmpfs without room for a log's reserve."""
    yield from _mount(TOO_SMALL)


def _sil(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([*SIL, *args], capture_output=True, text=True, timeout=180,
                          cwd=WORK_DIR)


def _assert_complete_and_says_why(log_path: Path) -> None:
    log = read_log(log_path)
    assert not log.truncated and not log.warnings and not log.corrupt_chunks, log.warnings
    last = events_of(log_path)[-1]
    assert last.kind == "disk_full", [(e.kind, e.text) for e in events_of(log_path)]
    info = _sil("info", str(log_path))
    assert info.returncode == 0, info.stderr
    assert "stopped: the disk is full" in info.stdout, info.stdout


def test_a_disk_full_mid_run_ends_a_complete_log_and_the_world_flies_on(
        procs: Processes, run_id: str, small_disk: Path) -> None:
    log_path = small_disk / "run.mcap"
    run = procs.run("sil run", "run", "--uavs", "3", "--case", "2", "--duration", "20",
                    "--log", str(log_path), "--run-id", run_id)
    stderr = run.stderr()
    assert run.popen.returncode == 3, stderr
    assert "Traceback" not in stderr, stderr
    recorder = [line for line in run.stderr_lines() if line.startswith("sil record")]
    assert len(recorder) == 1, stderr
    assert recorder[0].startswith(f"sil record: error: the disk is full: the flight log "
                                  f"{log_path} ends at t = ")
    assert recorder[0].endswith("; the run flies on unrecorded")
    assert ("sil run: the recorder could not write the log on; the flight flew on unrecorded"
            in run.stderr_lines())
    assert "stopped early: the disk is full" in run.stdout()  # the summary of what was logged
    _assert_complete_and_says_why(log_path)
    assert_nothing_left(run_id)


def test_a_disk_full_stops_the_in_process_run_with_a_complete_log(small_disk: Path) -> None:
    log_path = small_disk / "run.mcap"
    out = _sil("run", "--inprocess", "--uavs", "3", "--case", "2", "--duration", "20",
               "--log", str(log_path))
    assert out.returncode == 3, out.stderr
    lines = out.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("sil run: error: the disk is full: "), lines
    assert lines[0].endswith("; the flight stopped there")
    _assert_complete_and_says_why(log_path)


@pytest.mark.parametrize("mode", ["distributed", "inprocess"])
def test_a_disk_too_full_to_start_a_log_leaves_no_file(procs: Processes, run_id: str,
                                                       full_disk: Path, mode: str) -> None:
    log_path = full_disk / "run.mcap"
    args = ["--inprocess"] if mode == "inprocess" else []
    run = procs.run("sil run", "run", *args, "--uavs", "3", "--case", "2", "--duration", "20",
                    "--log", str(log_path), "--run-id", run_id, timeout_s=60)
    stderr = run.stderr()
    assert "Traceback" not in stderr, stderr
    reason = f"cannot write the flight log {log_path}: No space left on device"
    if mode == "inprocess":
        assert run.popen.returncode == 2, stderr
        assert run.stderr_lines() == [f"sil run: error: {reason}"]
    else:
        assert run.popen.returncode == 3, stderr
        assert run.stderr_lines()[1:] == [
            f"sil record: error: {reason}",
            "sil run: stopped: the recorder could not start the log (said above)"], stderr
    assert list(full_disk.iterdir()) == []
    assert_nothing_left(run_id)
