"""Which function runs each ``sil`` sub-command, and the one-line report of a user's error."""

from __future__ import annotations

import sys
from collections.abc import Sequence

from sil.cli.common import EXIT_USAGE, UsageError
from sil.cli.parser import build_parser, chosen_parser, command_name

__all__ = ["run_command"]


def run_command(argv: Sequence[str]) -> int:
    """Parse ``argv`` and run its sub-command; returns the exit status.

    Every failure a user can cause (bad option, bad value, unreadable file, busy port ...) ends
    with one line on stderr and exit status 2; nothing prints a traceback.
    """
    parser = build_parser()
    args, unknown = parser.parse_known_args(argv)
    if unknown:  # reported by the sub-command's own parser, under its own name
        chosen_parser(parser, args).error(f"unrecognized arguments: {' '.join(unknown)}")
    from fmu.build import FmuBuildError
    from fmu.plant import PlantError
    from sil.cli.fly import cmd_fly, cmd_pilot, cmd_sitl
    from sil.cli.logs import cmd_compare, cmd_info, cmd_plot, cmd_replay
    from sil.cli.run import cmd_controller, cmd_gcs, cmd_record, cmd_run, cmd_world
    from sil.cli.study import cmd_study
    from sil.cli.tools import cmd_analyze, cmd_bench, cmd_fmu, cmd_tuning_map
    from sil.experiment.scenario import ScenarioError
    from sil.processes.run_input import RunInputError

    handlers = {
        "fmu": cmd_fmu, "analyze": cmd_analyze, "run": cmd_run, "bench": cmd_bench,
        "world": cmd_world, "controller": cmd_controller, "record": cmd_record,
        "gcs": cmd_gcs, "replay": cmd_replay, "info": cmd_info, "plot": cmd_plot,
        "compare": cmd_compare, "fly": cmd_fly, "pilot": cmd_pilot,
        "tuning-map": cmd_tuning_map, "sitl": cmd_sitl, "study": cmd_study,
    }
    try:
        return handlers[args.command](args)
    except (UsageError, RunInputError, ScenarioError, FmuBuildError, PlantError) as exc:
        print(f"{command_name(args)}: error: {exc}", file=sys.stderr)
        return EXIT_USAGE
