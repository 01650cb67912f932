"""The ``sil`` command line.

Every failure a user can cause (bad option, bad scenario, unwritable path, ...) ends with one
line on stderr and exit status 2; nothing prints a traceback.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import NoReturn

__all__ = ["main"]

EXIT_USAGE = 2


class CliError(Exception):
    """A user error: printed as one line, exit status 2."""


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors."""

    def error(self, message: str) -> NoReturn:
        self.exit(EXIT_USAGE, f"{self.prog}: error: {message}\n")


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {value}")
    return value


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not value > 0.0 or value == float("inf"):
        raise argparse.ArgumentTypeError(f"must be a positive finite number, got {text}")
    return value


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``sil`` and its sub-commands."""
    parser = _Parser(
        prog="sil",
        description="Software-in-the-loop formation flight of quadrotors (IMPC + consensus).",
    )
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    fmu = sub.add_parser("fmu", help="build, validate and describe the plant FMU")
    fmu_sub = fmu.add_subparsers(dest="fmu_command", required=True, parser_class=_Parser)
    build = fmu_sub.add_parser(
        "build", help="compile the FMU (cached by source hash); prints its path last"
    )
    build.add_argument("--force", action="store_true", help="rebuild even if cached")
    validate = fmu_sub.add_parser(
        "validate", help="validate an FMU with FMPy (non-zero on problems)"
    )
    validate.add_argument("path", nargs="?", type=Path, help="FMU file (default: the built one)")
    info = fmu_sub.add_parser("info", help="list the FMU's variables, units and defaults")
    info.add_argument("path", nargs="?", type=Path, help="FMU file (default: the built one)")

    analyze = sub.add_parser(
        "analyze", help="Table 1 and Figure 10: condition numbers and closed-loop poles"
    )
    analyze.add_argument("--tuning", choices=("default", "paper"), default="default",
                         help="which tuning to analyse (default: %(default)s)")
    analyze.add_argument("--json", action="store_true", help="print one JSON object instead")
    analyze.add_argument("--plot", type=Path, default=None,
                         help="PNG of the poles (default: logs/poles-<tuning>.png)")

    from sil.cli.run import add_gcs_arguments, add_run_arguments

    run = sub.add_parser(
        "run",
        help="fly a formation: world, a controller process per UAV and the recorder over Zenoh",
    )
    add_run_arguments(run, _positive_int, _positive_float)
    run.add_argument("--inprocess", action="store_true",
                     help="fly every UAV in this one process (the lockstep reference)")
    run.add_argument("--log", type=Path, default=None,
                     help="MCAP log to write (default: logs/<run id>.mcap)")
    run.add_argument("--run-id", default=None, help="run id (default: scenario, controller, time)")
    run.add_argument("--listen", default=None,
                     help="the world's Zenoh endpoint (default: a free tcp/127.0.0.1 port)")
    run.add_argument("--json", action="store_true", help="print the summary as JSON")
    run.add_argument("--vehicle-links", nargs="?", const="tcp:127.0.0.1:5760", default=None,
                     metavar="tcp:HOST:PORT",
                     help="no controllers: every UAV is a MAVLink vehicle on PORT + 10 (i - 1) "
                          "for sil fly or any companion (default tcp:127.0.0.1:5760); on the "
                          "wall clock until --duration or Ctrl-C")
    add_gcs_arguments(run, _positive_float)
    run.set_defaults(argv=None)

    world = sub.add_parser("world", help="serve a run: the vehicles, the clock, the Zenoh hub")
    add_run_arguments(world, _positive_int, _positive_float)
    world.add_argument("--listen", default="tcp/127.0.0.1:7447",
                       help="Zenoh endpoint to listen on (default: %(default)s; "
                            "tcp/0.0.0.0:PORT to accept other machines)")
    world.add_argument("--run-id", default=None, help="run id (default: generated)")
    world.add_argument("--startup-timeout", type=_positive_float, default=120.0,
                       help="seconds to wait for every controller (and the recorder)")
    world.add_argument("--no-recorder", action="store_true",
                       help="start without waiting for a recorder")
    world.add_argument("--mavlink", nargs="?", const="tcp:127.0.0.1:5760", default=None,
                       metavar="tcp:HOST:PORT",
                       help="make every UAV a MAVLink vehicle (ArduCopter-like) listening on "
                            "PORT + 10 (i - 1) (default tcp:127.0.0.1:5760, as SITL); paced to "
                            "the wall clock, runs until --duration or Ctrl-C")
    world.add_argument("--wait-for", action="append", default=[], metavar="ROLE",
                       help="also wait for this liveliness role before the first tick (gcs)")

    ctl = sub.add_parser("controller", help="fly one UAV of a run from this process")
    ctl.add_argument("--uav", type=_positive_int, required=True, help="the UAV (1-based)")
    ctl.add_argument("--connect", required=True, help="the world's endpoint, tcp/HOST:PORT")
    ctl.add_argument("--run", default=None, help="run id (default: the only run reachable)")
    ctl.add_argument("--zenoh-config", type=Path, default=None, help="Zenoh JSON5 config")

    rec = sub.add_parser("record", help="record a run to an MCAP log")
    rec.add_argument("--connect", required=True, help="the world's endpoint, tcp/HOST:PORT")
    rec.add_argument("--run", required=True, help="run id")
    rec.add_argument("--log", type=Path, required=True, help="MCAP file to write")
    rec.add_argument("--command-line", default=None, help="command line to store in the log")
    rec.add_argument("--zenoh-config", type=Path, default=None, help="Zenoh JSON5 config")

    gcs = sub.add_parser("gcs", help="stream a run to ground stations as MAVLink telemetry")
    gcs.add_argument("--connect", required=True, help="the world's endpoint, tcp/HOST:PORT")
    gcs.add_argument("--run", required=True, help="run id")
    add_gcs_arguments(gcs, _positive_float, required=True)
    gcs.add_argument("--zenoh-config", type=Path, default=None, help="Zenoh JSON5 config")

    from sil.cli.logs import add_log_commands

    add_log_commands(sub, _positive_float)

    from sil.cli.fly import add_fly_commands

    add_fly_commands(sub, _positive_float)

    bench = sub.add_parser("bench", help="benchmarks that print figures and check targets")
    bench.add_argument("what", choices=("fmu", "controller", "run"), help="what to measure")
    return parser


def _cmd_fmu(args: argparse.Namespace) -> int:
    from fmu.build import build_fmu, ensure_fmu

    if args.fmu_command == "build":
        path = build_fmu(force=args.force)
        print(path)
        return 0
    path = args.path if args.path is not None else ensure_fmu()
    if not Path(path).is_file():
        raise CliError(f"no such FMU file: {path}")
    if args.fmu_command == "validate":
        from fmu.validation import validate_fmu

        problems = validate_fmu(path)
        for problem in problems:
            print(problem)
        print(f"{path}: {'valid' if not problems else f'{len(problems)} problem(s)'}")
        return 0 if not problems else 1
    from rich.console import Console
    from rich.table import Table

    from fmu.info import describe_fmu

    table = Table(title=str(path))
    for column in ("name", "causality", "variability", "unit", "start", "description"):
        table.add_column(column)
    for row in describe_fmu(path):
        table.add_row(*(str(row.get(c, "") if row.get(c) is not None else "") for c in (
            "name", "causality", "variability", "unit", "start", "description")))
    Console().print(table)
    return 0


def _cmd_analyze(args: argparse.Namespace) -> int:
    from controller.analysis import analyze
    from controller.tunings import get_tuning
    from sil.logs.plots import plot_poles

    report = analyze(get_tuning(args.tuning))
    plot = args.plot if args.plot is not None else Path("logs") / f"poles-{args.tuning}.png"
    try:
        plot_poles(report, plot)
    except OSError as exc:
        raise CliError(f"cannot write {plot}: {exc.strerror or exc}") from None
    if args.json:
        print(json.dumps(report, default=_json_default))
        return 0
    from sil.logs.report import print_analysis

    print_analysis(report)
    print(f"poles plot: {plot}")
    return 0


def _json_default(value: object) -> object:
    if isinstance(value, complex):
        return [value.real, value.imag]
    if hasattr(value, "tolist"):
        return value.tolist()  # type: ignore[union-attr]
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")


def _cmd_bench(args: argparse.Namespace) -> int:
    if args.what == "fmu":
        from sil.bench import bench_fmu

        return bench_fmu.main([])
    if args.what == "run":
        from sil.bench import bench_run

        return bench_run.main([])
    from sil.bench import bench_controller

    return bench_controller.main([])


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``sil``; returns the exit status."""
    args = build_parser().parse_args(argv)
    from controller.scenario import ScenarioError
    from fmu.build import FmuBuildError
    from fmu.plant import PlantError
    from sil.cli.fly import cmd_fly, cmd_pilot
    from sil.cli.logs import cmd_compare, cmd_info, cmd_plot, cmd_replay
    from sil.cli.run import (
        UsageError,
        cmd_controller,
        cmd_gcs,
        cmd_record,
        cmd_run,
        cmd_world,
    )

    handlers = {
        "fmu": _cmd_fmu, "analyze": _cmd_analyze, "run": cmd_run, "bench": _cmd_bench,
        "world": cmd_world, "controller": cmd_controller, "record": cmd_record,
        "gcs": cmd_gcs, "replay": cmd_replay, "info": cmd_info, "plot": cmd_plot,
        "compare": cmd_compare, "fly": cmd_fly, "pilot": cmd_pilot,
    }
    try:
        return handlers[args.command](args)
    except (CliError, UsageError, ScenarioError, FmuBuildError, PlantError) as exc:
        print(f"sil {args.command}: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print(f"sil {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
