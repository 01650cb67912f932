"""The ``sil study`` command: ``robustness`` (:mod:`sil.study.engine`), ``refly``
(:func:`sil.study.sample_flight.refly`) and ``report`` (:mod:`sil.study.report`)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from sil.cli.common import UsageError, check_log_path, ensure_plant

__all__ = ["EXIT_ERROR_ROWS", "EXIT_INTERRUPTED", "cmd_study"]

#: Exit status of a study stopped by Ctrl-C (what is stored stays; the same command resumes).
EXIT_INTERRUPTED = 130
#: Exit status of a study whose table holds ``error:`` rows (flights that raised): the table is
#: whole, but those rows are not results.
EXIT_ERROR_ROWS = 1


def cmd_study(args: argparse.Namespace) -> int:
    """``sil study robustness|refly|report``; a bad input is a :class:`UsageError`."""
    from sil.study.robustness_spec import StudyError

    handlers = {"robustness": _robustness, "refly": _refly, "report": _report}
    try:
        return handlers[args.study_command](args)
    except StudyError as exc:
        raise UsageError(str(exc)) from None


def _robustness(args: argparse.Namespace) -> int:
    from sil.cli.uncertainty_args import uncertainty_mapping
    from sil.study.engine import run_study
    from sil.study.robustness_spec import controllers_of, study_from_options
    from sil.study.store import read_rows

    if args.workers is not None and args.scheduler is not None:
        raise UsageError("--workers sizes the local cluster: with --scheduler the cluster's "
                         "own workers fly")
    base = dict(uncertainty_mapping(args) or {})
    seed = base.pop("seed", None)
    study = study_from_options(
        case=args.case, controllers=controllers_of(args.controllers), samples=args.samples,
        seed=0 if seed is None else seed, n_uavs=args.uavs, duration_s=args.duration,
        tuning=args.tuning, uncertainty=base, vary=args.vary)
    ensure_plant("sil study robustness")
    run = run_study(study, args.out, scheduler=args.scheduler, workers=args.workers,
                    row_format=args.format)
    where = f"{run.stored}/{run.total} rows in {args.out}"
    if run.interrupted:
        print(f"sil study robustness: interrupted, {where} kept; the same command resumes "
              "it", file=sys.stderr)
        return EXIT_INTERRUPTED
    print(f"sil study robustness: {where} ({run.flown} flown now, {run.errors} errors, "
          f"{run.crashes} with a crash); sil study report {args.out} shows them",
          file=sys.stderr)
    errors = [row for row in read_rows(Path(args.out))
              if row["stop_reason"].startswith("error:")]
    if errors:  # rows stored by this run or an earlier one: the table is not all results
        first = errors[0]
        print(f"sil study robustness: error: {len(errors)} of {run.stored} rows are flights "
              f"that raised, not results (first: sample {first['sample']} "
              f"{first['controller']}, {first['stop_reason'][len('error: '):][:120]})",
              file=sys.stderr)
        return EXIT_ERROR_ROWS
    return 0


def _refly(args: argparse.Namespace) -> int:
    from sil.study.robustness_spec import load_study
    from sil.study.sample_flight import refly

    load_study(args.dir)  # a directory that is not a study's fails before anything is made
    log = args.log or Path(args.dir) / "logs" / f"sample-{args.sample}-{args.controller}.mcap"
    check_log_path(log, args.force)
    ensure_plant("sil study refly")
    return refly(args.dir, args.sample, args.controller, log,
                 ["sil", *sys.argv[1:]] if sys.argv[1:2] == ["study"] else ())


def _report(args: argparse.Namespace) -> int:
    from sil.study.report import main_report

    return main_report(args)
