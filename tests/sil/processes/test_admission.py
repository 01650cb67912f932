"""What every receiver admits (issue 22, :mod:`sil.wire.admission`), against real peers on
the run's Zenoh network:

1. authorized contents: UAV 1's own controller, holding its keys, sends bundles holding UAV 2's
   state and command, run events, ``uav/9/state``, a part of another tick and a fake ``end``;
   nothing of it is flown or logged, each such bundle is dropped whole and counted, and the
   log equals an in-process run's, bit for bit;
2. fresh commands: a peer without keys re-sends every world bundle and UAV 1's newest bundle
   every 20 ms while UAV 1's controller is paused past the command timeout; the failsafe
   comes as without the replay, every event is in the log once, and no counter counts a
   replayed message.
"""

from __future__ import annotations

import json
import os
import signal
import time
from collections import Counter
from pathlib import Path

from sil_processes import Processes, wait_until
from test_attacks import assert_flown_as_in_process, start_case2_world
from test_distributed import (  # watchers: a fixture
    controller_pids,
    events_of,
    start_listening_run,
    states_of,
    watchers,  # noqa: F401  (a fixture)
)

from sil.logs.reader import read_log
from sil.simulation.timeliness import CommandCounts
from sil.wire.transport import free_loopback_port

PEERS = Path(__file__).parents[1]


def test_a_controller_saying_what_it_may_not_is_dropped_whole(procs: Processes, run_id: str,
                                                              tmp_path: Path) -> None:
    attacked, clean = tmp_path / "attacked.mcap", tmp_path / "clean.mcap"
    endpoint, world = start_case2_world(procs, run_id)
    recorder = procs.start("recorder", "record", "--connect", endpoint, "--run", run_id,
                           "--log", str(attacked))
    insider = procs.start_python("insider", str(PEERS / "insider.py"), endpoint, run_id)
    assert wait_until(lambda: "claimed" in insider.stdout(), 30), insider.stderr()
    controllers = [procs.start(f"controller {u}", "controller", "--uav", str(u), "--connect",
                               endpoint, "--run", run_id) for u in (2, 3)]
    assert world.wait(120) == 0, world.stderr()
    for proc in (recorder, insider, *controllers):
        assert proc.wait(30) == 0, (proc.name, proc.stderr())
    sent = json.loads(insider.stdout().strip().splitlines()[-1])
    assert sent["honest"] == 80 and sent["foreign"] == 5 * 80 + 1, sent

    assert_flown_as_in_process(procs, run_id, attacked, clean)
    assert max(state.z for state in states_of(attacked, 2)) < 20.0
    assert not [t for t in read_log(attacked).channels if "uav/9" in t]
    events = events_of(attacked)
    assert [e.text for e in events if e.kind == "end"] == ["completed"]
    assert not [e for e in events if e.kind == "insider"]
    texts = [e.text for e in events if e.kind == "unauthorized"]
    assert any(t.startswith("uav/1/tick: a message holding what its sender may not publish")
               for t in texts), texts
    assert f"dropped: UAV 1 unauthorized {5 * 80 + 1}" in [
        e.text for e in events if e.kind == "dropped"]  # the world's total
    assert f"not recorded: UAV 1 unauthorized {5 * 80 + 1}" in [
        e.text for e in events if e.kind == "dropped"]  # the recorder's
    assert len(texts) <= 4, texts  # one event per burst: a steady attack is one burst


