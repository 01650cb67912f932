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
import re
import signal
import sys
import time
from pathlib import Path
from typing import Any

from bridge.signing import signing_key_args
from sil.cli.common import (
    UsageError,
    check_log_path,
    default_log_path,
    positive_float,
    run_id,
    uav_count,
)
from sil.cli.run import add_controller_arguments, add_scenario_arguments, signing_key

__all__ = ["add_fly_commands", "cmd_fly", "cmd_pilot", "cmd_sitl"]


def _parameter(text: str) -> tuple[str, float]:
    """``argparse`` type of ``--param``: ``NAME=VALUE``, an autopilot parameter."""
    name, sep, value = text.partition("=")
    if not sep or not re.fullmatch(r"[A-Z][A-Z0-9_]{0,15}", name):
        raise argparse.ArgumentTypeError(
            f"expected NAME=VALUE with an autopilot parameter name (A-Z, 0-9, _; at most 16), "
            f"got {text!r}")
    try:
        number = float(value)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{name}: expected a number, got {value!r}") from None
    if not math.isfinite(number):
        raise argparse.ArgumentTypeError(f"{name}: must be finite, got {value}")
    return name, number


def _altitude(text: str) -> float:
    """``argparse`` type of ``--altitude-offset``: 0 to 100 m."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not 0.0 <= value <= 100.0:
        raise argparse.ArgumentTypeError(f"must be between 0 and 100 m, got {text}")
    return value


def _add_pilot_options(parser: argparse.ArgumentParser) -> None:
    """The options ``sil fly`` hands to each pilot."""
    from bridge.signing import add_signing_key_option
    from sil.mavlink.autopilot_settings import THRUST_MODES

    add_signing_key_option(parser)
    parser.add_argument(
        "--thrust-mode", choices=THRUST_MODES, default="auto",
        help="how the SET_ATTITUDE_TARGET thrust field is meant: auto (from the vehicle's "
             "GUID_OPTIONS bit 3: thrust, else ArduPilot's climb rate), or a mode to check "
             "against it (default: %(default)s)")
    parser.add_argument(
        "--hover-throttle", type=positive_float, default=None, metavar="H",
        help="thrust semantics: the field that holds the weight, in (0, 1), instead of the "
             "vehicle's MOT_THST_HOVER (default: read from the vehicle)")
    parser.add_argument(
        "--param", action="append", type=_parameter, default=[], metavar="NAME=VALUE",
        help="set an autopilot parameter over MAVLink before the flight, e.g. GUID_OPTIONS=8 "
             "(repeatable; default: none)")
    parser.add_argument(
        "--altitude-offset", type=_altitude, default=1.0, metavar="M",
        help="fly the scenario's z = 0 this high above UAV 1's ground, 0-100 m "
             "(default: %(default)s)")
    parser.add_argument(
        "--inner-loop", choices=("auto", "tuning"), default="auto",
        help="the TS's model of the autopilot's attitude loop: from its ATC_INPUT_TC where it "
             "reports one, or the tuning's own (default: %(default)s)")
    parser.add_argument(
        "--body-rates", choices=("auto", "send", "zero"), default="auto",
        help="the SET_ATTITUDE_TARGET body rates: zero into an input shaper (auto), or forced "
             "(default: %(default)s)")
    parser.add_argument(
        "--tracking-bound", type=positive_float, default=1.0, metavar="M",
        help="the scenario phase fails above this tracking RMS [m], and is cut short above "
             "3 times it for 2 s (default: %(default)s)")


def add_fly_commands(sub: Any) -> None:
    """Register ``sil fly`` and ``sil pilot``."""
    fly = sub.add_parser("fly", help="fly the formation's controllers on external MAVLink "
                                     "vehicles (ArduPilot / PX4 SITL, or sil world --mavlink)")
    add_scenario_arguments(fly, default_case=1)
    fly.add_argument("--autopilot", action="append", required=True, metavar="tcp:HOST:PORT",
                     help="one vehicle per endpoint, UAV 1 first (repeatable; required)")
    add_controller_arguments(fly)
    _add_pilot_options(fly)
    fly.add_argument("--log", type=Path, default=None, metavar="PATH",
                     help="MCAP log to write (default: logs/<run id>.mcap)")
    fly.add_argument("--force", action="store_true",
                     help="overwrite the log if it exists (default: refuse)")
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
    pilot.add_argument("--grant-file", type=Path, required=True, metavar="PATH",
                       help="the grant sil fly wrote for this pilot: the run's configuration "
                            "and keys, a 0600 file read once and deleted (required)")
    _add_pilot_options(pilot)


def _fly_spec(args: argparse.Namespace) -> Any:
    from sil.cli.run import build_spec, check_uncertainty_reaches

    ns = argparse.Namespace(
        scenario=args.scenario, case=args.case, uavs=len(args.autopilot),
        controller=args.controller, tuning=args.tuning, solver=args.solver,
        duration=args.duration, realtime=None, formation=None, formation_size=None,
        topology=None, link_loss=None, link_delay=None, seed=None, mismatch=None, wind=None,
        noise=None,
    )
    spec = build_spec(ns, args.run_id)
    check_uncertainty_reaches(spec, "sil fly's autopilots", controller_side=False)
    return spec


def _pilot_args(args: argparse.Namespace) -> list[str]:
    """``sil fly``'s pilot options, as each ``sil pilot`` takes them."""
    out = ["--thrust-mode", args.thrust_mode, "--altitude-offset", repr(args.altitude_offset),
           "--tracking-bound", repr(args.tracking_bound), "--inner-loop", args.inner_loop,
           "--body-rates", args.body_rates]
    if args.hover_throttle is not None:
        out += ["--hover-throttle", repr(args.hover_throttle)]
    for name, value in args.param:
        out += ["--param", f"{name}={value!r}"]
    return out + signing_key_args(args)


