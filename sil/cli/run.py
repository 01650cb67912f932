"""The ``sil run``, ``sil world``, ``sil controller`` and ``sil record`` commands."""

from __future__ import annotations

import argparse
import datetime as _dt
import json
import math
import os
import secrets
import signal
import sys
import threading
from pathlib import Path

from controller.qp_problem import SOLVER_NAMES
from sil.run.runspec import RunSpec
from sil.run.scenario_files import SCENARIO_DIR, load_case, load_scenario_file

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


class UsageError(Exception):
    """Bad input: one line, exit status 2."""


def _scenario_text(args: argparse.Namespace) -> tuple[str, str]:
    if args.scenario is not None:
        load_scenario_file(args.scenario)  # validates, with a message naming the key
        return args.scenario.read_text(), str(args.scenario)
    load_case(args.case)
    return (SCENARIO_DIR / f"case{args.case}.toml").read_text(), f"case{args.case}"


def build_spec(args: argparse.Namespace, run_id: str | None = None) -> RunSpec:
    """The run's configuration from the command line (the scenario is validated here)."""
    text, source = _scenario_text(args)
    if run_id is None:
        stamp = _dt.datetime.now().strftime("%Y%m%d-%H%M%S")
        run_id = f"{Path(source).stem}-{args.controller}-{stamp}-{secrets.token_hex(2)}"
    spec = RunSpec(
        run_id=run_id,
        scenario_toml=text,
        scenario_source=source,
        n_uavs=args.uavs,
        controller=args.controller,
        tuning=args.tuning,
        solver=args.solver,
        duration_s=args.duration,
        realtime_factor=getattr(args, "realtime", None),
        formation_shape=getattr(args, "formation", None),
        formation_size_m=getattr(args, "formation_size", None),
        topology=getattr(args, "topology", None),
    )
    try:
        spec.scenario().formation(spec.n_uavs)
    except ValueError as exc:
        raise UsageError(f"formation: {exc}") from None
    return spec


def add_run_arguments(parser: argparse.ArgumentParser, positive_int, positive_float) -> None:
    """Options shared by ``sil run`` and ``sil world``: what to fly."""
    which = parser.add_mutually_exclusive_group()
    which.add_argument("--case", type=int, default=2, help="the paper's case 1 or 2 (default 2)")
    which.add_argument("--scenario", type=Path, help="a scenario TOML file instead of --case")
    parser.add_argument("--uavs", type=positive_int, default=3, help="formation size (default 3)")
    parser.add_argument("--controller", choices=("impc", "rmpc", "smc"), default="impc",
                        help="formation controller (default: %(default)s)")
    parser.add_argument("--tuning", choices=("default", "paper"), default="default",
                        help="controller tuning (default: %(default)s)")
    parser.add_argument("--solver", choices=SOLVER_NAMES, default=SOLVER_NAMES[0],
                        help="QP solver: the exact dense active-set method in C, OSQP, or "
                        "Hildreth's procedure as in the paper (default: %(default)s)")
    parser.add_argument("--duration", type=positive_float, default=None,
                        help="override the scenario's duration [s]")
    parser.add_argument("--formation", choices=("triangle", "ring", "line", "grid"),
                        default=None, help="formation shape (default: the scenario's; "
                        "followers beyond the scenario's UAVs get offsets from it)")
    parser.add_argument("--formation-size", type=positive_float, default=None,
                        help="circumradius (ring, triangle) or spacing (line, grid) [m]")
    parser.add_argument("--topology", choices=("complete", "ring"), default=None,
                        help="communication graph of the consensus (default: the scenario's)")
    parser.add_argument("--realtime", type=positive_float, nargs="?", const=1.0, default=None,
                        metavar="FACTOR",
                        help="pace to the wall clock, FACTOR times faster than real time "
                             "(default 1); without it the run is lockstep and deterministic")
    parser.add_argument("--command-timeout", type=positive_float, default=3.0,
                        help="simulated seconds without a command before a vehicle enters "
                             "failsafe (default 3, as ArduPilot's GUID_TIMEOUT)")
    parser.add_argument("--tick-timeout", type=positive_float, default=10.0,
                        help="lockstep: wall seconds to wait for a controller's answer before "
                             "declaring it hung (default 10)")
    parser.add_argument("--fail-fast", action="store_true",
                        help="stop the run when a controller dies or hangs")
    parser.add_argument("--zenoh-config", type=Path, default=None,
                        help="Zenoh JSON5 config (TLS, mTLS, user/password) for every session")


