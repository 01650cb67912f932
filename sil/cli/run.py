"""The ``sil run``, ``sil world``, ``sil controller`` and ``sil record`` commands."""

from __future__ import annotations

import argparse
import math
import signal
import sys
import threading
from pathlib import Path

from controller.qp_problem import SOLVER_NAMES
from sil.cli.common import (
    EXIT_PROCESS_DIED,
    UsageError,
    check_config,
    check_log_path,
    earth_point,
    ensure_plant,
    positive_float,
    print_summary,
    uav_count,
)
from sil.experiment.scenario import ScenarioError
from sil.experiment.scenario_files import available_cases
from sil.simulation.envelope import check_start
from sil.wire.runspec import RunSpec

__all__ = [
    "add_gcs_arguments",
    "add_run_arguments",
    "build_spec",
    "cmd_controller",
    "cmd_gcs",
    "cmd_record",
    "cmd_run",
    "cmd_world",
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
        )
        check_start(spec.scenario(), spec.n_uavs)
    except ScenarioError as exc:
        raise UsageError(str(exc)) from None
    except ValueError as exc:
        raise UsageError(f"formation: {exc}") from None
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
    parser.add_argument("--controller", choices=("impc", "rmpc", "smc"), default="impc",
                        help="formation controller (default: %(default)s)")
    parser.add_argument("--tuning", choices=("default", "paper"), default="default",
                        help="controller tuning (default: %(default)s)")
    parser.add_argument("--solver", choices=SOLVER_NAMES, default=SOLVER_NAMES[0],
                        help="QP solver: the exact dense active-set method in C, OSQP, or "
                        "Hildreth's procedure as in the paper (default: %(default)s)")
    parser.add_argument("--duration", type=positive_float, default=None, metavar="S",
                        help="simulated seconds to fly (default: the scenario's)")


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
    parser.add_argument("--realtime", type=positive_float, nargs="?", const=1.0, default=None,
                        metavar="FACTOR",
                        help="pace to the wall clock, FACTOR times faster than real time "
                             "(FACTOR defaults to 1; without --realtime the run is lockstep "
                             "and deterministic)")
    parser.add_argument("--command-timeout", type=positive_float, default=3.0, metavar="S",
                        help="simulated seconds without a command before a vehicle enters "
                             "failsafe (default: %(default)g, as ArduPilot's GUID_TIMEOUT)")
    parser.add_argument("--tick-timeout", type=positive_float, default=10.0, metavar="S",
                        help="lockstep: wall seconds to wait for a controller's answer before "
                             "declaring it hung (default: %(default)g)")
    parser.add_argument("--fail-fast", action="store_true",
                        help="stop the run when a controller dies or hangs, or a vehicle "
                             "crashes (default: a vehicle without its controller enters "
                             "failsafe, a crashed one is disarmed, the others fly on)")
    parser.add_argument("--zenoh-config", type=Path, default=None, metavar="FILE",
                        help="Zenoh JSON5 config (TLS, mTLS, user/password) for every session "
                             "(default: none)")


def add_gcs_arguments(parser: argparse.ArgumentParser, required: bool = False) -> None:
    """``--gcs`` and its options (``sil run``, ``sil gcs``, ``sil replay``)."""
    parser.add_argument("--gcs", action="append", default=[], required=required,
                        metavar="ENDPOINT",
                        help="stream every UAV as a MAVLink system to a ground station: "
                             "udpout:HOST:PORT, udpin:, tcp: or tcpin: (repeatable; "
                             + ("required)" if required else "default: none)"))
    parser.add_argument("--gcs-rate", type=positive_float, default=10.0, metavar="HZ",
                        help="attitude and position messages per second (default: %(default)g; "
                             "HEARTBEAT and SYS_STATUS at 1 Hz)")
    parser.add_argument("--home", type=earth_point, default="47.397742,8.545594,488",
                        metavar="LAT,LON,ALT",
                        help="the local origin on Earth for GLOBAL_POSITION_INT, in degrees "
                             "and metres (default: %(default)s, PX4 SITL's home)")


def open_gcs_bridge(args: argparse.Namespace, spec: RunSpec):
    """The :class:`sil.processes.gcs_bridge.GcsBridge` of ``--gcs`` (``None`` without it)."""
    if not getattr(args, "gcs", None):
        return None
    from bridge.gcs import GcsError, GcsTelemetry, Home
    from sil.processes.gcs_bridge import GcsBridge

    try:
        telemetry = GcsTelemetry(args.gcs, spec.n_uavs, spec.tuning_object().translational_period_s,
                                 args.gcs_rate, Home.parse(args.home))
    except GcsError as exc:
        raise UsageError(str(exc)) from None
    return GcsBridge(telemetry, spec.n_uavs)


