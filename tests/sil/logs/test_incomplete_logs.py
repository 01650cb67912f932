"""A log that lacks ticks of its run says so (issue 22, 4): ``sil info`` and the run's summary
say "incomplete: N ticks missing" (the flight is not completed), and ``sil replay --verify``
fails on it, whether the recorder said so (its ``incomplete`` event) or not (holes found in
the log itself)."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest
from test_logs import rewrite_log

from sil.logs.reader import read_log
from sil.logs.summary import flight_from_log
from sil.wire.protocol import event_payload

SIL = (sys.executable, "-m", "sil.cli")
PERIOD_NS = 50_000_000


def sil(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([*SIL, *args], capture_output=True, text=True, timeout=300)


@pytest.fixture(scope="module")
def whole(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("incomplete") / "whole.mcap"
    out = sil("run", "--inprocess", "--uavs", "2", "--case", "2", "--duration", "3",
              "--log", str(path))
    assert out.returncode == 0, out.stderr
    return path


def without_ticks(source: Path, target: Path, ticks: range) -> None:
    """``source`` without any message logged at ``ticks``."""
    drop = {(m.topic, m.log_time_ns) for m in read_log(source).messages()
            if round(m.log_time_ns / PERIOD_NS) in ticks}
    rewrite_log(source, target, drop=drop)


def test_holes_in_a_log_make_it_incomplete(whole: Path, tmp_path: Path) -> None:
    holed = tmp_path / "holed.mcap"
    without_ticks(whole, holed, range(20, 30))
    flight, _ = flight_from_log(holed)
    assert not flight.completed
    assert flight.stop_reason == "incomplete: 10 ticks missing (1 gap, the first at tick 20)"
    info = sil("info", str(holed))
    assert info.returncode == 0, info.stderr
    assert "incomplete: 10 ticks missing" in " ".join(info.stdout.split())
    verify = sil("replay", "--verify", str(holed))
    assert verify.returncode == 1, verify.stdout + verify.stderr
    assert "incomplete: 10 ticks missing" in verify.stdout
    # The whole log is complete, and verifies.
    assert flight_from_log(whole)[0].completed
    assert sil("replay", "--verify", str(whole)).returncode == 0


def test_the_recorders_word_that_bundles_never_came_makes_it_incomplete(
        whole: Path, tmp_path: Path) -> None:
    """Bundles of a controller that never arrived leave no hole in the clock: the recorder's
    ``incomplete`` event says so, and the log is not completed."""
    said = tmp_path / "said.mcap"
    text = "incomplete: bundles that never arrived: UAV 2 3"
    end = max(m.log_time_ns for m in read_log(whole).messages(["event"]))
    rewrite_log(whole, said, add=[("/event", end, event_payload(3.0, "incomplete", text))])
    flight, _ = flight_from_log(said)
    assert not flight.completed and flight.stop_reason == text
