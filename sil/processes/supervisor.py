"""The distributed run (``sil run``): the world, the recorder, a controller process per UAV and
the optional ground-station stream, started together, watched, and stopped together.

The supervisor is not on the lockstep path: it starts the processes (:mod:`sil.processes.launcher`),
shows the world's clock as a progress bar, and on Ctrl-C or SIGTERM asks the world to stop first
(so the recorder finalises the log) before it stops everyone else.
"""

from __future__ import annotations

import math
import shutil
import signal
import tempfile
import threading
from dataclasses import dataclass, field
from pathlib import Path

from sil.experiment.uncertainty.options import to_flags
from sil.processes.exit_status import EXIT_LOG_FAILED
from sil.processes.launcher import Launcher, LaunchError
from sil.processes.stop_signals import StopRequest, request_stop_on, restore_handlers
from sil.wire.runspec import RunSpec

__all__ = ["DistributedRun", "RunStartError", "connect_endpoint"]


class RunStartError(RuntimeError):
    """The world could not start (its own one-line reason)."""


def connect_endpoint(listen: str) -> str:
    """Where a local client connects to reach a world listening on ``listen``."""
    for wildcard in ("0.0.0.0", "[::]"):
        listen = listen.replace(wildcard, "127.0.0.1")
    return listen


