"""Fixtures of the ``sil`` process tests: started processes are killed at teardown."""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

import pytest
from sil_processes import Processes, unique_run_id


@pytest.fixture
def procs(tmp_path: Path) -> Iterator[Processes]:
    """Processes started by the test, killed at teardown (with any run-id leftovers)."""
    out = tmp_path / "proc-output"
    out.mkdir()
    manager = Processes(out)
    try:
        yield manager
    finally:
        manager.cleanup()


@pytest.fixture
def run_id(procs: Processes, request: pytest.FixtureRequest) -> str:
    """A unique run id for this test (its leftovers are killed at teardown)."""
    tag = request.node.name.removeprefix("test_")[:16].replace("[", "-").replace("]", "")
    value = unique_run_id("".join(c if c.isalnum() else "-" for c in tag))
    procs.run_ids.append(value)
    return value


def _binary(config: pytest.Config) -> Path | None:
    explicit = config.getoption("--arducopter")
    named = explicit or os.environ.get("SIL_ARDUCOPTER")
    return Path(named) if named else None


@pytest.fixture(scope="module")
def arducopter(request: pytest.FixtureRequest) -> Path:
    """The ArduCopter SITL binary (``pytest --arducopter PATH`` or ``$SIL_ARDUCOPTER``); the
    test is skipped, saying so, when neither names one."""
    binary = _binary(request.config)
    if binary is None:
        pytest.skip("no ArduCopter SITL binary: set SIL_ARDUCOPTER or pass --arducopter PATH "
                    "(CI has ../shared/ardupilot/arducopter)")
    if not (binary.is_file() and os.access(binary, os.X_OK)):
        pytest.fail(f"{binary} (SIL_ARDUCOPTER / --arducopter) is not an executable")
    return binary