def add_gcs_arguments(parser: argparse.ArgumentParser, positive_float,
                      required: bool = False) -> None:
    """``--gcs`` and its options (``sil run``, ``sil gcs``, ``sil replay``)."""
    parser.add_argument("--gcs", action="append", default=[], required=required,
                        metavar="ENDPOINT",
                        help="stream every UAV as a MAVLink system to a ground station: "
                             "udpout:HOST:PORT, udpin:, tcp: or tcpin: (repeatable)")
    parser.add_argument("--gcs-rate", type=positive_float, default=10.0, metavar="HZ",
                        help="attitude and position messages per second (default 10; "
                             "HEARTBEAT and SYS_STATUS at 1 Hz)")
    parser.add_argument("--home", default="47.397742,8.545594,488", metavar="LAT,LON,ALT",
                        help="where the local origin is, for GLOBAL_POSITION_INT (default: "
                             "PX4 SITL's home)")


def open_gcs_bridge(args: argparse.Namespace, spec: RunSpec):
    """The :class:`sil.mavlink.gcs_bridge.GcsBridge` of ``--gcs`` (``None`` without it)."""
    if not getattr(args, "gcs", None):
        return None
    from bridge.gcs import GcsError, GcsTelemetry, Home
    from sil.mavlink.gcs_bridge import GcsBridge

    try:
        telemetry = GcsTelemetry(args.gcs, spec.n_uavs, spec.tuning_object().translational_period_s,
                                 args.gcs_rate, Home.parse(args.home))
    except GcsError as exc:
        raise UsageError(str(exc)) from None
    return GcsBridge(telemetry, spec.n_uavs)


def _gcs_args(args: argparse.Namespace) -> list[str]:
    out = [item for endpoint in args.gcs for item in ("--gcs", endpoint)]
    return [*out, "--gcs-rate", repr(args.gcs_rate), "--home", args.home] if out else []


def _check_log_path(path: Path) -> None:
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        with open(path, "ab"):
            pass
    except OSError as exc:
        raise UsageError(f"cannot write the log {path}: {exc.strerror or exc}") from None


def _check_config(path: Path | None) -> None:
    if path is not None and not path.is_file():
        raise UsageError(f"no such Zenoh config file: {path}")


def _connect_endpoint(listen: str) -> str:
    """Where a local client connects to reach a world listening on ``listen``."""
    for wildcard in ("0.0.0.0", "[::]"):
        listen = listen.replace(wildcard, "127.0.0.1")
    return listen


def _print_summary(log_path: Path, as_json: bool) -> int:
    from sil.logs.report import flight_metrics, make_console, print_flight_summary
    from sil.logs.summary import flight_from_log

    result, events = flight_from_log(log_path)
    if as_json:
        print(json.dumps({
            "completed": result.completed,
            "stop_reason": result.stop_reason,
            "log": str(log_path),
            "events": events,
            "uavs": flight_metrics(result),
        }))
    else:
        console = make_console()
        for event in events:
            if " end " not in event:
                console.print(f"event: {event}")
        print_flight_summary(result, console)
        console.print(f"log: {log_path}")
    return 0 if result.completed else 1


def cmd_run(args: argparse.Namespace) -> int:
    """``sil run``: distributed by default, ``--inprocess`` for the one-process reference."""
    from fmu.build import ensure_fmu
    from sil.logs.metadata import run_metadata

    _check_config(args.zenoh_config)
    if args.vehicle_links is not None:
        if args.inprocess:
            raise UsageError("--vehicle-links needs the distributed run (drop --inprocess)")
        _check_vehicle_base(args.vehicle_links)
        args.realtime = args.realtime or 1.0  # flown from outside: on the wall clock
        args.duration = args.duration or math.inf  # until --duration or Ctrl-C
    spec = build_spec(args, args.run_id)
    log_path = args.log if args.log is not None else Path("logs") / f"{spec.run_id}.mcap"
    _check_log_path(log_path)
    if args.listen is not None and not args.listen.startswith(("tcp/", "tls/", "quic/")):
        raise UsageError(f"--listen takes a Zenoh endpoint such as tcp/127.0.0.1:7447, "
                         f"got {args.listen!r}")
    ensure_fmu()
    metadata = run_metadata(["sil", *sys.argv[1:]] if args.argv is None else args.argv)
    if args.inprocess:
        return _run_inprocess(spec, log_path, metadata, args)
    return _run_distributed(spec, log_path, metadata, args)