def test_replayed_bundles_are_dropped_and_the_failsafe_still_comes(
        procs: Processes, run_id: str, tmp_path: Path,
        watchers) -> None:  # type: ignore[no-untyped-def]  # noqa: F811
    log_path = tmp_path / "run.mcap"
    run, endpoint = start_listening_run(procs, run_id, log_path, "--uavs", "2", "--case", "1",
                                        "--duration", "14", "--realtime", "2")
    replayer = procs.start_python("replayer", str(PEERS / "replayer.py"), endpoint, run_id)
    assert wait_until(lambda: "listening" in replayer.stdout(), 30), replayer.stderr()
    assert wait_until(lambda: len(controller_pids(run_id, 1)) == 1, 30)
    pid = controller_pids(run_id, 1)[0]
    watcher = watchers(endpoint, run_id)
    assert watcher.wait_for_tick(40, timeout_s=60), "the run did not start"
    try:
        os.kill(pid, signal.SIGSTOP)
        time.sleep(2.5)  # 5 s simulated: past the 3 s command timeout
    finally:
        os.kill(pid, signal.SIGCONT)
    assert run.wait(90) == 0, run.stderr()
    assert replayer.wait(30) == 0, replayer.stderr()
    sent = json.loads(replayer.stdout().strip().splitlines()[-1])
    assert sent["uav1"] > 50 and sent["world"] > 100, sent

    events = events_of(log_path)
    assert [e.uav for e in events if e.kind == "failsafe"] == [1], [
        (e.kind, e.uav, e.text) for e in events]
    repeated = [key for key, count in Counter(
        (e.kind, e.uav, e.text, e.time_s) for e in events).items() if count > 1]
    assert not repeated, repeated
    assert [e.text for e in events if e.kind == "end"] == ["completed"]
    totals = {e.uav: CommandCounts.from_text(e.text) for e in events
              if e.kind == "command_totals"}
    assert totals[2].skipped <= 2, totals  # its every command was on time: none replayed
    dropped = [e.text for e in events if e.kind == "dropped"]
    assert any(t.startswith("dropped: ") and "UAV 1 replayed" in t for t in dropped), dropped
    assert any(t.startswith("not recorded: ") and "world replayed" in t for t in dropped), dropped


def test_nobody_takes_a_uav_or_the_recorder_from_sil_run(procs: Processes, run_id: str,
                                                          tmp_path: Path) -> None:
    """3. A local process claims UAV 1 and the recorder's role from before ``sil run``'s world
    listens to its end: every claim is refused, ``sil run``'s own processes fly and log."""
    log_path = tmp_path / "run.mcap"
    endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
    claimer = procs.start_python("claimer", str(PEERS / "claimer.py"), endpoint, run_id)
    run = procs.start("sil run", "run", "--uavs", "2", "--case", "1", "--duration", "4",
                      "--log", str(log_path), "--run-id", run_id, "--listen", endpoint, "--json")
    assert run.wait(120) == 0, run.stderr()
    assert claimer.wait(60) == 0, claimer.stderr()
    claims = json.loads(claimer.stdout().strip().splitlines()[-1])
    assert claims.get("granted", 0) == 0 and claims.get("refused", 0) >= 2, claims
    assert any("this run opens no claim" in reason for reason in claims["reasons"]), claims
    summary = json.loads(run.stdout().strip().splitlines()[-1])
    assert summary["completed"] is True
    assert all(row["rms_tracking_m"] < 0.5 for row in summary["uavs"]), summary["uavs"]
    assert not list(Path("/tmp").glob("sil-grants-*/controller-*.json"))  # taken and deleted


def test_a_flood_costs_time_not_ticks(procs: Processes, run_id: str, tmp_path: Path) -> None:
    """4. A peer floods the run's keys with garbage (up to 50 000 messages a second) through a
    lockstep run: the log holds every tick (the world's bundles wait rather than drop), and
    the run says completed only because it is."""
    log_path = tmp_path / "run.mcap"
    run, endpoint = start_listening_run(procs, run_id, log_path, "--uavs", "3", "--case", "2",
                                        "--duration", "6")
    flooder = procs.start_python("flooder", str(PEERS / "flooder.py"), endpoint, run_id)
    assert run.wait(240) == 0, run.stderr()
    assert flooder.wait(60) == 0, flooder.stderr()
    sent = json.loads(flooder.stdout().strip().splitlines()[-1])
    assert sent["sent"] > 10_000, sent
    log = read_log(log_path)
    ticks = sorted(round(m.log_time_ns / 5e7) for m in log.messages(["clock"]))
    assert ticks == list(range(120)), f"{len(ticks)} of 120 ticks logged"
    for uav in (1, 2, 3):
        assert len(states_of(log_path, uav)) == 120
    summary = json.loads(run.stdout().strip().splitlines()[-1])
    assert summary["completed"] is True
    assert not [e for e in events_of(log_path) if e.kind == "incomplete"]