def _gcs_args(args: argparse.Namespace) -> list[str]:
    out = [item for endpoint in args.gcs for item in ("--gcs", endpoint)]
    return [*out, "--gcs-rate", repr(args.gcs_rate), "--home", args.home] if out else []


def cmd_run(args: argparse.Namespace) -> int:
    """``sil run``: distributed by default, ``--inprocess`` for the one-process reference."""
    from sil.logs.metadata import run_metadata

    check_config(args.zenoh_config)
    if args.vehicle_links is not None:
        if args.inprocess:
            raise UsageError("--vehicle-links needs the distributed run (drop --inprocess)")
        _check_vehicle_base(args.vehicle_links)
        args.realtime = args.realtime or 1.0  # flown from outside: on the wall clock
        args.duration = args.duration or math.inf  # until --duration or Ctrl-C
    spec = build_spec(args, args.run_id)
    log_path = args.log if args.log is not None else Path("logs") / f"{spec.run_id}.mcap"
    check_log_path(log_path, args.force)
    if args.listen is not None and not args.listen.startswith(("tcp/", "tls/", "quic/")):
        raise UsageError(f"--listen takes a Zenoh endpoint such as tcp/127.0.0.1:7447, "
                         f"got {args.listen!r}")
    ensure_plant("sil run")
    metadata = run_metadata(["sil", *sys.argv[1:]] if args.argv is None else args.argv)
    if args.inprocess:
        return _run_inprocess(spec, log_path, metadata, args)
    return _run_distributed(spec, log_path, metadata, args)


