"""The arguments of ``sil study``: ``robustness`` (fly a study), ``refly`` (one of its samples,
logged) and ``report`` (what its table shows)."""

from __future__ import annotations

import argparse
import re
from pathlib import Path
from typing import Any

from controller.registry import CONTROLLER_KINDS
from controller.tunings import TUNING_NAMES
from sil.cli.common import bounded, positive_int, uav_count
from sil.cli.uncertainty_args import add_uncertainty_arguments
from sil.experiment.scenario_files import available_cases

__all__ = ["add_study_parser", "scheduler_address"]

_SCHEDULER = re.compile(r"tcp://[A-Za-z0-9_.\-\[\]:]+:\d{1,5}", re.ASCII)


def scheduler_address(text: str) -> str:
    """``argparse`` type: a Dask scheduler's address, ``tcp://HOST:PORT``."""
    if not _SCHEDULER.fullmatch(text) or not 0 < int(text.rsplit(":", 1)[1]) < 65536:
        raise argparse.ArgumentTypeError(f"expected tcp://HOST:PORT (a Dask scheduler, e.g. "
                                         f"tcp://10.0.0.5:8786), got {text!r}")
    return text


def _sample_index(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a sample number, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be >= 0, got {value}")
    return value


def add_study_parser(sub: Any) -> argparse.ArgumentParser:
    """Add ``sil study robustness|refly|report`` to the subcommands ``sub``; the parser."""
    study = sub.add_parser(
        "study", help="robustness studies: seeded flights by the hundred on a Dask cluster",
        description="A robustness study: every sample of the uncertainty flown by every "
                    "controller (common random numbers), on a local or a remote Dask cluster, "
                    "one row per flight (docs/robustness.md).")
    kinds = study.add_subparsers(dest="study_command", required=True, metavar="COMMAND")
    robustness = kinds.add_parser(
        "robustness", help="fly a study (or what is missing of it) into --out DIR",
        description="Fly each sample of the uncertainty with each controller and write one row "
                    "per flight into DIR as flights finish; the same command again flies only "
                    "what is missing.")
    robustness.add_argument("--case", default="2", choices=available_cases(),
                            help="the packaged case flown (default: %(default)s)")
    robustness.add_argument("--controllers", default="impc,rmpc", metavar="A,B,...",
                            help=f"the controllers, comma-separated, of "
                                 f"{', '.join(CONTROLLER_KINDS)} (default: %(default)s)")
    robustness.add_argument("--samples", type=positive_int, default=100, metavar="N",
                            help="samples of the uncertainty, each flown by every controller "
                                 "(default: %(default)s)")
    robustness.add_argument("--uavs", type=uav_count, default=3, metavar="N",
                            help="formation size (default: %(default)s)")
    robustness.add_argument("--vary", action="append", default=[], metavar="KEY=LOW:HIGH",
                            help="draw a number of the [uncertainty] table per sample, uniform "
                                 "in LOW..HIGH, e.g. wind.w20_m_s=0:6, link.delay_ticks=0:4 "
                                 "(integers, both ends included); repeatable (default: none)")
    robustness.add_argument("--duration", type=bounded("--duration"), default=None,
                            metavar="S", help="simulated seconds of each flight (default: the "
                                              "case's)")
    robustness.add_argument("--tuning", choices=TUNING_NAMES, default="default",
                            help="controller tuning (default: %(default)s)")
    robustness.add_argument("--scheduler", type=scheduler_address, default=None,
                            metavar="tcp://HOST:8786",
                            help="fly on this Dask cluster (default: a local cluster, one "
                                 "worker process per core)")
    robustness.add_argument("--workers", type=positive_int, default=None, metavar="N",
                            help="worker processes of the local cluster (default: one per "
                                 "core)")
    robustness.add_argument("--format", choices=("csv", "parquet"), default="csv",
                            help="the rows: DIR/rows.csv, or DIR/rows/part-NNNNN.parquet per "
                                 "batch (default: %(default)s)")
    robustness.add_argument("--out", type=Path, required=True, metavar="DIR",
                            help="the study's directory (required): new, empty, or this "
                                 "study's to resume it")
    add_uncertainty_arguments(robustness)  # --seed is the study's: each sample's is drawn
    refly = kinds.add_parser(
        "refly", help="fly one sample of a study again, with a full MCAP log",
        description="Fly one sample of a study again in one process, logged as sil run "
                    "--inprocess logs, and print its summary.")
    refly.add_argument("dir", type=Path, metavar="DIR", help="the study's directory")
    refly.add_argument("sample", type=_sample_index, metavar="SAMPLE", help="the sample")
    refly.add_argument("controller", choices=CONTROLLER_KINDS, metavar="CONTROLLER",
                       help=f"the controller, one of {', '.join(CONTROLLER_KINDS)}")
    refly.add_argument("--log", type=Path, default=None, metavar="PATH",
                       help="the log (default: DIR/logs/sample-SAMPLE-CONTROLLER.mcap)")
    refly.add_argument("--force", action="store_true", help="overwrite an existing log")
    report = kinds.add_parser(
        "report", help="what a study's table shows (fits 80 columns)",
        description="Success rates, violations, errors and the paired differences of the "
                    "controllers, with the worst samples and how to re-fly them.")
    report.add_argument("dir", type=Path, metavar="DIR", help="the study's directory")
    report.add_argument("--plot", type=Path, default=None, metavar="DIR",
                        help="also write the ECDF and box plots into this directory "
                             "(default: none)")
    report.add_argument("--json", action="store_true",
                        help="one JSON object instead of the text")
    return study
