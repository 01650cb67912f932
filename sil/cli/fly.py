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
import math
import signal
import sys
import threading
import time
from pathlib import Path
from typing import Any

from sil.cli.common import (
    UsageError,
    check_log_path,
    positive_float,
    print_summary,
    run_id,
    uav_count,
)
from sil.cli.run import add_controller_arguments, add_scenario_arguments

__all__ = ["add_fly_commands", "cmd_fly", "cmd_pilot", "cmd_sitl"]


def add_fly_commands(sub: Any) -> None:
    """Register ``sil fly`` and ``sil pilot``."""
    from sil.mavlink.pilot import THRUST_MODES

    fly = sub.add_parser("fly", help="fly the formation's controllers on external MAVLink "
                                     "vehicles (ArduPilot / PX4 SITL, or sil world --mavlink)")
    add_scenario_arguments(fly, default_case=1)
    fly.add_argument("--autopilot", action="append", required=True, metavar="tcp:HOST:PORT",
                     help="one vehicle per endpoint, UAV 1 first (repeatable; required)")
    add_controller_arguments(fly)
    fly.add_argument("--thrust-mode", choices=THRUST_MODES, default="thrust",
                     help="how the SET_ATTITUDE_TARGET thrust field is meant: normalised thrust "
                          "(PX4, ours, ArduPilot with GUID_OPTIONS bit 3) or ArduPilot's "
                          "default climb rate (default: %(default)s)")
    fly.add_argument("--hover-throttle", type=positive_float, default=None, metavar="H",
                     help="with --thrust-mode thrust: send U1 / (m g) * H, H being the "
                          "autopilot's hover throttle (ArduPilot MOT_THST_HOVER, or measured; "
                          "default: none, thrust is U1 / U1max)")
    fly.add_argument("--log", type=Path, default=None, metavar="PATH",
                     help="MCAP log to write (default: logs/<run id>.mcap)")
    fly.add_argument("--run-id", type=run_id, default=None, metavar="ID",
                     help="run id: 1-64 letters, digits, '_' or '-' (default: generated)")
    fly.add_argument("--json", action="store_true",
                     help="print the summary as one JSON object instead of tables")

    pilot = sub.add_parser("pilot", help="(started by sil fly) fly one UAV on one vehicle")
    pilot.add_argument("--uav", type=uav_count, required=True, metavar="I",
                       help="the UAV to fly, 1..255 (required)")
    pilot.add_argument("--autopilot", required=True, metavar="tcp:HOST:PORT",
                       help="the vehicle's MAVLink endpoint (required)")
    pilot.add_argument("--connect", required=True, metavar="ENDPOINT",
                       help="sil fly's Zenoh endpoint (required)")
    pilot.add_argument("--run", type=run_id, required=True, metavar="ID",
                       help="run id (required)")
    pilot.add_argument("--thrust-mode", choices=THRUST_MODES, default="thrust",
                       help="as sil fly's (default: %(default)s)")
    pilot.add_argument("--hover-throttle", type=positive_float, default=None, metavar="H",
                       help="as sil fly's (default: none)")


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
    from sil.mavlink.fly import fly_formation
    from sil.run.transport import TransportError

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
    check_log_path(log_path)
    pilot_args = ["--thrust-mode", args.thrust_mode,
                  *(["--hover-throttle", repr(args.hover_throttle)] if args.hover_throttle else [])]
    try:
        outcome = fly_formation(spec, args.autopilot, log_path, ["sil", *sys.argv[1:]],
                                pilot_args)
    except TransportError as exc:
        raise UsageError(str(exc)) from None
    failed, interrupted = outcome.failed, outcome.interrupted
    if failed:
        for uav in failed:
            print(f"sil fly: pilot {uav} failed", file=sys.stderr)
    code = print_summary(log_path, args.json)
    return 130 if interrupted else (1 if failed else code)


def cmd_pilot(args: argparse.Namespace) -> int:
    """``sil pilot``: one UAV's flight (started by ``sil fly``)."""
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


def cmd_sitl(args: argparse.Namespace) -> int:
    """``sil sitl``: ArduCopter SITL instances at the scenario's start points, until Ctrl-C."""
    from sil.mavlink.sitl import (
        JSON_FRAME_RATE_HZ,
        SitlError,
        SitlFleet,
        find_arducopter,
        home_at,
        json_model,
    )
    from sil.run.json_physics import json_port
    from sil.run.scenario_files import load_case

    try:
        reference = [float(v) for v in args.home.split(",")]
    except ValueError:
        raise UsageError(f"--home takes LAT,LON,ALT,YAW, got {args.home!r}") from None
    if len(reference) != 4 or not all(math.isfinite(v) for v in reference) \
            or not -90.0 < reference[0] < 90.0 or not -180.0 <= reference[1] <= 180.0:
        raise UsageError(f"--home takes LAT,LON,ALT,YAW on Earth, got {args.home!r}")
    starts = load_case(args.case).initial_positions(args.uavs)
    homes = [home_at(reference, *(p[:2] if args.spread == "start" else (0.0, 0.0)))
             for p in starts]
    stop = threading.Event()
    signal.signal(signal.SIGTERM, lambda *_: stop.set())
    try:
        binary = find_arducopter(args.binary)
        model, defaults, extra = args.model, None, []
        if args.model.lower() == "json":
            if args.spread != "start":
                raise UsageError("--model json puts every vehicle at its start point (its home):"
                                 " --spread same does not apply")
            model, defaults, extra = json_model(binary, args.frame,
                                                args.rate or JSON_FRAME_RATE_HZ)
        elif args.rate:
            extra = ["--rate", str(args.rate)]
        with SitlFleet(binary, homes, model, args.speedup, defaults=defaults,
                       first_instance=args.first_instance, extra_args=extra) as fleet:
            for uav, sitl in enumerate(fleet.instances, start=1):
                physics = (f", physics on udp:127.0.0.1:{json_port(sitl.instance)}"
                           if defaults else "")
                print(f"UAV {uav}: {sitl.endpoint} (system {sitl.sysid}, home {sitl.home}"
                      f"{physics})", flush=True)
            deadline = time.monotonic() + (args.duration or math.inf)
            reported: set[int] = set()
            try:
                while not stop.wait(0.5) and time.monotonic() < deadline:
                    dead = fleet.dead()
                    for uav in sorted(set(dead) - reported):  # reported once; the others go on
                        print(f"sil sitl: error: instance of UAV {uav} exited", file=sys.stderr,
                              flush=True)
                        reported.add(uav)
                    if len(dead) == len(fleet.instances):
                        return 1
            except KeyboardInterrupt:
                pass
            if reported:
                return 1
    except SitlError as exc:
        raise UsageError(str(exc)) from None
    return 0
