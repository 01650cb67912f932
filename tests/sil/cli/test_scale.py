"""Scale (issue 22, 8): a formation this machine cannot start or hold is refused before anything
starts, in one line naming the numbers, and every number of a run's command line that sizes a
loop, an allocation or a wait is bounded (no process is started after the run has ended:
test_run_end.py)."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
from sil_processes import WORK_DIR

from sil.processes.run_input import (
    CONTROLLER_MEMORY_BYTES,
    Machine,
    capacity_problem,
)
from sil.wire.runspec import MAX_DURATION_S, RunSpec

GIB = 2**30


def sil(*args: str, cores: int | None = None) -> subprocess.CompletedProcess[str]:
    """``sil ARGS`` as a real process (on ``cores`` CPUs only, when given)."""
    allowed = sorted(os.sched_getaffinity(0))
    pin = None if cores is None else (lambda: os.sched_setaffinity(0, allowed[:cores]))
    return subprocess.run([sys.executable, "-m", "sil.cli", *args], capture_output=True,
                          text=True, timeout=300, cwd=WORK_DIR, preexec_fn=pin)


def one_line(out: subprocess.CompletedProcess[str]) -> str:
    assert out.returncode == 2, (out.returncode, out.stderr[-2000:])
    lines = [line for line in out.stderr.splitlines() if line.strip()]
    assert len(lines) == 1 and "Traceback" not in out.stderr, out.stderr[-2000:]
    return lines[0]


def test_too_many_controllers_for_one_core_are_refused_before_anything_starts(
        tmp_path: Path) -> None:
    """255 controller processes on one core need ~190 s of CPU to start: more than half the
    world's 120 s (at most 80 fit); refused at once, nothing started, nothing written."""
    log = tmp_path / "logs" / "big.mcap"
    line = one_line(sil("run", "--uavs", "255", "--case", "1", "--duration", "5",
                        "--log", str(log), cores=1))
    assert line.startswith("sil run: error: 255 controller processes"), line
    assert "--inprocess" in line and "1 core" in line, line
    assert not log.parent.exists()


def test_the_capacity_check_names_the_numbers() -> None:
    roomy = Machine(cores=2, available_bytes=64 * GIB)
    assert capacity_problem(24, 24, 60.0, roomy) == ""
    assert capacity_problem(255, 0, 5.0, roomy) == ""  # in-process: one process
    slow = capacity_problem(255, 255, 5.0, roomy)
    assert "255 controller processes cannot start in time" in slow
    assert "2 core(s)" in slow and "at most 160 fit" in slow and "--inprocess" in slow
    small = Machine(cores=64, available_bytes=4 * GIB)
    tight = capacity_problem(100, 100, 5.0, small)
    assert tight.startswith("100 controller processes need about 5.2 GiB (50 MiB each)")
    assert "at most" in tight and "--inprocess" in tight
    assert capacity_problem(100, 0, 5.0, small) == ""
    # a day of 255 UAVs does not fit in memory in any process
    day = capacity_problem(255, 0, MAX_DURATION_S, roomy)
    assert day.startswith("255 UAV(s) x 86400 s need about") and "--duration" in day
    assert capacity_problem(1, 1, MAX_DURATION_S, roomy) == ""
    assert capacity_problem(3, 0, float("inf"), small) == ""  # on the wall clock: not weighed
    unknown = Machine(cores=2, available_bytes=None)
    assert capacity_problem(150, 150, 5.0, unknown) == ""
    assert CONTROLLER_MEMORY_BYTES == 50 * 2**20


def test_this_machine_is_read() -> None:
    here = Machine.here()
    assert here.cores >= 1
    assert here.available_bytes is None or here.available_bytes > 0


@pytest.mark.parametrize("args", [
    ("--duration", "1e12"),
    ("--duration", "86401"),
    ("--duration", "0.01"),  # shorter than one tick: nothing would fly
    ("--realtime", "1e-9"),
    ("--realtime", "1e9"),
    ("--realtime", "nan"),
    ("--tick-timeout", "1e12"),
    ("--command-timeout", "1e12"),
    ("--gcs", "udpout:127.0.0.1:14550", "--gcs-rate", "1e-320"),
])
def test_unbounded_run_numbers_are_refused_in_one_line(args: tuple[str, ...],
                                                        tmp_path: Path) -> None:
    log = tmp_path / "logs" / "run.mcap"
    line = one_line(sil("run", "--uavs", "1", "--case", "1", *args, "--log", str(log)))
    assert line.startswith("sil run: error:"), line
    assert not log.parent.exists()


@pytest.mark.parametrize("argv", [
    ("world", "--startup-timeout", "1e12"),
    ("replay", "nowhere.mcap", "--speed", "1e-300"),
    ("replay", "nowhere.mcap", "--wait", "inf"),
    ("sitl", "--duration", "1e300"),
    ("tuning-map", "--duration", "1e12"),
])
def test_unbounded_numbers_of_other_commands_are_refused_in_one_line(
        argv: tuple[str, ...]) -> None:
    line = one_line(sil(*argv))
    assert line.startswith(f"sil {argv[0]}: error: argument {argv[-2]}: must be"), line


def test_the_bounds_say_themselves() -> None:
    line = one_line(sil("run", "--duration", "1e12"))
    assert line == ("sil run: error: argument --duration: must be 0 < value <= 86400 (24 h of "
                    "simulated flight), got 1e+12")
    with pytest.raises(ValueError, match="duration_s must be 0 < value <= 86400"):
        RunSpec.create(n_uavs=1, controller="impc", tuning="default", solver="active-set",
                       case=1, duration_s=1e12)
    spec = RunSpec.create(n_uavs=1, controller="impc", tuning="default", solver="active-set",
                          case=1, duration_s=float("inf"))  # until stopped: MAVLink vehicles
    assert spec.duration_s == float("inf")