def _pilot_options(args: argparse.Namespace) -> Any:
    from sil.mavlink.pilot import PilotOptions

    return PilotOptions(thrust_mode=args.thrust_mode, hover_throttle=args.hover_throttle,
                        parameters=tuple(args.param), altitude_offset_m=args.altitude_offset,
                        tracking_bound_m=args.tracking_bound, inner_loop=args.inner_loop,
                        body_rates=args.body_rates, signing_key=signing_key(args))


def cmd_fly(args: argparse.Namespace) -> int:
    """``sil fly``."""
    from bridge.mavlink_link import LinkError, parse_endpoint
    from sil.logs.run_summary import print_summary
    from sil.mavlink.fly import fly_formation
    from sil.wire.transport import TransportError

    for endpoint in args.autopilot:
        try:
            parse_endpoint(endpoint)
        except LinkError as exc:
            raise UsageError(str(exc)) from None
    if args.hover_throttle is not None and not args.hover_throttle < 1.0:
        raise UsageError("--hover-throttle takes a throttle in (0, 1)")
    if args.hover_throttle is not None and args.thrust_mode == "climb-rate":
        raise UsageError("--hover-throttle applies to thrust semantics, not --thrust-mode "
                         "climb-rate")
    signing_key(args)  # a bad key file fails before any pilot starts
    spec = _fly_spec(args)
    log_path = default_log_path(args.log, spec.run_id)
    check_log_path(log_path, args.force)
    try:
        outcome = fly_formation(spec, args.autopilot, log_path, ["sil", *sys.argv[1:]],
                                _pilot_args(args))
    except TransportError as exc:
        raise UsageError(str(exc)) from None
    code = print_summary(log_path, args.json)
    for line in outcome.failures:
        print(f"sil fly: failed: {line}", file=sys.stderr)
    if outcome.interrupted:
        return 130
    return 1 if outcome.failed else code


def cmd_pilot(args: argparse.Namespace) -> int:
    """``sil pilot``: one UAV's flight (started by ``sil fly``); 0 when every phase succeeded."""
    from sil.mavlink.pilot import Pilot
    from sil.processes.stop_signals import StopRequest, request_stop_on
    from sil.wire.authentication import GrantError, take_grant
    from sil.wire.runspec import RunSpec
    from sil.wire.transport import TransportError, open_session

    try:
        grant = take_grant(args.grant_file)
        spec = RunSpec.from_json(grant["spec"])
        secret, hub_key = bytes.fromhex(grant["report_secret"]), bytes.fromhex(grant["hub_key"])
        if spec.run_id != args.run or int(grant["uav"]) != args.uav or len(secret) != 32 \
                or len(hub_key) != 32:
            raise ValueError(f"not UAV {args.uav}'s grant of run {args.run}")
    except (GrantError, KeyError, TypeError, ValueError) as exc:
        raise UsageError(f"the pilot's grant: {exc}") from None
    try:
        session = open_session("client", connect=[args.connect])
    except TransportError as exc:
        raise UsageError(str(exc)) from None
    stop = StopRequest()
    request_stop_on(stop)  # for the rest of the process: the pilot lands and disarms
    pilot = None
    try:
        pilot = Pilot(args.uav, args.autopilot, spec, session, _pilot_options(args), stop,
                      secret, hub_key)
        result = pilot.fly()
        print(json.dumps({"uav": args.uav, **result}), flush=True)
        return 0 if result["ok"] else 1
    finally:
        if pilot is not None:
            pilot.close()
        session.close()


def cmd_sitl(args: argparse.Namespace) -> int:
    """``sil sitl``: ArduCopter SITL instances at the scenario's start points, until Ctrl-C."""
    from sil.experiment.scenario_files import load_case
    from sil.mavlink.sitl import (
        JSON_AIRFRAMES,
        JSON_FRAME_RATE_HZ,
        SitlError,
        SitlFleet,
        find_arducopter,
        home_at,
        json_model,
    )
    from sil.processes.json_physics import json_port
    from sil.processes.stop_signals import StopRequest, request_stop_on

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
    stop = StopRequest()
    request_stop_on(stop, (signal.SIGTERM,))  # Ctrl-C stays a KeyboardInterrupt
    try:
        binary = find_arducopter(args.binary)
        model, defaults, extra, airframe = args.model, args.defaults, [], None
        if args.model.lower() == "json":
            if args.defaults is not None:
                raise UsageError("--model json loads the paper's airframe: --defaults does not "
                                 "apply")
            if args.spread != "start":
                raise UsageError("--model json puts every vehicle at its start point (its home):"
                                 " --spread same does not apply")
            model, defaults, extra = json_model(binary, args.frame,
                                                args.rate or JSON_FRAME_RATE_HZ)
            airframe = JSON_AIRFRAMES[args.frame]
        elif args.rate:
            extra = ["--rate", str(args.rate)]
        with SitlFleet(binary, homes, model, args.speedup, defaults=defaults,
                       first_instance=args.first_instance, extra_args=extra, airframe=airframe,
                       allow_frame_mismatch=args.allow_frame_mismatch) as fleet:
            for uav, sitl in enumerate(fleet.instances, start=1):
                physics = (f", physics on udp:127.0.0.1:{json_port(sitl.instance)}"
                           if airframe is not None else "")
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
