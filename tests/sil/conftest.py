"""Fixtures of the ``sil`` process tests: started processes are killed at teardown."""

from __future__ import annotations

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