@dataclass(frozen=True)
class DistributedRun:
    """How to start the processes of one distributed run.

    Attributes
    ----------
    spec : RunSpec
        What to fly.
    log_path : Path
        The MCAP log the recorder writes.
    listen : str
        The world's Zenoh endpoint.
    command_line : str
        Stored in the log's metadata.
    scenario_args : list of str
        ``--case K`` or ``--scenario PATH``, as the user gave it.
    command_timeout_s, tick_timeout_s : float
        Passed to the world (``--command-timeout``, ``--tick-timeout``).
    fail_fast : bool
        Stop the run when a controller dies or hangs.
    zenoh_config : Path, optional
        JSON5 configuration for every session.
    gcs_args : list of str
        ``--gcs ...`` options of a ground-station stream (empty: none).
    vehicle_links : str, optional
        ``--vehicle-links``: no controllers, every UAV a MAVLink vehicle on this base endpoint.
    signing_key_file : Path, optional
        The MAVLink 2 signing key file of the vehicle links (passed to the world).
    """

    spec: RunSpec
    log_path: Path
    listen: str
    command_line: str
    scenario_args: list[str]
    command_timeout_s: float = 3.0
    tick_timeout_s: float = 10.0
    fail_fast: bool = False
    zenoh_config: Path | None = None
    gcs_args: list[str] = field(default_factory=list)
    vehicle_links: str | None = None
    signing_key_file: Path | None = None

    def _world_args(self) -> list[str]:
        spec = self.spec
        return [
            "world", "--listen", self.listen, "--run-id", spec.run_id,
            "--uavs", str(spec.n_uavs), "--controller", spec.controller,
            "--tuning", spec.tuning, "--solver", spec.solver,
            "--command-timeout", repr(self.command_timeout_s),
            "--tick-timeout", repr(self.tick_timeout_s),
            *self.scenario_args,
            *(["--duration", repr(spec.duration_s)]
              if spec.duration_s and math.isfinite(spec.duration_s) else []),
            *(["--realtime", repr(spec.realtime_factor)] if spec.realtime_factor else []),
            *(["--fail-fast"] if self.fail_fast else []),
            *(["--formation", spec.formation_shape] if spec.formation_shape else []),
            *(["--formation-size", repr(spec.formation_size_m)]
              if spec.formation_size_m else []),
            *(["--topology", spec.topology] if spec.topology else []),
            *to_flags(spec.uncertainty or {}),
            *(["--wait-for", "gcs"] if self.gcs_args else []),
            *(["--mavlink", self.vehicle_links] if self.vehicle_links else []),
            *(["--signing-key-file", str(self.signing_key_file)]
              if self.vehicle_links and self.signing_key_file else []),
            *self._config_args(),
        ]

    def _config_args(self) -> list[str]:
        return ["--zenoh-config", str(self.zenoh_config)] if self.zenoh_config else []

    def fly(self) -> tuple[int, bool, list[str]]:
        """Start every process, wait for the world to finish, stop everyone.

        Returns
        -------
        status : int
            The world's exit status (130 when interrupted).
        interrupted : bool
            Whether Ctrl-C or SIGTERM ended the run.
        died : list of str
            One line per process of the run that died (the world or the recorder killed by a
            signal, the recorder exiting with an error), e.g. "the world was killed by signal
            9".

        Raises
        ------
        RunStartError
            The world did not start (bad endpoint, busy port, ...), with its reason.
        """
        spec, connect = self.spec, connect_endpoint(self.listen)
        config = self._config_args()
        # Set by Ctrl-C or SIGTERM, not raised: a handler raising while a child is forked raises
        # in an at-fork callback, where Python prints "Exception ignored" and drops it.  The
        # waits below see it (Launcher.wait_or_stop) and raise at a safe point.
        stop_requested = StopRequest()
        launcher = Launcher(stop=stop_requested)
        stop_progress = threading.Event()
        progress: threading.Thread | None = None
        interrupted = False
        died: list[str] = []

        def checkpoint() -> None:
            if stop_requested.is_set():
                raise KeyboardInterrupt

        grants: Path | None = None
        previous = request_stop_on(stop_requested)
        try:
            # The run's own processes get their grants privately (files 0600 in this 0700
            # directory, written by the world, read and deleted by each): no claim is open.
            grants = Path(tempfile.mkdtemp(prefix="sil-grants-"))
            world = launcher.start("world", [*self._world_args(), "--grants-dir", str(grants)],
                                   capture_stdout=True, relay=False)
            checkpoint()
            try:
                launcher.wait_for_line(world, "ready", timeout_s=60.0)
            except LaunchError as exc:
                raise RunStartError(str(exc).removeprefix("sil world: error: ")) from None
            launcher.relay(world)
            recorder = launcher.start("recorder", [
                "record", "--connect", connect, "--run", spec.run_id, "--log", str(self.log_path),
                "--command-line", self.command_line, "--quiet", *config,
                "--grant-file", str(grants / "recorder.json"),
                # sil run has checked the path (an existing log only with its --force).
                "--force",
            ])
            if self.gcs_args and world.alive:
                launcher.start("gcs", ["gcs", "--connect", connect, "--run", spec.run_id,
                                       *self.gcs_args, *config,
                                       "--grant-file", str(grants / "gcs.json")])
            for uav in range(1, 0 if self.vehicle_links else spec.n_uavs + 1):
                if not world.alive:  # it gave up or died: never a process after the run ended
                    break
                launcher.start(f"controller {uav}", [
                    "controller", "--uav", str(uav), "--connect", connect, "--run", spec.run_id,
                    *config, "--grant-file", str(grants / f"controller-{uav}.json"),
                ])
                checkpoint()
            progress = _progress(connect, spec, self.zenoh_config, stop_progress)
            status = launcher.wait_or_stop(world, also=recorder)
            if status is None:  # the recorder ended first
                if not self.log_path.exists():  # it could not start the log: nothing to fly for
                    died.append("stopped: the recorder could not start the log (said above)")
                    for child in launcher.children:
                        child.relaying = child.name == "world"
                    launcher.signal_all(signal.SIGINT, ["world"])
                status = launcher.wait_or_stop(world)
            recorded = launcher.wait(recorder, 60.0)
            died += [text for text in (_death("the world", status),
                                      _death("the recorder", recorded, ok=(0, 3) if status == 0
                                             else (0, 3, 130))) if text]
            if recorded == EXIT_LOG_FAILED and self.log_path.exists():  # its line said why
                died = [*died[:-1], "the recorder could not write the log on; the flight flew "
                                    "on unrecorded"]
            elif recorded == EXIT_LOG_FAILED:
                died = died[:-1]
        except KeyboardInterrupt:
            interrupted = True
            for child in launcher.children:  # the run's one line says it; not each process
                child.relaying = child.name == "world"
            launcher.signal_all(signal.SIGINT, ["world"])
            for child in launcher.children:
                if child.name == "world":
                    launcher.wait(child, 30.0)
            if not self.log_path.exists():
                # The recorder has not opened the log (it may never have met the world): a
                # stop now either ends it at once or, if it is opening the log, finalises it.
                launcher.signal_all(signal.SIGTERM, ["recorder"])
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
            restore_handlers(previous)
            if grants is not None:
                shutil.rmtree(grants, ignore_errors=True)  # what a process did not take
        return status, interrupted, died


def _death(who: str, status: int | None, ok: tuple[int, ...] = (0, 1, 2, 130)) -> str:
    """How ``who`` ended, when it died ("" when its status is an ordinary one)."""
    if status is None:
        return f"{who} did not end within 60 s of the world"
    if status < 0:
        try:
            name = signal.Signals(-status).name
        except ValueError:
            name = f"signal {-status}"
        return f"{who} was killed by {name} (signal {-status})"
    return "" if status in ok else f"{who} exited with status {status}"


def _progress(connect: str, spec: RunSpec, zenoh_config: Path | None,
              stop: threading.Event) -> threading.Thread:
    """A thread that shows the world's clock as a progress bar on stderr."""
    import zenoh
    from rich.console import Console
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    from sil.wire.messages import Clock
    from sil.wire.protocol import split_bundle
    from sil.wire.transport import Keys, open_session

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
            flying = f"{scenario.name} x{spec.n_uavs}"
            task = progress.add_task(f"{flying}: starting the processes",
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
                        progress.update(task, description=flying,
                                        completed=Clock.FromString(payload).time_s)
            subscriber.undeclare()
        session.close()

    thread = threading.Thread(target=run, daemon=True)
    thread.start()
    return thread
