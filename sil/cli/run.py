"""The ``sil run``, ``sil world``, ``sil controller``, ``sil record`` and ``sil gcs`` commands.

Each checks its input, then calls one function of :mod:`sil.processes` (:mod:`~sil.processes.runs`,
:mod:`~sil.processes.gcs_follower`, a process's node) that does the rest.
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from controller.qp_problem import SOLVER_NAMES
from controller.registry import CONTROLLER_KINDS
from sil.cli.common import (
    UsageError,
    bounded,
    check_config,
    check_log_path,
    default_log_path,
    earth_point,
    ensure_plant,
    positive_float,
    uav_count,
)
from sil.cli.uncertainty_args import add_uncertainty_arguments, uncertainty_mapping
from sil.experiment.scenario import ScenarioError
from sil.experiment.scenario_files import available_cases
from sil.processes.run_input import check_capacity
from sil.simulation.envelope import check_start
from sil.wire.runspec import RunSpec

if TYPE_CHECKING:
    from sil.processes.gcs_follower import GcsOptions

__all__ = [
    "add_gcs_arguments",
    "add_run_arguments",
    "build_spec",
    "check_uncertainty_reaches",
    "cmd_controller",
    "cmd_gcs",
    "cmd_record",
    "cmd_run",
    "cmd_world",
    "gcs_options",
]


def build_spec(args: argparse.Namespace, run_id: str | None = None) -> RunSpec:
    """The run's configuration from the command line (the scenario is validated here)."""
    try:
        spec = RunSpec.create(
            case=args.case, scenario_path=args.scenario, n_uavs=args.uavs,
            controller=args.controller, tuning=args.tuning, solver=args.solver, run_id=run_id,
            duration_s=args.duration, realtime_factor=getattr(args, "realtime", None),
            formation_shape=getattr(args, "formation", None),
            formation_size_m=getattr(args, "formation_size", None),
            topology=getattr(args, "topology", None),
            uncertainty=uncertainty_mapping(args) if hasattr(args, "link_loss") else None,
        )
        check_start(spec.scenario(), spec.n_uavs)
    except ScenarioError as exc:
        raise UsageError(str(exc)) from None
    except ValueError as exc:
        raise UsageError(f"formation: {exc}") from None
    period = spec.tuning_object().translational_period_s
    if args.duration is not None and args.duration < period:
        raise UsageError(f"--duration {args.duration:g} s is shorter than one tick "
                         f"({period:g} s): nothing would fly")
    return spec


def add_scenario_arguments(parser: argparse.ArgumentParser, default_case: int) -> None:
    """``--case`` or ``--scenario``: what to fly (``sil run``, ``sil world``, ``sil fly``)."""
    which = parser.add_mutually_exclusive_group()
    which.add_argument("--case", default=str(default_case), choices=available_cases(),
                       help="the paper's case 1 or 2, or 2-one-uav: Case 2 with its impulses "
                            "on UAV 1 only (default: %(default)s)")
    which.add_argument("--scenario", type=Path, default=None, metavar="FILE.toml",
                       help="a scenario TOML file instead of --case (default: none)")


def add_controller_arguments(parser: argparse.ArgumentParser) -> None:
    """``--controller``, ``--tuning`` and ``--solver``."""
    parser.add_argument("--controller", choices=CONTROLLER_KINDS, default="impc",
                        help="formation controller (default: %(default)s)")
    parser.add_argument("--tuning", choices=("default", "paper"), default="default",
                        help="controller tuning (default: %(default)s)")
    parser.add_argument("--solver", choices=SOLVER_NAMES, default=SOLVER_NAMES[0],
                        help="QP solver: the exact dense active-set method in C, OSQP, or "
                        "Hildreth's procedure as in the paper (default: %(default)s)")
    parser.add_argument("--duration", type=bounded("--duration"), default=None, metavar="S",
                        help="simulated seconds to fly, at most 86400 (default: the "
                             "scenario's)")


def add_run_arguments(parser: argparse.ArgumentParser) -> None:
    """Options shared by ``sil run`` and ``sil world``: what to fly."""
    add_scenario_arguments(parser, default_case=2)
    parser.add_argument("--uavs", type=uav_count, default=None, metavar="N",
                        help="formation size, 1..255 (default: as many as the scenario lists "
                             "start points; another number starts each UAV on its reference)")
    add_controller_arguments(parser)
    parser.add_argument("--formation", choices=("triangle", "ring", "line", "grid"),
                        default=None, help="formation shape (default: the scenario's; "
                        "followers beyond the scenario's UAVs get offsets from it)")
    parser.add_argument("--formation-size", type=positive_float, default=None, metavar="M",
                        help="circumradius (ring, triangle) or spacing (line, grid) in metres "
                             "(default: the scenario's)")
    parser.add_argument("--topology", choices=("complete", "ring"), default=None,
                        help="communication graph of the consensus (default: the scenario's)")
    parser.add_argument("--realtime", type=bounded("--realtime"), nargs="?", const=1.0,
                        default=None, metavar="FACTOR",
                        help="pace to the wall clock, FACTOR (0.01-1000) times faster than real "
                             "time (FACTOR defaults to 1; without --realtime the run is lockstep "
                             "and deterministic)")
    parser.add_argument("--command-timeout", type=bounded("--command-timeout"), default=3.0,
                        metavar="S",
                        help="simulated seconds without a command before a vehicle enters "
                             "failsafe, at most 3600 (default: %(default)g, as ArduPilot's "
                             "GUID_TIMEOUT)")
    parser.add_argument("--tick-timeout", type=bounded("--tick-timeout"), default=10.0,
                        metavar="S",
                        help="lockstep: wall seconds to wait for a controller's answer before "
                             "declaring it hung, at most 3600 (default: %(default)g)")
    parser.add_argument("--fail-fast", action="store_true",
                        help="stop the run when a controller dies or hangs, or a vehicle "
                             "crashes (default: a vehicle without its controller enters "
                             "failsafe, a crashed one is disarmed, the others fly on)")
    parser.add_argument("--zenoh-config", type=Path, default=None, metavar="FILE",
                        help="Zenoh JSON5 config (TLS, mTLS, user/password) for every session "
                             "(default: none)")
    add_uncertainty_arguments(parser)


