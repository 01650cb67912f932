"""``docs/robustness.md`` says what its study's table says (issue 25).

The study of record's table is in the repository (``docs/studies/case2``): the page's report
block is ``sil study report docs/studies/case2`` of that table, character for character; the
command on the page is the study's configuration (``study.json``); every figure of the page's
verdicts is printed in that report; and flights of the table flown again give their rows bit
for bit (slow: a few 60 s flights of 3 UAVs).
"""

from __future__ import annotations

import argparse
import re
import shlex
from pathlib import Path

import pytest

from sil.cli.study_parser import add_study_parser
from sil.cli.uncertainty_args import uncertainty_mapping
from sil.study.report import format_report, study_report
from sil.study.robustness_spec import controllers_of, load_study, study_from_options
from sil.study.sample_flight import fly_sample
from sil.study.store import read_rows

ROOT = Path(__file__).resolve().parents[3]
DOC = ROOT / "docs" / "robustness.md"
STUDY = "docs/studies/case2"


def _blocks(language: str) -> list[str]:
    return re.findall(rf"```{language}\n(.*?)```", DOC.read_text(), re.S)


def _report_text() -> str:
    directory = ROOT / STUDY
    study, _ = load_study(directory)
    return format_report(study_report(read_rows(directory), study.to_mapping(),
                                      directory=STUDY))


def test_the_page_s_report_is_the_report_of_its_table() -> None:
    shown = next(b for b in _blocks("text") if b.startswith("$ .venv/bin/sil study report"))
    command, _, printed = shown.partition("\n")
    assert command == f"$ .venv/bin/sil study report {STUDY}"
    assert printed == _report_text()


def test_the_page_s_command_is_the_study_s_configuration() -> None:
    command = next(line for b in _blocks("sh") for line in b.splitlines()
                   if "study robustness" in line and STUDY in line)
    parser = argparse.ArgumentParser()
    add_study_parser(parser.add_subparsers(dest="command"))
    args = parser.parse_args(shlex.split(command)[1:])
    base = dict(uncertainty_mapping(args) or {})
    seed = base.pop("seed", 0)
    typed = study_from_options(
        case=args.case, controllers=controllers_of(args.controllers), samples=args.samples,
        seed=seed, n_uavs=args.uavs, duration_s=args.duration, tuning=args.tuning,
        uncertainty=base, vary=args.vary)
    study, _ = load_study(ROOT / STUDY)
    assert typed == study
    assert study.samples >= 300
    assert len(read_rows(ROOT / STUDY)) == study.samples * len(study.controllers)


def test_every_figure_of_the_verdicts_is_in_the_report() -> None:
    text = DOC.read_text()
    verdicts = text[text.index("### What it shows"):]
    verdicts = verdicts[:verdicts.index("\n## ")]
    report = _report_text()
    figures = re.findall(r"(?<![\w.])-?\d+\.\d+(?![\w.])", verdicts)
    assert figures, "the verdicts quote no figure"
    missing = [f for f in figures if f not in report]
    assert not missing, f"figures of the verdicts not printed by the report: {missing}"


@pytest.mark.slow
@pytest.mark.parametrize("sample, controller", [(0, "impc"), (0, "rmpc"), (1, "smc")])
def test_a_flight_of_the_table_flown_again_gives_its_row_bit_for_bit(sample: int,
                                                                     controller: str) -> None:
    study, _ = load_study(ROOT / STUDY)
    row = next(r for r in read_rows(ROOT / STUDY)
               if r["sample"] == sample and r["controller"] == controller)
    again = fly_sample(study, sample, controller)
    for key, value in row.items():
        same = (value == again[key]) or (value != value and again[key] != again[key])
        assert same, f"{key}: {value!r} in the table, {again[key]!r} flown again"
