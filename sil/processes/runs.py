"""A run flown from one command: in this process (``sil run --inprocess``), as a process per
part (``sil run``), or served as a run's hub (``sil world``).

Each takes the run's configuration (a :class:`~sil.wire.runspec.RunSpec`), where its log goes
and a dataclass of options; what the command line has checked is not checked again, and what
only a run can find out (a busy port, an endpoint that does not open) raises
:class:`~sil.processes.run_input.RunInputError`.  The printed lines and exit statuses are the
commands' own (README, "Exit status").
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from sil.processes.exit_status import EXIT_PROCESS_DIED
from sil.processes.gcs_follower import GcsOptions, open_gcs_bridge
from sil.processes.run_input import RunInputError
from sil.wire.runspec import RunSpec

if TYPE_CHECKING:
    from sil.processes.world import WorldOptions

__all__ = ["RunOptions", "run_distributed", "run_inprocess", "serve_world"]

#: Exit status of a run ended by Ctrl-C or SIGTERM.
_EXIT_INTERRUPTED = 130


@dataclass(frozen=True)
class RunOptions:
    """How ``sil run`` flies a spec (everything that is not the run's configuration).

    Attributes
    ----------
    as_json : bool
        Print the summary as one JSON object instead of the tables.
    command_timeout_s : float
        Simulated seconds without a command before a vehicle enters failsafe.
    tick_timeout_s : float
        Distributed lockstep: wall seconds to wait for a controller's answer.
    fail_fast : bool
        Stop the run when a controller dies or hangs, or a vehicle crashes.
    gcs : GcsOptions, optional
        Stream the run to ground stations.
    listen : str, optional
        Distributed: the world's Zenoh endpoint (default: a free loopback port).
    zenoh_config : Path, optional
        Distributed: JSON5 configuration of every session.
    scenario_args : tuple of str
        Distributed: ``--case K`` or ``--scenario PATH``, as the user gave it, for the world.
    vehicle_links : str, optional
        Distributed: no controllers, every UAV a MAVLink vehicle on this base endpoint.
    signing_key_file : Path, optional
        ``--signing-key-file``: the MAVLink 2 signing key of the vehicle links (its path is
        handed to the world, never the key).
    """

    as_json: bool = False
    command_timeout_s: float = 3.0
    tick_timeout_s: float = 10.0
    fail_fast: bool = False
    gcs: GcsOptions | None = None
    listen: str | None = None
    zenoh_config: Path | None = None
    scenario_args: tuple[str, ...] = ()
    vehicle_links: str | None = None
    signing_key_file: Path | None = None


def _say(text: str) -> None:
    print(f"sil run: {text}", file=sys.stderr)


def run_inprocess(spec: RunSpec, log_path: Path, metadata: dict[str, Any],
                  options: RunOptions) -> int:
    """Fly ``spec`` in this process, in lockstep, logged to ``log_path``; print its summary.

    Ctrl-C and SIGTERM stop the flight between two ticks, never in the middle of a log write
    (that would leave the MCAP writer half-way through a record, and the file unreadable).

    Returns
    -------
    int
        The summary's status (0: completed without a crash, else 1), or
        :data:`EXIT_PROCESS_DIED` when the disk filled (the log ends complete where it did).

    Raises
    ------
    RunInputError
        A ground-station endpoint that does not open, or no room to start the log (nothing
        is left behind).
    """
    from sil.logs.log_process import LogProcess
    from sil.logs.recording import RecordingError
    from sil.logs.run_summary import print_summary
    from sil.processes.recorder_node import open_run_log
    from sil.processes.stop_signals import StopRequest, catching_stop_signals
    from sil.simulation.closed_loop import fly_in_process

    gcs = None if options.gcs is None else open_gcs_bridge(options.gcs, spec)
    try:
        # written by a process of its own (the flight's thread when it cannot fork): on a
        # free core a logged flight costs about what a bare one does, and a kill -9 of the
        # flight still leaves a complete log
        log = LogProcess(open_run_log(log_path, spec, metadata))
    except RecordingError as exc:
        if gcs is not None:
            gcs.close()
        raise RunInputError(str(exc)) from None
    stop = StopRequest()

    def sink(tick: int, publications: list) -> None:
        if stop.is_set():
            raise KeyboardInterrupt
        log.add_tick(tick, publications)
        if gcs is not None:
            gcs.feed((pub.topic, tick, pub.payload) for pub in publications)

    try:
        with catching_stop_signals(stop):
            fly_in_process(
                spec.scenario(), spec.tuning_object(), spec.n_uavs,
                spec.controller, spec.solver,  # type: ignore[arg-type]
                duration_s=spec.duration_s, sink=sink,
                command_timeout_s=options.command_timeout_s, fail_fast=options.fail_fast,
            )
    except RecordingError as exc:  # the disk full: the log ended complete where it filled
        _say(f"error: {exc}; the flight stopped there")
        return EXIT_PROCESS_DIED
    finally:
        log.close()
        if gcs is not None:
            gcs.close()
    return print_summary(log_path, options.as_json)


def run_distributed(spec: RunSpec, log_path: Path, metadata: dict[str, Any],
                    options: RunOptions) -> int:
    """Fly ``spec`` as a process per part (world, recorder to ``log_path``, a controller per
    UAV, the ground-station stream), then print its summary and say which process died.

    Returns
    -------
    int
        The world's status or the summary's (0: completed without a crash, 1: not), 2 when the
        world refused to start after saying why, 130 when interrupted,
        :data:`EXIT_PROCESS_DIED` when a process of the run died.

    Raises
    ------
    RunInputError
        A ground-station endpoint that does not open, or the world could not start.
    """
    from sil.logs.run_summary import print_summary
    from sil.processes.supervisor import DistributedRun, RunStartError
    from sil.wire.transport import free_loopback_port

    if options.gcs is not None:
        open_gcs_bridge(options.gcs, spec).close()  # bad endpoints fail here, before anything
    run = DistributedRun(
        spec=spec, log_path=log_path,
        listen=options.listen or f"tcp/127.0.0.1:{free_loopback_port()}",
        command_line=metadata["run"]["command_line"], scenario_args=list(options.scenario_args),
        command_timeout_s=options.command_timeout_s, tick_timeout_s=options.tick_timeout_s,
        fail_fast=options.fail_fast, zenoh_config=options.zenoh_config,
        gcs_args=[] if options.gcs is None else options.gcs.child_args(),
        vehicle_links=options.vehicle_links, signing_key_file=options.signing_key_file,
    )
    try:
        status, interrupted, died = run.fly()
    except RunStartError as exc:
        raise RunInputError(str(exc)) from None
    for line in died:
        _say(line)
    if status == 2 and not died:
        return 2
    if interrupted and not log_path.exists():
        _say("interrupted before the recorder opened the log: no log written")
        return _EXIT_INTERRUPTED
    if died and not log_path.exists():
        return EXIT_PROCESS_DIED
    try:
        code = print_summary(log_path, options.as_json)
    except Exception as exc:  # a log that cannot be read is reported, not raised
        _say(f"error: cannot read the log {log_path}: {exc}")
        return EXIT_PROCESS_DIED if died else 1
    if died:
        return EXIT_PROCESS_DIED
    return _EXIT_INTERRUPTED if interrupted else (status if status else code)


def serve_world(spec: RunSpec, options: WorldOptions) -> int:
    """Serve ``spec`` as its run's hub (``sil world``) until the run ends; a stop signal before
    it serves ends the process at once, afterwards it ends the run.

    Parameters
    ----------
    spec : RunSpec
        The run's configuration.
    options : WorldOptions
        Endpoints (the first is the one said), timeouts, fault policy, MAVLink vehicles.

    Returns
    -------
    int
        The world's exit status.

    Raises
    ------
    RunInputError
        An endpoint that does not open (a busy port, a bad Zenoh or MAVLink endpoint).
    """
    from bridge.mavlink_link import LinkError
    from sil.processes.stop_signals import install_stop_handlers
    from sil.processes.world import WorldServer
    from sil.wire.transport import TransportError

    server = WorldServer(spec, options)
    install_stop_handlers(server)
    listen = options.listen[0]

    def ready() -> None:
        print(f"ready {listen} {spec.run_id}", flush=True)
        print(f"sil world: run {spec.run_id} listening on {listen}", file=sys.stderr,
              flush=True)
        if options.mavlink:
            from bridge.vehicle_links import vehicle_endpoint

            for uav in range(1, spec.n_uavs + 1):
                print(f"sil world: UAV {uav} is a MAVLink vehicle on "
                      f"{vehicle_endpoint(options.mavlink, uav)}", file=sys.stderr, flush=True)

    try:
        return server.serve(ready)
    except (TransportError, LinkError) as exc:
        raise RunInputError(str(exc)) from None
