"""The ``sil`` command line.

Every failure a user can cause (bad option, bad scenario, unwritable path, ...) ends with one
line on stderr and exit status 2; nothing prints a traceback.
"""

from __future__ import annotations

import argparse
from pathlib import Path
from typing import NoReturn

from controller.registry import CONTROLLER_KINDS
from sil.cli.common import (
    EXIT_USAGE,
    bounded,
    positive_float,
    positive_int,
    run_id,
    uav_count,
)
from sil.cli.study_parser import add_study_parser
from sil.experiment.scenario_files import available_cases
from sil.mavlink.sitl import DEFAULT_REFERENCE
from sil.processes.run_input import WORLD_STARTUP_TIMEOUT_S
from sil.study.tuning_map import HORIZONS, INPUT_WEIGHTS

__all__ = ["build_parser", "chosen_parser", "command_name"]



class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors."""

    def error(self, message: str) -> NoReturn:
        # What the user typed may hold characters that end a line (\x1e, \x85...): escaped,
        # so that the error stays one line.
        one_line = "".join(c if c.isprintable() else repr(c)[1:-1] for c in message)
        self.exit(EXIT_USAGE, f"{self.prog}: error: {one_line}\n")


def _parameter_files(text: str) -> list[Path]:
    """``argparse`` type of ``sil sitl --defaults``: comma-separated paths (ArduPilot's
    ``--defaults``), none empty."""
    paths = text.split(",")
    if not all(p.strip() for p in paths):
        raise argparse.ArgumentTypeError(f"expected FILE[,FILE...], got {text!r}")
    return [Path(p) for p in paths]


def _add_client_arguments(parser: argparse.ArgumentParser, run_required: bool) -> None:
    """``--connect``, ``--run`` and ``--zenoh-config`` of a process that joins a run."""
    parser.add_argument("--connect", required=True, metavar="ENDPOINT",
                        help="the world's endpoint, tcp/HOST:PORT (required)")
    parser.add_argument("--run", type=run_id, required=run_required, default=None, metavar="ID",
                        help="run id (required)" if run_required
                        else "run id (default: the only run reachable)")
    parser.add_argument("--zenoh-config", type=Path, default=None, metavar="FILE",
                        help="Zenoh JSON5 config: TLS, mTLS, user/password (default: none)")
    parser.add_argument("--grant-file", type=Path, default=None, metavar="FILE",
                        help="the grant its world wrote for this process (0600), read and "
                             "deleted: how sil run starts its own (default: claim on the "
                             "network)")


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``sil`` and its sub-commands."""
    parser = _Parser(
        prog="sil",
        description="Software-in-the-loop formation flight of quadrotors (IMPC + consensus).",
    )
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    fmu = sub.add_parser("fmu", help="build, validate and describe the plant FMU; export a "
                                       "UAV's controller as an FMU")
    fmu_sub = fmu.add_subparsers(dest="fmu_command", required=True, parser_class=_Parser)
    build = fmu_sub.add_parser(
        "build", help="compile the FMU (cached by source hash); prints its path last"
    )
    build.add_argument("--force", action="store_true",
                       help="rebuild even if a build of these sources is cached")
    build.add_argument("--fmi", type=int, choices=(2, 3), default=2,
                       help="the FMI version to build: 2 (FMI 2.0) or 3 (FMI 3.0), "
                            "Co-Simulation both (default: %(default)s)")
    validate = fmu_sub.add_parser(
        "validate", help="validate an FMU, FMI 2.0 or 3.0, with FMPy (non-zero on problems; "
                         "the plant's own checks too)"
    )
    info = fmu_sub.add_parser("info", help="list the FMU's variables, units and defaults")
    for command in (validate, info):
        command.add_argument("path", nargs="?", type=Path,
                             help="FMU file, either version (default: the built one)")
        command.add_argument("--fmi", type=int, choices=(2, 3), default=None,
                             help="without PATH: the built FMU of this FMI version (default: 2)")
    export = fmu_sub.add_parser(
        "export-controller",
        help="write one UAV's formation controller (TS with eq. 8, and RS) as a co-simulation "
             "FMU, its constants computed here and generated as C",
    )
    export.add_argument("--case", default="2", choices=available_cases(),
                        help="the scenario whose controller it is (default: %(default)s)")
    export.add_argument("--uav", type=positive_int, default=1, metavar="I",
                        help="the UAV, 1-based, within the formation (default: %(default)s)")
    export.add_argument("--controller", choices=CONTROLLER_KINDS, default="impc",
                        help="the formation controller: impc or rmpc (smc is not an MPC and "
                             "does not export; default: %(default)s)")
    export.add_argument("--tuning", choices=("default", "paper"), default="default",
                        help="controller tuning (default: %(default)s)")
    export.add_argument("--uavs", type=uav_count, default=None, metavar="N",
                        help="formation size, 1..255 (default: as many as the scenario lists "
                             "start points)")
    export.add_argument("--fmi", type=int, choices=(2, 3), default=2,
                        help="FMI 2.0 or 3.0 Co-Simulation (default: %(default)s)")
    export.add_argument("--out", type=Path, required=True, metavar="PATH",
                        help="the .fmu file to write (required)")

    system = fmu_sub.add_parser(
        "export-system",
        help="write a case's formation as an SSP system: N plant FMUs, N controller FMUs and "
             "the scenario's FMU, wired by the formation graph (FMI 2.0: what libcosim runs)",
    )
    system.add_argument("--case", default="2", choices=available_cases(),
                        help="the scenario (default: %(default)s)")
    system.add_argument("--uavs", type=uav_count, default=None, metavar="N",
                        help="formation size, 1..255 (default: as many as the scenario lists "
                             "start points)")
    system.add_argument("--controller", choices=CONTROLLER_KINDS, default="impc",
                        help="impc or rmpc (default: %(default)s)")
    system.add_argument("--tuning", choices=("default", "paper"), default="default",
                        help="controller tuning (default: %(default)s)")
    system.add_argument("--duration", type=float, default=None, metavar="S",
                        help="the system's stop time, at most the scenario's (default: the "
                             "scenario's)")
    system.add_argument("--substeps", type=positive_int, default=10, metavar="K",
                        help="the system's communication step is T_R / K, 1..1000: a Jacobi "
                             "master such as libcosim feeds each command one step late, and a "
                             "finer step makes that delay smaller (default: %(default)s)")
    system.add_argument("--out", type=Path, required=True, metavar="PATH",
                        help="the .ssp file to write (required)")
    run_system = fmu_sub.add_parser(
        "run-system",
        help="fly an SSP system of export-system with our master (FMPy) and log it to MCAP "
             "like a run; prints its summary",
    )
    run_system.add_argument("system", type=Path, metavar="SYSTEM.ssp",
                            help="the archive of sil fmu export-system")
    run_system.add_argument("--log", type=Path, required=True, metavar="OUT.mcap",
                            help="the flight log to write (required)")
    run_system.add_argument("--order", choices=("gauss-seidel", "jacobi"),
                            default="gauss-seidel",
                            help="gauss-seidel: the controllers, then the plants, on the "
                                 "values of the step (the library's loop); jacobi: every FMU "
                                 "on the values at the step's start, as libcosim (default: "
                                 "%(default)s)")
    run_system.add_argument("--engine", choices=("fmpy", "libcosim"), default="fmpy",
                            help="fmpy: our master over FMPy; libcosim: OSP libcosim loads and "
                                 "runs the archive (Jacobi only) (default: %(default)s)")
    run_system.add_argument("--substeps", type=positive_int, default=None, metavar="K",
                            help="step by T_R / K, 1..1000 (default: the archive's step; "
                                 "gauss-seidel flies the same bits at any K)")
    run_system.add_argument("--duration", type=float, default=None, metavar="S",
                            help="fly the first S seconds (default: to the archive's stop "
                                 "time)")
    run_system.add_argument("--force", action="store_true", help="overwrite an existing log")
    run_system.add_argument("--json", action="store_true",
                            help="print the summary as one JSON object")

    analyze = sub.add_parser(
        "analyze", help="Table 1 and Figure 10: condition numbers and closed-loop poles"
    )
    analyze.add_argument("--tuning", choices=("default", "paper"), default="default",
                         help="which tuning to analyse (default: %(default)s)")
    analyze.add_argument("--json", action="store_true",
                         help="print one JSON object instead of the tables")
    analyze.add_argument("--plot", type=Path, default=None,
                         metavar="PNG",
                         help="also draw Figure 10 (the poles) into this PNG file (default: none)")

    from sil.cli.run import add_gcs_arguments, add_run_arguments

    run = sub.add_parser(
        "run",
        help="fly a formation: world, a controller process per UAV and the recorder over Zenoh",
    )
    add_run_arguments(run)
    run.add_argument("--inprocess", action="store_true",
                     help="fly every UAV in this one process (the lockstep reference; "
                          "default: one process per UAV over Zenoh)")
    run.add_argument("--log", type=Path, default=None, metavar="PATH",
                     help="MCAP log to write (default: logs/<run id>.mcap)")
    run.add_argument("--force", action="store_true",
                     help="overwrite the log if it exists (default: refuse)")
    run.add_argument("--run-id", type=run_id, default=None, metavar="ID",
                     help="run id: 1-64 letters, digits, '_' or '-' (default: scenario, "
                          "controller, time)")
    run.add_argument("--listen", default=None, metavar="ENDPOINT",
                     help="the world's Zenoh endpoint, tcp/HOST:PORT (default: a free "
                          "tcp/127.0.0.1 port)")
    run.add_argument("--json", action="store_true",
                     help="print the summary as one JSON object instead of tables")
    run.add_argument("--vehicle-links", nargs="?", const="tcp:127.0.0.1:5760", default=None,
                     metavar="tcp:HOST:PORT",
                     help="no controllers: every UAV is a MAVLink vehicle on PORT + 10 (i - 1) "
                          "for sil fly or any companion (default tcp:127.0.0.1:5760); on the "
                          "wall clock until --duration or Ctrl-C")
    add_gcs_arguments(run)
    run.set_defaults(argv=None)

    world = sub.add_parser("world", help="serve a run: the vehicles, the clock, the Zenoh hub")
    add_run_arguments(world)
    world.set_defaults(argv=None)
    world.add_argument("--listen", default="tcp/127.0.0.1:7447", metavar="ENDPOINT",
                       help="Zenoh endpoint to listen on (default: %(default)s; "
                            "tcp/0.0.0.0:PORT to accept other machines)")
    world.add_argument("--run-id", type=run_id, default=None, metavar="ID",
                       help="run id: 1-64 letters, digits, '_' or '-' (default: generated)")
    world.add_argument("--startup-timeout", type=bounded("--startup-timeout"),
                       default=WORLD_STARTUP_TIMEOUT_S, metavar="S",
                       help="wall seconds to wait for every controller and the recorder, at "
                            "most 3600 (default: %(default)g)")
    world.add_argument("--no-recorder", action="store_true",
                       help="start without waiting for a recorder (default: wait for one)")
    world.add_argument("--mavlink", nargs="?", const="tcp:127.0.0.1:5760", default=None,
                       metavar="tcp:HOST:PORT",
                       help="make every UAV a MAVLink vehicle (ArduCopter-like) listening on "
                            "PORT + 10 (i - 1) (default tcp:127.0.0.1:5760, as SITL); paced to "
                            "the wall clock, runs until --duration or Ctrl-C")
    from bridge.signing import add_signing_key_option

    add_signing_key_option(world)  # with --mavlink: every vehicle link's
    world.add_argument("--autopilot-physics", choices=("ardupilot",), default=None,
                       help="no controllers, no hub: every UAV's plant FMU is the physics of an "
                            "ArduCopter SITL (sil sitl --model json), UAV i on UDP 9002 + 10 I; "
                            "logs to --log, until --duration physics seconds or Ctrl-C "
                            "(default: none)")
    world.add_argument("--frame", choices=("x", "+"), default="x",
                       help="with --autopilot-physics: the airframe's motor layout, ArduPilot's "
                            "QUAD X or + (default: %(default)s)")
    world.add_argument("--first-instance", type=int, default=0, metavar="I",
                       help="with --autopilot-physics: the SITL --instance of UAV 1, the others "
                            "follow (default: %(default)s)")
    world.add_argument("--log", type=Path, default=None, metavar="PATH",
                       help="with --autopilot-physics: the MCAP log to write (default: "
                            "logs/<run id>.mcap)")
    world.add_argument("--force", action="store_true",
                       help="with --log: overwrite it if it exists (default: refuse)")
    world.add_argument("--grants-dir", type=Path, default=None, metavar="DIR",
                       help="write every process's grant into this private directory and "
                            "open no claim: how sil run starts its world (default: claims "
                            "open to the network)")
    world.add_argument("--wait-for", action="append", default=[], choices=("gcs",),
                       help="also wait for this process before the first tick (repeatable; "
                            "default: none)")

    ctl = sub.add_parser("controller", help="fly one UAV of a run from this process")
    ctl.add_argument("--uav", type=uav_count, required=True, metavar="I",
                     help="the UAV to fly, 1..255 (required)")
    _add_client_arguments(ctl, run_required=False)

    rec = sub.add_parser("record", help="record a run to an MCAP log")
    _add_client_arguments(rec, run_required=True)
    rec.add_argument("--log", type=Path, required=True, metavar="PATH",
                     help="MCAP file to write (required)")
    rec.add_argument("--force", action="store_true",
                     help="overwrite the log if it exists (default: refuse)")
    rec.add_argument("--command-line", default=None, metavar="TEXT",
                     help="command line to store in the log (default: this one)")
    rec.add_argument("--quiet", action="store_true",
                     help="print nothing on success (default: say what was written)")

    gcs = sub.add_parser("gcs", help="stream a run to ground stations as MAVLink telemetry")
    _add_client_arguments(gcs, run_required=True)
    add_gcs_arguments(gcs, required=True)

    from sil.cli.logs import add_log_commands

    add_log_commands(sub)

    from sil.cli.fly import add_fly_commands

    add_fly_commands(sub)

    sitl = sub.add_parser(
        "sitl", help="start ArduCopter SITL instances, one per UAV, until Ctrl-C or --duration"
    )
    sitl.add_argument("--uavs", type=uav_count, default=3, metavar="N",
                      help="instances, 1..255 (default: %(default)s)")
    sitl.add_argument("--binary", type=Path, default=None, metavar="PATH",
                      help="the arducopter SITL binary (default: $SIL_ARDUCOPTER)")
    sitl.add_argument("--model", default="+", metavar="MODEL",
                      help="SITL's --model, matched as ArduPilot does (case-insensitive, by "
                           "prefix): +, quad or copter: its + quadrotor (copter.parm); x or X: "
                           "its X quadrotor (copter.parm, copter-X.parm); or json: the plant "
                           "FMU of sil world --autopilot-physics ardupilot with the paper's "
                           "airframe (--frame) (default: %(default)s)")
    sitl.add_argument("--defaults", type=_parameter_files, default=None, metavar="FILE[,FILE]",
                      help="ArduPilot parameter files, as its --defaults (the last file wins), "
                           "instead of the model's (default: ArduPilot's SITL files for the "
                           "model, beside the binary)")
    sitl.add_argument("--allow-frame-mismatch", action="store_true",
                      help="start even when the parameter files' FRAME_CLASS / FRAME_TYPE do "
                           "not match the model's airframe (a mixer that cannot fly it well): "
                           "for testing the health check of sil fly (default: refuse)")
    sitl.add_argument("--frame", choices=("x", "+"), default="x",
                      help="with --model json: the airframe's motor layout, ArduPilot's QUAD X "
                           "or + (default: %(default)s)")
    sitl.add_argument("--rate", type=positive_int, default=None, metavar="HZ",
                      help="physics frames per second, SITL's --rate (default: 400 with "
                           "--model json, SITL's own otherwise)")
    sitl.add_argument("--speedup", type=positive_float, default=1.0, metavar="S",
                      help="simulation speed-up of every instance (default: %(default)g)")
    sitl.add_argument("--case", default="1", choices=available_cases(),
                      help="the scenario whose start points the homes are (default: %(default)s)")
    sitl.add_argument("--spread", choices=("start", "same"), default="start",
                      help="every home at its UAV's start point, or all at the reference "
                           "(default: %(default)s)")
    sitl.add_argument("--home", default=",".join(str(v) for v in DEFAULT_REFERENCE),
                      metavar="LAT,LON,ALT,YAW",
                      help="the reference location: the scenario's origin (default: "
                           "%(default)s, ArduPilot's CMAC at sea level facing east)")
    sitl.add_argument("--first-instance", type=int, default=0, metavar="I",
                      help="--instance of UAV 1; the others follow (default: %(default)s)")
    sitl.add_argument("--duration", type=bounded("sitl --duration"), default=None, metavar="S",
                      help="wall seconds to run, at most 86400 (default: until Ctrl-C)")

    tmap = sub.add_parser(
        "tuning-map", help="IMPC and RMPC over a grid of TS tunings: RMS error and peak speed"
    )
    tmap.add_argument("--case", default="1", choices=available_cases(),
                      help="the scenario flown in each cell (default: %(default)s)")
    tmap.add_argument("--weights", type=positive_float, nargs="+", default=list(INPUT_WEIGHTS),
                      metavar="R", help="R_bar_T values (default: "
                      f"{' '.join(f'{w:g}' for w in INPUT_WEIGHTS)})")
    tmap.add_argument("--horizons", type=uav_count, nargs="+", default=list(HORIZONS),
                      metavar="NP", help="Np_T values (default: "
                      f"{' '.join(str(h) for h in HORIZONS)})")
    tmap.add_argument("--duration", type=bounded("--duration"), default=None, metavar="S",
                      help="simulated seconds per cell, at most 86400 (default: the "
                           "scenario's)")
    tmap.add_argument("--constraint-horizon", type=uav_count, default=None, metavar="N",
                      help="TS steps over which the velocity bound is imposed (default: the "
                           "default tuning's 10, at most Np_T)")
    tmap.add_argument("--inner-loop", choices=("lag", "none"), default="lag",
                      help="the TS prediction model: with the attitude loop's lag, or the "
                           "paper's instantaneous force (default: %(default)s)")
    tmap.add_argument("--speed-margin", type=float, default=0.0, metavar="M_S",
                      help="the TS bounds its velocity this far below the scenario's bound "
                           "[m/s] (constraint tightening; default: %(default)g)")
    tmap.add_argument("--plot", type=Path, default=None, metavar="PNG",
                      help="also draw the map into this PNG file (default: none)")
    tmap.add_argument("--json", action="store_true",
                      help="print the cells as JSON instead of the table")

    add_study_parser(sub)

    bench = sub.add_parser("bench", help="benchmarks that print figures and check targets")
    bench.add_argument("what", choices=("fmu", "controller", "run", "study"),
                       help="what to measure: the plant FMU, the TS and RS ticks, the main "
                            "job, or a robustness study's flights and engine (required)")
    bench.add_argument("options", nargs=argparse.REMAINDER,
                       help="the benchmark's own options, e.g. --duration S for run "
                            "(sil bench WHAT --help lists them; default: none)")
    return parser


def chosen_parser(parser: argparse.ArgumentParser,
                   args: argparse.Namespace) -> argparse.ArgumentParser:
    """The (sub-)parser of the command ``args`` selected, e.g. ``sil fmu build``'s."""
    while True:
        actions = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
        if not actions:
            return parser
        chosen = getattr(args, actions[0].dest, None)
        if chosen is None or chosen not in actions[0].choices:
            return parser
        parser = actions[0].choices[chosen]


def command_name(args: argparse.Namespace) -> str:
    """``sil run``, ``sil fmu build`` ...: how the messages of a command start."""
    parts = [args.command, getattr(args, "fmu_command", None)]
    return " ".join(["sil", *(p for p in parts if p)])
