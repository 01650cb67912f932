"""The supervisor starts no process after the run has ended (issue 22, 8: with 255 UAVs it
kept starting controllers after the world had given up).  Real world and recorder processes;
the world is killed from a hook of the launcher."""

from __future__ import annotations

from pathlib import Path

import pytest

from sil.processes.launcher import Launcher
from sil.processes.supervisor import DistributedRun
from sil.wire.runspec import RunSpec
from sil.wire.transport import free_loopback_port


def test_no_controller_is_started_after_the_world_has_ended(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """The world dies (killed, and reaped, as the recorder starts): the supervisor starts no
    controller after it, and says how the world ended."""
    spec = RunSpec.create(n_uavs=3, controller="impc", tuning="default", solver="active-set",
                          case=1, duration_s=0.5)
    started: list[str] = []
    real_start = Launcher.start

    def start(self: Launcher, name: str, args: list[str], *more: object,
              **options: object) -> object:
        started.append(name)
        child = real_start(self, name, args, *more, **options)  # type: ignore[arg-type]
        if name == "recorder":
            world = next(c for c in self.children if c.name == "world")
            world.process.kill()
            world.process.wait()
        return child

    monkeypatch.setattr(Launcher, "start", start)
    run = DistributedRun(spec=spec, log_path=tmp_path / "run.mcap",
                         listen=f"tcp/127.0.0.1:{free_loopback_port()}",
                         command_line="sil run (test)", scenario_args=["--case", "1"])
    status, interrupted, died = run.fly()
    assert started == ["world", "recorder"], started
    assert status == -9 and not interrupted
    assert any("the world was killed by SIGKILL" in line for line in died), died