def check_uncertainty_reaches(spec: RunSpec, who: str, controller_side: bool) -> None:
    """Refuse an uncertainty this run would not apply: none of it with ``who`` flying the
    vehicles' physics (``controller_side`` False), or the sensor noise and the neighbour links,
    which act in our controllers, when ``who`` are the controllers."""
    uncertainty = spec.scenario().uncertainty
    if not controller_side and not uncertainty.is_none:
        raise UsageError(f"the scenario's uncertainty is not modelled with {who}: drop "
                         f"[uncertainty] and the uncertainty options")
    if controller_side and not (uncertainty.noise.is_zero and uncertainty.link.is_ideal):
        raise UsageError(f"sensor noise and neighbour links act in sil's controllers, and "
                         f"{who} fly these vehicles: drop --noise, --link-delay, --link-loss "
                         f"([uncertainty.noise], [uncertainty.link])")


def add_gcs_arguments(parser: argparse.ArgumentParser, required: bool = False) -> None:
    """``--gcs`` and its options (``sil run``, ``sil gcs``, ``sil replay``)."""
    parser.add_argument("--gcs", action="append", default=[], required=required,
                        metavar="ENDPOINT",
                        help="stream every UAV as a MAVLink system to a ground station: "
                             "udpout:HOST:PORT, udpin:, tcp: or tcpin: (repeatable; "
                             + ("required)" if required else "default: none)"))
    parser.add_argument("--gcs-rate", type=bounded("--gcs-rate"), default=10.0, metavar="HZ",
                        help="attitude and position messages per second, 0.01-1000 (default: "
                             "%(default)g; HEARTBEAT and SYS_STATUS at 1 Hz)")
    parser.add_argument("--home", type=earth_point, default="47.397742,8.545594,488",
                        metavar="LAT,LON,ALT",
                        help="the local origin on Earth for GLOBAL_POSITION_INT, in degrees "
                             "and metres (default: %(default)s, PX4 SITL's home)")
    from bridge.signing import add_signing_key_option

    add_signing_key_option(parser)  # the stream's, and sil run's vehicle links


def gcs_options(args: argparse.Namespace) -> GcsOptions | None:
    """The ground-station stream of ``--gcs``, ``--gcs-rate`` and ``--home`` (``None`` without
    ``--gcs``)."""
    if not getattr(args, "gcs", None):
        return None
    from sil.processes.gcs_follower import GcsOptions

    return GcsOptions(tuple(args.gcs), args.gcs_rate, args.home,
                      getattr(args, "signing_key_file", None))


def cmd_run(args: argparse.Namespace) -> int:
    """``sil run``: distributed by default, ``--inprocess`` for the one-process reference."""
    from sil.logs.metadata import run_metadata
    from sil.processes.runs import RunOptions, run_distributed, run_inprocess

    check_config(args.zenoh_config)
    if args.vehicle_links is not None:
        if args.inprocess:
            raise UsageError("--vehicle-links needs the distributed run (drop --inprocess)")
        _check_vehicle_base(args.vehicle_links)
        args.realtime = args.realtime or 1.0  # flown from outside: on the wall clock
        args.duration = args.duration or math.inf  # until --duration or Ctrl-C
    spec = build_spec(args, args.run_id)
    if args.vehicle_links is not None:
        check_uncertainty_reaches(spec, "--vehicle-links' companions", controller_side=True)
    distributed = not args.inprocess and args.vehicle_links is None
    # Before anything starts (its log's directory included): a formation this machine cannot
    # start or hold is refused in one line (RunInputError).
    check_capacity(spec.n_uavs, spec.n_uavs if distributed else 0,
                   spec.duration_s or spec.scenario().duration_s)
    log_path = default_log_path(args.log, spec.run_id)
    check_log_path(log_path, args.force)
    if args.listen is not None and not args.listen.startswith(("tcp/", "tls/", "quic/")):
        raise UsageError(f"--listen takes a Zenoh endpoint such as tcp/127.0.0.1:7447, "
                         f"got {args.listen!r}")
    if args.inprocess and spec.realtime_factor is not None:
        raise UsageError("--realtime needs the distributed run (drop --inprocess)")
    ensure_plant("sil run")
    metadata = run_metadata(["sil", *sys.argv[1:]] if args.argv is None else args.argv)
    options = RunOptions(
        as_json=args.json, command_timeout_s=args.command_timeout,
        tick_timeout_s=args.tick_timeout, fail_fast=args.fail_fast, gcs=gcs_options(args),
        listen=args.listen, zenoh_config=args.zenoh_config,
        scenario_args=(("--scenario", spec.scenario_source) if args.scenario
                       else ("--case", str(args.case))),
        vehicle_links=args.vehicle_links, signing_key_file=args.signing_key_file,
    )
    if args.signing_key_file is not None:
        signing_key(args)  # a bad key file fails before anything starts
    fly = run_inprocess if args.inprocess else run_distributed
    return fly(spec, log_path, metadata, options)