def _run_inprocess(spec: RunSpec, log_path: Path, metadata: dict, args: argparse.Namespace) -> int:
    from sil.logs.recorder_node import open_run_log
    from sil.run.closed_loop import fly_in_process

    if spec.realtime_factor is not None:
        raise UsageError("--realtime needs the distributed run (drop --inprocess)")
    gcs = open_gcs_bridge(args, spec)
    log = open_run_log(log_path, spec, metadata)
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
            command_timeout_s=args.command_timeout,
        )
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        log.close()
        if gcs is not None:
            gcs.close()
    return _print_summary(log_path, args.json)


def _progress(connect: str, spec: RunSpec, zenoh_config: Path | None, stop: threading.Event):
    """A thread that shows the world's clock as a progress bar on stderr."""
    import zenoh
    from rich.console import Console
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    from sil.run.messages import Clock
    from sil.run.protocol import split_bundle
    from sil.run.transport import Keys, open_session

    scenario = spec.scenario()
    duration = spec.duration_s or scenario.duration_s

    def run() -> None:
        console = Console(stderr=True)
        if not console.is_terminal:  # nobody sees a bar: do not receive the world's bundles
            return
        try:
            session = open_session("client", connect=[connect], config_file=zenoh_config)
        except Exception:  # progress is cosmetic: never fail the run for it
            return
        with Progress(
            TextColumn("[bold]{task.description}"), BarColumn(),
            TextColumn("{task.completed:.1f}/{task.total:.0f} s"), TimeElapsedColumn(),
            console=console, transient=True,
        ) as progress:
            task = progress.add_task(f"{scenario.name} x{spec.n_uavs}",
                                     total=duration if math.isfinite(duration) else None)
            # The latest bundle only, kept on Zenoh's side and read 10 times a second: the bar
            # costs this process no Python work per tick.
            subscriber = session.declare_subscriber(
                Keys(spec.run_id).world, zenoh.handlers.RingChannel(1)
            )
            while not stop.wait(0.1):
                sample = subscriber.try_recv()
                if sample is None:
                    continue
                try:
                    parts = split_bundle(bytes(sample.payload), nested=False)
                except Exception:  # not a bundle: nothing to show
                    continue
                for topic, _, payload in parts:
                    if topic == "clock":
                        progress.update(task, completed=Clock.FromString(payload).time_s)
            subscriber.undeclare()
        session.close()

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    return thread