def _run_inprocess(spec: RunSpec, log_path: Path, metadata: dict, args: argparse.Namespace) -> int:
    from sil.logs.recording import RecordingError
    from sil.processes.recorder_node import open_run_log
    from sil.simulation.closed_loop import fly_in_process

    if spec.realtime_factor is not None:
        raise UsageError("--realtime needs the distributed run (drop --inprocess)")
    gcs = open_gcs_bridge(args, spec)
    try:
        log = open_run_log(log_path, spec, metadata)
    except RecordingError as exc:  # no room to start it (nothing is left behind)
        if gcs is not None:
            gcs.close()
        raise UsageError(str(exc)) from None
    # Ctrl-C and SIGTERM stop the flight between two ticks, never in the middle of a log write
    # (that would leave the MCAP writer half-way through a record, and the file unreadable).
    stop = threading.Event()
    previous = {sig: signal.signal(sig, lambda *_: stop.set())
                for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        def sink(tick: int, publications: list) -> None:
            if stop.is_set():
                raise KeyboardInterrupt
            for pub in publications:
                log.add(tick, pub.topic, pub.payload)
            log.flush_before(tick + 1)
            if gcs is not None:
                gcs.feed((pub.topic, tick, pub.payload) for pub in publications)

        fly_in_process(
            spec.scenario(), spec.tuning_object(), spec.n_uavs, spec.controller,  # type: ignore[arg-type]
            spec.solver, duration_s=spec.duration_s, sink=sink,  # type: ignore[arg-type]
            command_timeout_s=args.command_timeout, fail_fast=args.fail_fast,
        )
    except RecordingError as exc:  # the disk full: the log ended complete where it filled
        print(f"sil run: error: {exc}; the flight stopped there", file=sys.stderr)
        return EXIT_PROCESS_DIED
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        log.close()
        if gcs is not None:
            gcs.close()
    return print_summary(log_path, args.json)


def _run_distributed(
    spec: RunSpec, log_path: Path, metadata: dict, args: argparse.Namespace
) -> int:
    from sil.processes.supervisor import DistributedRun, RunStartError
    from sil.wire.transport import free_loopback_port

    if args.gcs:
        open_gcs_bridge(args, spec).close()  # bad endpoints fail here, before anything starts
    run = DistributedRun(
        spec=spec, log_path=log_path,
        listen=args.listen or f"tcp/127.0.0.1:{free_loopback_port()}",
        command_line=metadata["run"]["command_line"],
        scenario_args=(["--scenario", spec.scenario_source] if args.scenario
                       else ["--case", str(args.case)]),
        command_timeout_s=args.command_timeout, tick_timeout_s=args.tick_timeout,
        fail_fast=args.fail_fast, zenoh_config=args.zenoh_config, gcs_args=_gcs_args(args),
        vehicle_links=args.vehicle_links,
    )
    try:
        status, interrupted, died = run.fly()
    except RunStartError as exc:
        raise UsageError(str(exc)) from None
    for line in died:
        print(f"sil run: {line}", file=sys.stderr)
    if status == 2 and not died:
        return 2
    if interrupted and not log_path.exists():
        print("sil run: interrupted before the recorder opened the log: no log written",
              file=sys.stderr)
        return 130
    if died and not log_path.exists():
        return EXIT_PROCESS_DIED
    try:
        code = print_summary(log_path, args.json)
    except Exception as exc:  # a log that cannot be read is reported, not raised
        print(f"sil run: error: cannot read the log {log_path}: {exc}", file=sys.stderr)
        return EXIT_PROCESS_DIED if died else 1
    if died:
        return EXIT_PROCESS_DIED
    return 130 if interrupted else (status if status else code)


def cmd_world(args: argparse.Namespace) -> int:
    """``sil world``: serve a run as its hub."""
    from bridge.mavlink_link import LinkError
    from sil.processes.stop_signals import install_stop_handlers
    from sil.processes.world import WorldOptions, WorldServer
    from sil.wire.transport import TransportError

    check_config(args.zenoh_config)
    if args.autopilot_physics is not None:
        from sil.cli.physics import serve_autopilot_physics

        duration, args.duration = args.duration, None  # physics seconds, not the scenario's
        return serve_autopilot_physics(args, build_spec(args, args.run_id), duration)
    if args.mavlink is not None:
        _check_vehicle_base(args.mavlink)
        # Vehicles flown from outside run on the wall clock, until --duration or Ctrl-C.
        args.realtime = args.realtime or 1.0
        args.duration = args.duration or math.inf
    spec = build_spec(args, args.run_id)
    ensure_plant("sil world")
    options = WorldOptions(
        listen=(args.listen,), zenoh_config=args.zenoh_config,
        command_timeout_s=args.command_timeout, tick_timeout_s=args.tick_timeout,
        startup_timeout_s=args.startup_timeout, fail_fast=args.fail_fast,
        wait_for_recorder=not args.no_recorder, wait_for=tuple(args.wait_for),
        mavlink=args.mavlink,
    )
    server = WorldServer(spec, options)
    install_stop_handlers(server)

    def ready() -> None:
        print(f"ready {args.listen} {spec.run_id}", flush=True)
        print(f"sil world: run {spec.run_id} listening on {args.listen}", file=sys.stderr,
              flush=True)
        if args.mavlink:
            from bridge.vehicle_links import vehicle_endpoint

            for uav in range(1, spec.n_uavs + 1):
                print(f"sil world: UAV {uav} is a MAVLink vehicle on "
                      f"{vehicle_endpoint(args.mavlink, uav)}", file=sys.stderr, flush=True)

    try:
        return server.serve(ready)
    except (TransportError, LinkError) as exc:
        raise UsageError(str(exc)) from None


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
    node = ControllerNode(args.uav, [args.connect], args.run, args.zenoh_config)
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
                        args.zenoh_config)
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
    import zenoh

    from sil.wire.authentication import claim_observer_role
    from sil.wire.runspec import RunSpec
    from sil.wire.transport import Keys, TransportError, open_session

    check_config(args.zenoh_config)
    try:
        session = open_session("client", connect=[args.connect], config_file=args.zenoh_config)
    except TransportError as exc:
        raise UsageError(str(exc)) from None
    keys = Keys(args.run)
    try:
        replies = [r.ok for r in session.get(f"{keys.root}/info", timeout=10.0) if r.ok]
        if not replies:
            raise UsageError(f"run {args.run} not found at {args.connect}")
        spec = RunSpec.from_json(bytes(replies[0].payload))
        try:
            grant = claim_observer_role(session, keys, "observer/gcs")
        except RuntimeError as exc:
            raise UsageError(str(exc)) from None
        bridge = open_gcs_bridge(args, spec)
        gone = threading.Event()

        def on_world(sample: zenoh.Sample) -> None:
            if sample.kind == zenoh.SampleKind.DELETE:
                gone.set()

        watch = session.liveliness().declare_subscriber(keys.alive("world"), on_world,
                                                         history=True)
        bridge.subscribe(session, keys, grant)
        token = session.liveliness().declare_token(keys.alive("gcs"))
        signal.signal(signal.SIGTERM, lambda *_: gone.set())
        try:
            while not gone.wait(0.5):
                pass
        except KeyboardInterrupt:
            pass
        finally:
            token.undeclare()
            watch.undeclare()
            bridge.close()
    finally:
        session.close()
    return 0
