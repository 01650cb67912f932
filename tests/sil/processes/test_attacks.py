"""An attacker on the run's Zenoh network (``attacker.py``, a separate process) that sniffs every
command and state and forges both (issue 15, 1 and 2): nothing forged is flown or logged, the
forgeries are counted as ``unauthenticated`` events (one per burst), the run completes.

Lockstep: the attacked distributed run logs what an unattacked in-process run of the same
configuration logs, bit for bit (states, commands, clock).  Realtime (``--realtime``, where a
late command once replaced the last one): UAV 1 never flies a zero thrust and no state of the
attacker's (z = 50 m) reaches the log.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest
from sil_processes import Proc, Processes, wait_until
from test_distributed import (
    events_of,
    payloads_by_topic,
    start_listening_run,
    states_of,
    wait_for_ready,
)

from bridge.attitude_target import AttitudeTargetCodec
from sil.logs.reader import read_log
from sil.wire.messages import MavlinkFrame
from sil.wire.transport import free_loopback_port

ATTACKER = Path(__file__).parents[1] / "attacker.py"


def start_attacker(procs: Processes, endpoint: str, run_id: str):  # type: ignore[no-untyped-def]
    attacker = procs.start_python("attacker", str(ATTACKER), endpoint, run_id)
    assert wait_until(lambda: "listening" in attacker.stdout(), 30), attacker.stderr()
    return attacker


def attack_report(attacker) -> dict:  # type: ignore[no-untyped-def]
    assert attacker.wait(30) == 0, attacker.stderr()
    return json.loads(attacker.stdout().strip().splitlines()[-1])


def flown(log_path: Path) -> dict[str, list[tuple[int, bytes]]]:
    """What was flown and seen: states, commands and the clock (not timing, not events)."""
    return {topic: seq for topic, seq in payloads_by_topic(log_path).items()
            if topic == "/clock" or topic.endswith(("/state", "/attitude_target", "/inputs"))}


def start_case2_world(procs: Processes, run_id: str) -> tuple[str, Proc]:
    """``sil world`` of a 4 s Case 2 with 3 UAVs on a free port, once it is ready."""
    endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
    world = procs.start("world", "world", "--listen", endpoint, "--run-id", run_id, "--case",
                        "2", "--uavs", "3", "--duration", "4")
    wait_for_ready(world)
    return endpoint, world


def assert_flown_as_in_process(procs: Processes, run_id: str, attacked: Path,
                               clean: Path) -> None:
    """``attacked`` (the log of :func:`start_case2_world`'s run) flew and logged what an
    unattacked in-process run logs into ``clean``, bit for bit."""
    reference = procs.run("in-process", "run", "--inprocess", "--uavs", "3", "--case", "2",
                          "--duration", "4", "--run-id", run_id, "--log", str(clean),
                          timeout_s=120)
    assert reference.popen.returncode == 0, reference.stderr()
    a, b = flown(attacked), flown(clean)
    assert set(a) == set(b) and len(a["/clock"]) == 80, sorted(set(a) ^ set(b))
    for topic in sorted(a):
        assert a[topic] == b[topic], f"{topic}: the attack changed what was flown or logged"


def test_forged_commands_and_states_are_dropped_in_lockstep(procs: Processes, run_id: str,
                                                            tmp_path: Path) -> None:
    attacked, clean = tmp_path / "attacked.mcap", tmp_path / "clean.mcap"
    endpoint, world = start_case2_world(procs, run_id)
    attacker = start_attacker(procs, endpoint, run_id)  # listening before the first tick
    recorder = procs.start("recorder", "record", "--connect", endpoint, "--run", run_id,
                           "--log", str(attacked))
    controllers = [procs.start(f"controller {u}", "controller", "--uav", str(u), "--connect",
                               endpoint, "--run", run_id) for u in (1, 2, 3)]
    assert world.wait(120) == 0, world.stderr()
    for proc in (recorder, *controllers):
        assert proc.wait(30) == 0, (proc.name, proc.stderr())
    sent = attack_report(attacker)
    assert sent["commands"] >= 8 * 40 and sent["states"] >= 2 * 40, sent
    assert_flown_as_in_process(procs, run_id, attacked, clean)
    texts = [e.text for e in events_of(attacked) if e.kind == "unauthenticated"]
    assert any(t.startswith("UAV 1 commands failing authentication dropped") for t in texts)
    assert any(t.startswith("world: a message failing authentication") for t in texts), texts
    totals = [e.text for e in events_of(attacked) if e.kind == "dropped"]
    assert any(t.startswith("dropped: UAV 1 unauthenticated ") for t in totals), totals  # world's
    assert any(t.startswith("not recorded: ") for t in totals), totals  # the recorder's
    # One event per burst, not per message: a steady attack is one burst.
    assert len(texts) <= 6, texts
    assert "failing authentication" in world.stderr()


def test_forged_commands_are_not_flown_in_a_realtime_run(procs: Processes, run_id: str,
                                                         tmp_path: Path) -> None:
    log_path = tmp_path / "run.mcap"
    run, endpoint = start_listening_run(procs, run_id, log_path, "--uavs", "3", "--case", "1",
                                        "--duration", "20", "--realtime", "4")
    attacker = start_attacker(procs, endpoint, run_id)
    assert run.wait(90) == 0, run.stderr()
    sent = attack_report(attacker)
    assert sent["commands"] > 0 and sent["states"] > 0, sent
    summary = json.loads(run.stdout().strip().splitlines()[-1])
    assert summary["completed"] is True
    codec = AttitudeTargetCodec(250, 11.23)
    thrusts = [codec.decode(MavlinkFrame.FromString(m.data).frame).target.thrust_n
               for m in read_log(log_path).messages(["uav/1/attitude_target"])]
    assert thrusts and min(thrusts) > 1.0  # the forgeries were zero thrust
    for uav in (1, 2, 3):
        assert max(s.z for s in states_of(log_path, uav)) < 20.0
    kinds = [e.kind for e in events_of(log_path)]
    assert "unauthenticated" in kinds


if __name__ == "__main__":  # pragma: no cover
    sys.exit(pytest.main([__file__]))