def _run_distributed(
    spec: RunSpec, log_path: Path, metadata: dict, args: argparse.Namespace
) -> int:
    from sil.run.launcher import Launcher, LaunchError
    from sil.run.transport import free_loopback_port

    listen = args.listen or f"tcp/127.0.0.1:{free_loopback_port()}"
    connect = _connect_endpoint(listen)
    launcher = Launcher()
    config = ["--zenoh-config", str(args.zenoh_config)] if args.zenoh_config else []
    world_args = [
        "world", "--listen", listen, "--run-id", spec.run_id, "--uavs", str(spec.n_uavs),
        "--controller", spec.controller, "--tuning", spec.tuning, "--solver", spec.solver,
        "--command-timeout", repr(args.command_timeout), "--tick-timeout", repr(args.tick_timeout),
        *(["--scenario", spec.scenario_source] if args.scenario else ["--case", str(args.case)]),
        *(["--duration", repr(spec.duration_s)]
          if spec.duration_s and math.isfinite(spec.duration_s) else []),
        *(["--realtime", repr(spec.realtime_factor)] if spec.realtime_factor else []),
        *(["--fail-fast"] if args.fail_fast else []),
        *(["--formation", spec.formation_shape] if spec.formation_shape else []),
        *(["--formation-size", repr(spec.formation_size_m)] if spec.formation_size_m else []),
        *(["--topology", spec.topology] if spec.topology else []),
        *(["--wait-for", "gcs"] if args.gcs else []),
        *(["--mavlink", args.vehicle_links] if args.vehicle_links else []),
        *config,
    ]
    if args.gcs:
        open_gcs_bridge(args, spec).close()  # bad endpoints fail here, before anything starts
    stop_progress = threading.Event()
    progress: threading.Thread | None = None
    interrupted = False

    def on_term(signum: int, frame: object) -> None:
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGTERM, on_term)
    try:
        world = launcher.start("world", world_args, capture_stdout=True, relay=False)
        try:
            launcher.wait_for_line(world, "ready", timeout_s=60.0)
        except LaunchError as exc:
            raise UsageError(str(exc).removeprefix("sil world: error: ")) from None
        launcher.relay(world)
        recorder = launcher.start("recorder", [
            "record", "--connect", connect, "--run", spec.run_id, "--log", str(log_path),
            "--command-line", metadata["run"]["command_line"], *config,
        ])
        if args.gcs:
            launcher.start("gcs", ["gcs", "--connect", connect, "--run", spec.run_id,
                                   *_gcs_args(args), *config])
        for uav in range(1, 0 if args.vehicle_links else spec.n_uavs + 1):
            launcher.start(f"controller {uav}", [
                "controller", "--uav", str(uav), "--connect", connect, "--run", spec.run_id,
                *config,
            ])
        progress = _progress(connect, spec, args.zenoh_config, stop_progress)
        status = launcher.wait(world)
        launcher.wait(recorder, 60.0)
    except KeyboardInterrupt:
        interrupted = True
        launcher.signal_all(signal.SIGINT, ["world"])
        for child in launcher.children:
            if child.name == "world":
                launcher.wait(child, 30.0)
        for child in launcher.children:
            if child.name == "recorder":
                launcher.wait(child, 30.0)
        status = 130
    finally:
        stop_progress.set()
        if progress is not None:
            # Joined, not left as a daemon: a thread still inside Zenoh (Rust) when the
            # interpreter exits is torn down by a forced unwind, and the process aborts.
            progress.join(timeout=10.0)
        launcher.stop_all(grace_s=10.0)
        signal.signal(signal.SIGTERM, previous)
    if status == 2:
        return 2
    try:
        code = _print_summary(log_path, args.json)
    except Exception as exc:  # a log that cannot be read is reported, not raised
        print(f"sil run: error: cannot read the log {log_path}: {exc}", file=sys.stderr)
        return 1
    return 130 if interrupted else (status if status else code)


def cmd_world(args: argparse.Namespace) -> int:
    """``sil world``: serve a run as its hub."""
    from bridge.mavlink_link import LinkError
    from sil.run.transport import TransportError
    from sil.run.world import WorldOptions, WorldServer, install_stop_handlers

    _check_config(args.zenoh_config)
    if args.mavlink is not None:
        _check_vehicle_base(args.mavlink)
        # Vehicles flown from outside run on the wall clock, until --duration or Ctrl-C.
        args.realtime = args.realtime or 1.0
        args.duration = args.duration or math.inf
    spec = build_spec(args, args.run_id)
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
    from sil.run.controller_node import ControllerError, ControllerNode, install_stop_handlers
    from sil.run.transport import TransportError

    _check_config(args.zenoh_config)
    node = ControllerNode(args.uav, [args.connect], args.run, args.zenoh_config)
    install_stop_handlers(node)
    try:
        return node.run()
    except (ControllerError, TransportError) as exc:
        raise UsageError(str(exc)) from None


def cmd_record(args: argparse.Namespace) -> int:
    """``sil record``: log a run to MCAP."""
    from sil.logs.metadata import run_metadata
    from sil.logs.recorder_node import RecorderNode, install_stop_handlers
    from sil.run.transport import TransportError

    _check_config(args.zenoh_config)
    _check_log_path(args.log)
    command_line = args.command_line.split() if args.command_line else ["sil", *sys.argv[1:]]
    node = RecorderNode(args.log, [args.connect], args.run, run_metadata(command_line),
                        args.zenoh_config)
    install_stop_handlers(node)
    try:
        return node.run()
    except TransportError as exc:
        raise UsageError(str(exc)) from None


__all__ += ["UsageError"]
_ = os  # re-exported for tests that patch the environment


def cmd_gcs(args: argparse.Namespace) -> int:
    """``sil gcs``: follow a run and stream it to ground stations until the world is gone."""
    import zenoh

    from sil.run.runspec import RunSpec
    from sil.run.transport import Keys, TransportError, open_session

    _check_config(args.zenoh_config)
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
        bridge = open_gcs_bridge(args, spec)
        gone = threading.Event()

        def on_world(sample: zenoh.Sample) -> None:
            if sample.kind == zenoh.SampleKind.DELETE:
                gone.set()

        watch = session.liveliness().declare_subscriber(keys.alive("world"), on_world,
                                                         history=True)
        bridge.subscribe(session, keys)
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
