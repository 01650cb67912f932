"""``sil fly``'s hub: the formation's pilots flying external MAVLink vehicles, logged as one run.

The hub is a Zenoh peer on loopback that answers the run's ``info`` query, starts one ``sil
pilot`` process per endpoint (:mod:`sil.mavlink.pilot`, UAV ``i`` for the ``i``-th endpoint), and
logs every pilot's bundles to MCAP like a SIL run (states from the vehicles' telemetry, the
commands sent, diagnostics, timing, the flight's events).

It coordinates the pilots: the scenario starts for every pilot at one log tick ("go"), once all
hold their start points; when a pilot fails before that (a phase failed, or its process exited)
it tells the others to "abort" — they land.  After "go" a pilot's failure does not stop the
others.  Ctrl-C makes every pilot land and disarm.  The flight's outcome lists each pilot's
phases (``phase`` events) and how each pilot process ended; the log's ``end`` event says
``completed`` only when every phase of every UAV succeeded.
"""

from __future__ import annotations

import contextlib
import queue
import signal
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from sil.logs.metadata import run_metadata
from sil.processes.launcher import ChildProcess, Launcher
from sil.processes.recorder_node import open_run_log
from sil.processes.stop_signals import StopRequest, request_stop_on, restore_handlers
from sil.wire.messages import RunEvent
from sil.wire.protocol import event_payload, split_bundle
from sil.wire.runspec import RunSpec
from sil.wire.transport import Keys, free_loopback_port, open_session

__all__ = ["FlyOutcome", "fly_formation"]

_EXIT_OK, _EXIT_INTERRUPTED = 0, 130


@dataclass
class FlyOutcome:
    """How a ``sil fly`` flight ended.

    Attributes
    ----------
    phases : dict
        UAV -> phase -> ``"ok: ..."`` / ``"failed: ..."`` (from the pilots' ``phase`` events).
    exits : dict
        UAV -> how its pilot process ended, for those that did not end normally.
    interrupted : bool
        Whether Ctrl-C or SIGTERM ended the flight.
    """

    phases: dict[int, dict[str, str]] = field(default_factory=dict)
    exits: dict[int, str] = field(default_factory=dict)
    interrupted: bool = False

    @property
    def failures(self) -> list[str]:
        """One line per failed phase or abnormal pilot exit."""
        lines = [f"UAV {uav} {phase} {text}" for uav, phases in sorted(self.phases.items())
                 for phase, text in phases.items() if not text.startswith("ok")]
        return lines + [f"UAV {uav}: pilot {text}" for uav, text in sorted(self.exits.items())]

    @property
    def failed(self) -> bool:
        return bool(self.failures)


def _exit_text(status: int | None) -> str:
    if status is None:
        return "did not exit"
    if status < 0:
        return f"killed by signal {-status}"
    return f"exited with status {status}"


