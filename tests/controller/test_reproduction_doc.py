"""docs/reproduction.md: its commands exist as written, and its figures are what they print.

Every command of the page's code blocks must parse with ``sil``'s own parser.  The figures are
spot-checked against the same computations run here: Table 1 and Figure 10 (``sil analyze``),
the Case 1 and Case 2 flights of the default tuning (``sil run --inprocess``: RMS tracking, the
plant's peak speed) and a cell of the constraint-options table (``sil tuning-map``).
"""

from __future__ import annotations

import re
import shlex
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from controller.analysis import analyze
from controller.tunings import get_tuning
from sil.cli.parser import build_parser

DOC = Path(__file__).resolve().parents[2] / "docs" / "reproduction.md"
TEXT = DOC.read_text()


def doc_commands() -> list[str]:
    blocks = re.findall(r"```\n(.*?)```", TEXT, re.S)
    commands = []
    for block in blocks:
        for line in block.splitlines():
            line = line.split("#")[0].strip()
            if line.startswith("sil "):
                commands.append(line)
    return commands


def test_every_command_of_the_page_parses() -> None:
    commands = doc_commands()
    assert len(commands) >= 10
    parser = build_parser()
    for command in commands:
        _, unknown = parser.parse_known_args(shlex.split(command)[1:])
        assert not unknown, (command, unknown)


def row(label: str) -> str:
    match = re.search(rf"^\| {re.escape(label)} \|.*$", TEXT, re.M)
    assert match, label
    return match.group(0)


def test_table_1_and_figure_10_are_what_sil_analyze_computes() -> None:
    paper, default = analyze(get_tuning("paper")), analyze(get_tuning("default"))
    rmpc = row("RMPC")
    assert f"{paper['rs']['rmpc']['condition_number']:.2f}" in rmpc
    assert f"{paper['rs']['impc']['condition_number']:.2f}" in row("IMPC")
    for name, report in (("paper", paper), ("default", default)):
        for loop in ("ts", "rs"):
            line = row(f"{name} | {loop.upper()}")
            e = report[loop]
            assert f"{e['rmpc']['spectral_radius']:.3f}" in line, line
            assert f"{e['impc']['spectral_radius']:.3f}" in line, line
            assert f"{e['impc']['dlqr_sigma_spectral_radius']:.3f}" in line, line


def test_the_flights_are_what_the_page_says(flights: Callable[..., Any]) -> None:
    for case, controller in (("case1", "impc"), ("case1", "rmpc"), ("case2", "impc"),
                             ("case2", "rmpc")):
        result = flights(case, controller)
        rms = np.sqrt(np.mean(result.tracking_error() ** 2, axis=0))
        line = row(f"{case[-1]} | {controller.upper()}")
        assert " / ".join(f"{r:.3f}" for r in rms) in line, (line, rms)
    for controller, peak in (("impc", "1.424"), ("rmpc", "1.429")):
        result = flights("case1", controller)
        assert f"{result.state_peaks[..., :3].max():.3f}" == peak


@pytest.mark.parametrize("kind", ["impc", "rmpc"])
def test_the_default_row_of_the_options_table(kind: str) -> None:
    from sil.study.tuning_map import fly_cell

    cell = fly_cell("1", kind, 30.0, 20)
    line = row("**attitude lag 0.08 s (default)** | **10 steps** | 1.5")
    expected = (f"{cell['rms_m']:.3f} / {cell['peak_speed_m_s']:.2f} / "
                f"{cell['softened_ticks']}")
    assert expected in line, (expected, line)
