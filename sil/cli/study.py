"""The ``sil study`` command: ``robustness`` (:mod:`sil.study.engine`), ``refly``
(:func:`sil.study.sample_flight.refly`) and ``report`` (:mod:`sil.study.report`)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from sil.cli.common import UsageError, check_log_path, ensure_plant

__all__ = ["EXIT_INTERRUPTED", "cmd_study"]

#: Exit status of a study stopped by Ctrl-C (what is stored stays; the same command resumes).
EXIT_INTERRUPTED = 130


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
