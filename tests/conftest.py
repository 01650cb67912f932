"""The suite leaves the checkout as it found it: tests write only to temporary directories; and
the markers of the quick loop (``pytest -m "not slow"``) are set here, by file, in one table.

At the end of the session the checkout's ``git status --porcelain --ignored`` is compared with
its state at the start; any file the suite added or changed (a default ``logs/<run>.mcap``, a
figure, a cache beside the sources) fails the run, naming the files.  What installing the project
creates (the virtual environment, the compiled solver, egg-info and tool caches) is not counted.
"""

from __future__ import annotations

import subprocess
from pathlib import Path

import pytest

# First, before any test module loads NumPy: the suite computes with the floating-point kernels
# every ``sil`` command pins (interfaces/numerics.py), so that what a test flies in its own
# process and what a command it starts flies are the same bits on any x86-64 machine.
import interfaces  # noqa: F401

ROOT = Path(__file__).resolve().parents[1]
#: Made by installing or by the tools that run the suite, not by a test.
_BUILD_OUTPUTS = (".venv/", "formation_sil.egg-info/", ".pytest_cache/", ".ruff_cache/",
                  ".hypothesis/", "build/")
_BUILD_SUFFIXES = (".so", ".pyc")


def checkout_state() -> set[str] | None:
    """``git status --porcelain --ignored`` of the checkout, build outputs left out; ``None``
    outside a git checkout."""
    try:
        out = subprocess.run(
            ["git", "status", "--porcelain", "--ignored", "--untracked-files=all"],
            cwd=ROOT, capture_output=True, text=True, timeout=60,
        )
    except (OSError, subprocess.SubprocessError):
        return None
    if out.returncode != 0:
        return None
    lines = set()
    for line in out.stdout.splitlines():
        path = line[3:]
        if path.startswith(_BUILD_OUTPUTS) or path.endswith(_BUILD_SUFFIXES) \
                or "__pycache__/" in path:
            continue
        lines.add(line)
    return lines


def pytest_addoption(parser: pytest.Parser) -> None:
    parser.addoption("--arducopter", default=None, metavar="PATH",
                     help="ArduCopter SITL binary for the tests that fly it (default: "
                          "$SIL_ARDUCOPTER; without either they skip)")


def pytest_sessionstart(session: pytest.Session) -> None:
    session.config.stash[_BEFORE] = checkout_state()


def pytest_sessionfinish(session: pytest.Session, exitstatus: int) -> None:
    before = session.config.stash.get(_BEFORE, None)
    after = checkout_state()
    if before is None or after is None:
        return
    added = sorted(after - before)
    if added:
        reporter = session.config.pluginmanager.get_plugin("terminalreporter")
        text = "the suite left files in the checkout (tests must write to temporary " \
               "directories):\n  " + "\n  ".join(added)
        if reporter is not None:
            reporter.write_line(text, red=True)
        session.exitstatus = pytest.ExitCode.TESTS_FAILED


_BEFORE = pytest.StashKey[set[str] | None]()


#: Test files (or folders) by marker.  ``processes``: they start real processes of a run over
#: Zenoh (world, controllers, recorder, pilots) or clone the checkout; ``sitl``: they fly the
#: real ArduCopter SITL (skipped, saying why, without it); ``slow``: more than a few seconds
#: each, left out of the quick loop.  A file not listed runs in the quick loop.
MARKED: dict[str, tuple[str, ...]] = {
    "tests/sil/processes/": ("processes", "slow"),
    "tests/sil/study/test_study_engine.py": ("processes", "slow"),  # a real Dask cluster
    "tests/sil/study/test_sample_flight.py": ("slow",),
    "tests/sil/study/test_bench_study.py": ("processes", "slow"),
    "tests/sil/mavlink/test_arducopter.py": ("sitl", "processes", "slow"),
    "tests/sil/mavlink/test_arducopter_signing.py": ("sitl", "processes", "slow"),
    "tests/sil/mavlink/test_ardupilot_sitl.py": ("sitl", "processes", "slow"),
    "tests/sil/mavlink/test_arducopter_separation.py": ("sitl", "processes", "slow"),
    "tests/sil/mavlink/test_arducopter_health.py": ("sitl", "processes", "slow"),
    "tests/sil/mavlink/test_fly_phases.py": ("processes", "slow"),
    "tests/sil/logs/test_disk_full.py": ("processes", "slow"),
    "tests/sil/logs/test_logs.py": ("processes", "slow"),  # sil info ... as commands, replays
    "tests/sil/logs/test_incomplete_logs.py": ("processes", "slow"),
    "tests/sil/logs/test_reports_after_a_loss.py": ("processes", "slow"),
    "tests/sil/logs/test_physics_log_info.py": ("processes", "slow"),
    "tests/sil/cli/test_first_flights.py": ("slow",),
    "tests/sil/cli/test_bad_input_properties.py": ("slow",),
    "tests/sil/cli/test_run_end.py": ("processes", "slow"),
    "tests/controller/test_reproduction_figures.py": ("slow",),  # the page's every command
    "tests/sil/simulation/test_formation_system.py": ("processes", "slow"),  # libcosim, logs
    # closed-loop flights and every figure: they keep the quick loop under 3 minutes here
    "tests/sil/cli/test_scale.py": ("slow",),
    "tests/controller/test_closed_loop_bounds.py": ("slow",),
    "tests/sil/logs/test_plots.py": ("slow",),
    "tests/controller/test_qp.py": ("slow",),  # OSQP against Hildreth along closed loops
    "tests/controller/test_c_controller.py": ("slow",),  # compiles the generated C per case
    "tests/test_readme.py": ("processes", "slow"),
    "tests/test_benchmarks.py": ("processes", "slow"),
}


def pytest_collection_modifyitems(config: pytest.Config, items: list[pytest.Item]) -> None:
    for item in items:
        path = Path(str(item.fspath)).resolve().relative_to(ROOT).as_posix()
        for prefix, markers in MARKED.items():
            if path == prefix or (prefix.endswith("/") and path.startswith(prefix)):
                for marker in markers:
                    item.add_marker(marker)