class _Hub:
    """What the hub knows of the flight as the pilots' bundles come in."""

    def __init__(self, n_pilots: int) -> None:
        self.n_pilots = n_pilots
        self.newest = 0
        self.ready: set[int] = set()
        self.go_tick: int | None = None
        self.abort_reason = ""
        self.aborted = False
        self.outcome = FlyOutcome()
        self.phase_now: dict[int, str] = {}

    def note(self, event: RunEvent) -> None:
        if event.kind == "phase":
            print(f"sil fly: UAV {event.uav} {event.text}", file=sys.stderr, flush=True)
        if event.kind == "ready":
            self.ready.add(event.uav)
        elif event.kind in ("takeoff", "flying", "landing"):
            self.phase_now[event.uav] = {"flying": "scenario"}.get(event.kind, event.kind)
        elif event.kind == "phase":
            name, _, text = event.text.partition(" ")
            self.outcome.phases.setdefault(event.uav, {})[name] = text
            if not text.startswith("ok") and self.go_tick is None and not self.abort_reason:
                self.abort_reason = f"UAV {event.uav} {name} {text}"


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
    sil.wire.transport.TransportError
        The hub's Zenoh session cannot be opened.
    """
    listen = f"tcp/127.0.0.1:{free_loopback_port()}"
    session = open_session("peer", listen=[listen])
    keys = Keys(spec.run_id)
    period_s = spec.tuning_object().translational_period_s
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
    go = session.declare_publisher(f"{keys.root}/go")
    abort = session.declare_publisher(f"{keys.root}/abort")
    metadata = run_metadata(command_line)
    metadata["run"]["flown_by"] = "sil fly"  # external vehicles: sil replay --verify does not apply
    log = open_run_log(log_path, spec, metadata)
    launcher = Launcher()
    hub = _Hub(len(endpoints))
    pilots = [
        launcher.start(f"pilot {uav}", [
            "pilot", "--uav", str(uav), "--autopilot", endpoint, "--connect", listen,
            "--run", spec.run_id, *pilot_args,
        ])
        for uav, endpoint in enumerate(endpoints, start=1)
    ]
    reported: set[int] = set()

    def record(parts: list[tuple[str, int, bytes]]) -> None:
        for topic, tick, payload in parts:
            log.add(tick, topic, payload)
            hub.newest = max(hub.newest, tick)
            if topic == "event":
                try:
                    hub.note(RunEvent.FromString(payload))
                except Exception:  # a malformed event: logged, not acted on
                    continue

    def watch_exits() -> None:
        for uav, pilot in enumerate(pilots, start=1):
            if uav in reported or pilot.alive:
                continue
            reported.add(uav)
            status = pilot.process.returncode
            if status in (_EXIT_OK, _EXIT_INTERRUPTED):
                continue
            said = hub.outcome.phases.get(uav, {}).values()
            if status == 1 and any(not text.startswith("ok") for text in said):
                continue  # it said why, in its phases
            during = hub.phase_now.get(uav, "start-up")
            text = f"{_exit_text(status)} during {during}"
            hub.outcome.exits[uav] = text
            log.add(hub.newest, "event", event_payload(hub.newest * period_s, "pilot_exited",
                                                       text, uav))
            if hub.go_tick is None and not hub.abort_reason:
                hub.abort_reason = f"UAV {uav}: pilot {text}"

    def drain(timeout_s: float) -> None:
        with contextlib.suppress(queue.Empty):
            record(inbox.get(timeout=timeout_s))
        watch_exits()
        if hub.abort_reason and hub.go_tick is None:
            if not hub.aborted:
                hub.aborted = True
                print(f"sil fly: abort, every vehicle lands: {hub.abort_reason}",
                      file=sys.stderr, flush=True)
            abort.put(hub.abort_reason.encode())
        elif len(hub.ready) == len(pilots):
            # Every pilot holds its start point: the scenario begins, for all at the same log
            # tick (past every take-off tick, with a margin for the pilots still holding).
            if hub.go_tick is None:
                hub.go_tick = hub.newest + 20
                print(f"sil fly: every UAV at its start point: the scenario begins at tick "
                      f"{hub.go_tick}", file=sys.stderr, flush=True)
            go.put(str(hub.go_tick).encode())
        log.flush_before(hub.newest - 40)  # the pilots are not in lockstep: a margin of 2 s

    # Ctrl-C and SIGTERM are counted, not raised: an exception in the middle of a log write would
    # leave the MCAP writer half-way through a record, and the file unreadable.
    signals = StopRequest()
    previous = request_stop_on(signals)
    try:
        while any(p.alive for p in pilots) and not signals.count:
            drain(0.2)
        if signals.count:
            hub.outcome.interrupted = True
            launcher.signal_all(signal.SIGINT)  # every pilot lands and disarms
            while any(p.alive for p in pilots) and signals.count < 2:  # a second: stop logging
                drain(0.2)
            _wait_all(launcher, pilots, 60.0)
        else:
            _wait_all(launcher, pilots, 5.0)
    finally:
        while True:
            try:
                record(inbox.get_nowait())
            except queue.Empty:
                break
        watch_exits()
        outcome = hub.outcome
        text = ("interrupted" if outcome.interrupted else
                "failed: " + "; ".join(outcome.failures) if outcome.failed else "completed")
        log.add(hub.newest + 1, "event", event_payload((hub.newest + 1) * period_s, "end", text))
        log.close()
        launcher.stop_all(grace_s=10.0)
        for handle in [*handles, go, abort]:
            handle.undeclare()
        session.close()
        restore_handlers(previous)
    return hub.outcome


def _wait_all(launcher: Launcher, pilots: list[ChildProcess], timeout_s: float) -> None:
    for pilot in pilots:
        launcher.wait(pilot, timeout_s)
