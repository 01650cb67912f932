"""``sil fly``'s hub: the formation's pilots flying external MAVLink vehicles, logged as one run.

The hub is a Zenoh peer on loopback that answers the run's ``info`` query, starts one ``sil
pilot`` process per endpoint (:mod:`sil.mavlink.pilot`, UAV ``i`` for the ``i``-th endpoint), and
logs every pilot's bundles to MCAP like a SIL run (states from the vehicles' telemetry, the
commands sent, diagnostics, timing, the flight's events).  The scenario starts for every pilot at
one log tick, once all hold their start points.  Ctrl-C makes every pilot land and disarm.
"""

from __future__ import annotations

import queue
import signal
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from sil.logs.metadata import run_metadata
from sil.logs.recorder_node import open_run_log
from sil.run.launcher import Launcher
from sil.run.messages import RunEvent
from sil.run.protocol import event_payload, split_bundle
from sil.run.runspec import RunSpec
from sil.run.transport import Keys, free_loopback_port, open_session

__all__ = ["FlyOutcome", "fly_formation"]


@dataclass(frozen=True)
class FlyOutcome:
    """How a ``sil fly`` flight ended.

    Attributes
    ----------
    failed : list of int
        UAVs whose pilot exited with an error.
    interrupted : bool
        Whether Ctrl-C or SIGTERM ended the flight.
    """

    failed: list[int]
    interrupted: bool


def fly_formation(
    spec: RunSpec,
    endpoints: list[str],
    log_path: Path,
    command_line: list[str],
    pilot_args: list[str],
) -> FlyOutcome:
    """Fly ``spec`` with one pilot per MAVLink endpoint (UAV 1 first), logging to ``log_path``.

    Raises
    ------
    sil.run.transport.TransportError
        The hub's Zenoh session cannot be opened.
    """
    listen = f"tcp/127.0.0.1:{free_loopback_port()}"
    session = open_session("peer", listen=[listen])
    keys = Keys(spec.run_id)
    inbox: queue.SimpleQueue[list[tuple[str, int, bytes]]] = queue.SimpleQueue()

    def on_bundle(sample: Any) -> None:
        try:
            inbox.put(split_bundle(bytes(sample.payload)))
        except Exception:  # not a bundle: not logged
            return

    handles = [
        session.declare_queryable(f"{keys.root}/info",
                                  lambda q: q.reply(str(q.key_expr), spec.to_json().encode())),
        session.declare_subscriber(keys.all_controllers, on_bundle),
    ]
    metadata = run_metadata(command_line)
    metadata["run"]["flown_by"] = "sil fly"  # external vehicles: sil replay --verify does not apply
    log = open_run_log(log_path, spec, metadata)
    launcher = Launcher()
    interrupted = False
    pilots = [
        launcher.start(f"pilot {uav}", [
            "pilot", "--uav", str(uav), "--autopilot", endpoint, "--connect", listen,
            "--run", spec.run_id, *pilot_args,
        ])
        for uav, endpoint in enumerate(endpoints, start=1)
    ]
    newest = 0
    ready: set[int] = set()
    go_tick: int | None = None
    go = session.declare_publisher(f"{keys.root}/go")

    def drain(timeout_s: float) -> None:
        nonlocal newest
        try:
            parts = inbox.get(timeout=timeout_s)
        except queue.Empty:
            return
        for topic, tick, payload in parts:
            log.add(tick, topic, payload)
            newest = max(newest, tick)
            if topic == "event":
                event = RunEvent.FromString(payload)
                if event.kind == "ready":
                    ready.add(event.uav)
        if len(ready) == len(pilots):
            # Every pilot holds its start point: the scenario begins, for all at the same log
            # tick (past every take-off tick, with a margin for the pilots still holding).
            nonlocal go_tick
            if go_tick is None:
                go_tick = newest + 20
            go.put(str(go_tick).encode())
        log.flush_before(newest - 40)  # the pilots are not in lockstep: a margin of 2 s

    # Ctrl-C and SIGTERM are counted, not raised: an exception in the middle of a log write would
    # leave the MCAP writer half-way through a record, and the file unreadable.
    signals = [0]

    def on_signal(signum: int, frame: object) -> None:
        signals[0] += 1

    previous = {sig: signal.signal(sig, on_signal) for sig in (signal.SIGINT, signal.SIGTERM)}
    statuses: list[int | None] = []
    try:
        while any(p.alive for p in pilots) and not signals[0]:
            drain(0.2)
        if signals[0]:
            interrupted = True
            launcher.signal_all(signal.SIGINT)  # every pilot lands and disarms
            while any(p.alive for p in pilots) and signals[0] < 2:  # a second one: stop logging
                drain(0.2)
            statuses = [launcher.wait(p, 60.0) for p in pilots]
        else:
            statuses = [launcher.wait(p, 5.0) for p in pilots]
    finally:
        while True:
            try:
                parts = inbox.get_nowait()
            except queue.Empty:
                break
            for topic, tick, payload in parts:
                log.add(tick, topic, payload)
                newest = max(newest, tick)
        failed = [i + 1 for i, s in enumerate(statuses) if s not in (0, 130)]
        text = "interrupted" if interrupted else ("stopped" if failed or not statuses
                                                  else "completed")
        log.add(newest + 1, "event", event_payload((newest + 1) * spec.tuning_object()
                                                    .translational_period_s, "end", text))
        log.close()
        launcher.stop_all(grace_s=10.0)
        for handle in handles:
            handle.undeclare()
        go.undeclare()
        session.close()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    return FlyOutcome(failed, interrupted)