def cmd_world(args: argparse.Namespace) -> int:
    """``sil world``: serve a run as its hub (or, ``--autopilot-physics``, SITL's physics)."""
    from sil.processes.runs import serve_world
    from sil.processes.world import WorldOptions

    check_config(args.zenoh_config)
    if args.autopilot_physics is not None:
        from sil.cli.physics import cmd_world_physics

        duration, args.duration = args.duration, None  # physics seconds, not the scenario's
        spec = build_spec(args, args.run_id)
        check_uncertainty_reaches(spec, "--autopilot-physics", controller_side=False)
        return cmd_world_physics(args, spec, duration)
    if args.mavlink is not None:
        _check_vehicle_base(args.mavlink)
        # Vehicles flown from outside run on the wall clock, until --duration or Ctrl-C.
        args.realtime = args.realtime or 1.0
        args.duration = args.duration or math.inf
    spec = build_spec(args, args.run_id)
    if args.mavlink is not None:
        check_uncertainty_reaches(spec, "--mavlink's companions", controller_side=True)
    ensure_plant("sil world")
    return serve_world(spec, WorldOptions(
        listen=(args.listen,), zenoh_config=args.zenoh_config,
        command_timeout_s=args.command_timeout, tick_timeout_s=args.tick_timeout,
        startup_timeout_s=args.startup_timeout, fail_fast=args.fail_fast,
        wait_for_recorder=not args.no_recorder, wait_for=tuple(args.wait_for),
        mavlink=args.mavlink, grants_dir=args.grants_dir, signing_key=signing_key(args),
    ))


def signing_key(args: argparse.Namespace) -> bytes | None:
    """The key of ``--signing-key-file`` (None without one); a bad file is a usage error."""
    from bridge.signing import SigningError, signing_key_from_args

    try:
        return signing_key_from_args(args)
    except SigningError as exc:
        raise UsageError(f"--signing-key-file: {exc}") from None


def _check_vehicle_base(base: str) -> None:
    from bridge.mavlink_link import LinkError
    from bridge.vehicle_links import vehicle_endpoint

    try:
        vehicle_endpoint(base, 1)
    except LinkError as exc:
        raise UsageError(f"--mavlink / --vehicle-links: {exc}") from None


def cmd_controller(args: argparse.Namespace) -> int:
    """``sil controller``: fly one UAV of a run."""
    from sil.processes.controller_node import ControllerError, ControllerNode
    from sil.processes.stop_signals import install_stop_handlers
    from sil.wire.transport import TransportError

    check_config(args.zenoh_config)
    node = ControllerNode(args.uav, [args.connect], args.run, args.zenoh_config,
                          grant_file=args.grant_file)
    install_stop_handlers(node)
    try:
        return node.run()
    except (ControllerError, TransportError) as exc:
        raise UsageError(str(exc)) from None


def cmd_record(args: argparse.Namespace) -> int:
    """``sil record``: log a run to MCAP."""
    from sil.logs.metadata import run_metadata
    from sil.processes.recorder_node import RecorderNode
    from sil.processes.stop_signals import install_stop_handlers
    from sil.wire.transport import TransportError

    check_config(args.zenoh_config)
    check_log_path(args.log, args.force)
    command_line = args.command_line.split() if args.command_line else ["sil", *sys.argv[1:]]
    node = RecorderNode(args.log, [args.connect], args.run, run_metadata(command_line),
                        args.zenoh_config, grant_file=args.grant_file)
    install_stop_handlers(node)
    try:
        status = node.run()
    except TransportError as exc:
        raise UsageError(str(exc)) from None
    if not args.quiet and args.log.is_file():
        size = args.log.stat().st_size / 2**20
        print(f"sil record: wrote {args.log} ({size:.1f} MiB)", file=sys.stderr)
    return status


def cmd_gcs(args: argparse.Namespace) -> int:
    """``sil gcs``: follow a run and stream it to ground stations until the world is gone."""
    from sil.processes.gcs_follower import follow_run

    check_config(args.zenoh_config)
    gcs = gcs_options(args)
    assert gcs is not None  # --gcs is required
    return follow_run(args.connect, args.run, gcs, args.zenoh_config, args.grant_file)
