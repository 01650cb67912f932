"""``sil fly``: the formation's controllers flying external MAVLink vehicles (autopilot SITL).

``sil fly --case K --autopilot tcp:127.0.0.1:5760 [--autopilot tcp:127.0.0.1:5770 ...]`` is the
hub: a Zenoh peer on loopback that answers the run's ``info`` query, starts one ``sil pilot``
process per endpoint (:mod:`sil.mavlink.pilot`, UAV ``i`` for the ``i``-th endpoint), and logs every
pilot's bundles to MCAP like a SIL run (states from the vehicles' telemetry, the commands sent,
diagnostics, timing, the flight's events).  Ctrl-C makes every pilot land and disarm.
"""

from __future__ import annotations

import argparse
import json
import queue
import signal
import sys
import threading
from pathlib import Path
from typing import Any

from controller.qp_problem import SOLVER_NAMES

__all__ = ["add_fly_commands", "cmd_fly", "cmd_pilot"]


def add_fly_commands(sub: Any, positive_float: Any) -> None:
    """Register ``sil fly`` and ``sil pilot``."""
    from sil.mavlink.pilot import THRUST_MODES

    fly = sub.add_parser("fly", help="fly the formation's controllers on external MAVLink "
                                     "vehicles (ArduPilot / PX4 SITL, or sil world --mavlink)")
    which = fly.add_mutually_exclusive_group()
    which.add_argument("--case", type=int, default=1, help="the paper's case 1 or 2 (default 1)")
    which.add_argument("--scenario", type=Path, help="a scenario TOML file instead of --case")
    fly.add_argument("--autopilot", action="append", required=True, metavar="tcp:HOST:PORT",
                     help="one vehicle per endpoint, UAV 1 first (repeatable)")
    fly.add_argument("--controller", choices=("impc", "rmpc", "smc"), default="impc")
    fly.add_argument("--tuning", choices=("default", "paper"), default="default")
    fly.add_argument("--solver", choices=SOLVER_NAMES, default=SOLVER_NAMES[0])
    fly.add_argument("--duration", type=positive_float, default=None,
                     help="override the scenario's duration [s]")
    fly.add_argument("--thrust-mode", choices=THRUST_MODES, default="thrust",
                     help="how the SET_ATTITUDE_TARGET thrust field is meant: normalised thrust "
                          "(PX4, ours, ArduPilot with GUID_OPTIONS bit 3) or ArduPilot's "
                          "default climb rate (default: %(default)s)")
    fly.add_argument("--hover-throttle", type=positive_float, default=None, metavar="H",
                     help="with --thrust-mode thrust: send U1 / (m g) * H, H being the "
                          "autopilot's hover throttle (ArduPilot MOT_THST_HOVER, or measured)")
    fly.add_argument("--log", type=Path, default=None, help="MCAP log (default: logs/<run>.mcap)")
    fly.add_argument("--run-id", default=None, help="run id (default: generated)")
    fly.add_argument("--json", action="store_true", help="print the summary as JSON")

    pilot = sub.add_parser("pilot", help="(started by sil fly) fly one UAV on one vehicle")
    pilot.add_argument("--uav", type=int, required=True)
    pilot.add_argument("--autopilot", required=True, metavar="tcp:HOST:PORT")
    pilot.add_argument("--connect", required=True, help="sil fly's Zenoh endpoint")
    pilot.add_argument("--run", required=True)
    pilot.add_argument("--thrust-mode", choices=THRUST_MODES, default="thrust")
    pilot.add_argument("--hover-throttle", type=positive_float, default=None)


def _fly_spec(args: argparse.Namespace) -> Any:
    from sil.cli.run import build_spec

    ns = argparse.Namespace(
        scenario=args.scenario, case=args.case, uavs=len(args.autopilot),
        controller=args.controller, tuning=args.tuning, solver=args.solver,
        duration=args.duration, realtime=None, formation=None, formation_size=None,
        topology=None,
    )
    return build_spec(ns, args.run_id)


def cmd_fly(args: argparse.Namespace) -> int:
    """``sil fly``."""
    from bridge.mavlink_link import LinkError, parse_endpoint
    from sil.cli.run import UsageError, _check_log_path, _print_summary
    from sil.logs.metadata import run_metadata
    from sil.logs.recorder_node import open_run_log
    from sil.run.launcher import Launcher
    from sil.run.messages import RunEvent
    from sil.run.protocol import event_payload, split_bundle
    from sil.run.transport import Keys, TransportError, free_loopback_port, open_session

    for endpoint in args.autopilot:
        try:
            parse_endpoint(endpoint)
        except LinkError as exc:
            raise UsageError(str(exc)) from None
    if args.hover_throttle is not None and not (args.hover_throttle < 1.0
                                                and args.thrust_mode == "thrust"):
        raise UsageError("--hover-throttle takes a throttle in (0, 1), with --thrust-mode thrust")
    spec = _fly_spec(args)
    log_path = args.log if args.log is not None else Path("logs") / f"{spec.run_id}.mcap"
    _check_log_path(log_path)
    listen = f"tcp/127.0.0.1:{free_loopback_port()}"
    try:
        session = open_session("peer", listen=[listen])
    except TransportError as exc:
        raise UsageError(str(exc)) from None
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
    metadata = run_metadata(["sil", *sys.argv[1:]])
    metadata["run"]["flown_by"] = "sil fly"  # external vehicles: sil replay --verify does not apply
    log = open_run_log(log_path, spec, metadata)
    launcher = Launcher()
    interrupted = False
    pilots = [
        launcher.start(f"pilot {uav}", [
            "pilot", "--uav", str(uav), "--autopilot", endpoint, "--connect", listen,
            "--run", spec.run_id, "--thrust-mode", args.thrust_mode,
            *(["--hover-throttle", repr(args.hover_throttle)] if args.hover_throttle else []),
        ])
        for uav, endpoint in enumerate(args.autopilot, start=1)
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
    if failed:
        for uav in failed:
            print(f"sil fly: pilot {uav} failed", file=sys.stderr)
    code = _print_summary(log_path, args.json)
    return 130 if interrupted else (1 if failed else code)


def cmd_pilot(args: argparse.Namespace) -> int:
    """``sil pilot``: one UAV's flight (started by ``sil fly``)."""
    from sil.cli.run import UsageError
    from sil.mavlink.pilot import Pilot, PilotError
    from sil.run.runspec import RunSpec
    from sil.run.transport import Keys, TransportError, open_session

    try:
        session = open_session("client", connect=[args.connect])
    except TransportError as exc:
        raise UsageError(str(exc)) from None
    stop = threading.Event()
    signal.signal(signal.SIGINT, lambda *_: stop.set())
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    pilot = None
    try:
        replies = [r.ok for r in session.get(f"{Keys(args.run).root}/info", timeout=10.0)
                   if r.ok]
        if not replies:
            raise UsageError(f"run {args.run} not found at {args.connect}")
        spec = RunSpec.from_json(bytes(replies[0].payload))
        pilot = Pilot(args.uav, args.autopilot, spec, session, args.thrust_mode, stop,
                      args.hover_throttle)
        result = pilot.fly()
        print(json.dumps({"uav": args.uav, **result}), flush=True)
        return 0
    except PilotError as exc:
        print(f"sil pilot {args.uav}: error: {exc}", file=sys.stderr)
        return 1
    finally:
        if pilot is not None:
            pilot.close()
        session.close()
