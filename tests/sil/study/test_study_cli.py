"""``sil study``'s bad input: one line, non-zero exit, before anything flies (``cmd_study`` on
a parser built with :func:`add_study_parser`, and ``sil`` itself)."""

from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

import pytest

from sil.cli.common import UsageError
from sil.cli.study import cmd_study
from sil.cli.study_parser import add_study_parser
from sil.study.robustness_spec import save_study, study_from_options

BASE = ["study", "robustness", "--case", "2", "--controllers", "impc,rmpc", "--samples", "4",
        "--seed", "1", "--uavs", "1", "--duration", "1"]


def parse(argv: list[str]) -> argparse.Namespace:
    parser = argparse.ArgumentParser(prog="sil")
    add_study_parser(parser.add_subparsers(dest="command", required=True))
    return parser.parse_args(argv)


def refused(argv: list[str]) -> str:
    with pytest.raises(UsageError) as caught:
        cmd_study(parse(argv))
    text = str(caught.value)
    assert "\n" not in text
    return text


@pytest.mark.parametrize(("options", "named"), [
    (["--vary", "wind.speed=0:3"], "'wind.speed' is not a number of the [uncertainty] table"),
    (["--vary", "link.loss_probability=0:1.5"], "uncertainty.link.loss_probability"),
    (["--vary", "mismatch.mass"], "expected KEY=LOW:HIGH"),
    (["--controllers", "impc,pid"], "unknown controller 'pid'"),
    (["--link-loss", "1.2"], "uncertainty.link.loss_probability"),
    (["--workers", "2", "--scheduler", "tcp://127.0.0.1:8786"], "--workers sizes the local"),
])
def test_bad_options_are_one_line(tmp_path: Path, options: list[str], named: str) -> None:
    assert named in refused([*BASE, *options, "--out", str(tmp_path / "study")])
    assert not (tmp_path / "study").exists()  # refused before the directory is made


def test_another_study_into_the_same_directory_is_refused(tmp_path: Path) -> None:
    other = study_from_options("2", ("impc", "rmpc"), 5, 1, 1, 1.0, "default", {}, [])
    save_study(tmp_path, other, "csv")
    text = refused([*BASE, "--out", str(tmp_path)])
    assert "holds another study (samples 4 here, 5 in the directory)" in text


@pytest.mark.parametrize("content", ["", "{\"format\": \"mine\"}"])
def test_a_directory_that_is_not_a_study_is_refused(tmp_path: Path, content: str) -> None:
    if content:
        (tmp_path / "study.json").write_text(content)
    else:
        (tmp_path / "photo.jpg").write_bytes(b"\xff\xd8")
    assert "not a study" in refused([*BASE, "--out", str(tmp_path)])
    assert "not a study directory" in refused(["study", "refly", str(tmp_path / "x"), "0",
                                               "impc"])


def test_a_bad_vary_is_one_line_on_stderr_and_status_2() -> None:
    done = subprocess.run([sys.executable, "-m", "sil.cli", *BASE, "--vary",
                           "link.delay_ticks=0:2.5", "--out", "/nonexistent/never"],
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 2
    assert done.stderr.strip().splitlines() == [
        "sil study: error: --vary 'link.delay_ticks=0:2.5': LOW and HIGH must be whole "
        "numbers"]


def _stored_study(directory: Path, error_at: tuple[int, str] | None) -> None:
    """BASE's study with every row stored: real flights, one of them an ``error:`` row."""
    from sil.study.sample_flight import error_row, fly_sample
    from sil.study.store import StudyStore

    study = study_from_options("2", ("impc", "rmpc"), 4, 1, 1, 1.0, "default", {}, [])
    store = StudyStore.open(directory, study, "csv")
    try:
        for sample in range(study.samples):
            for controller in study.controllers:
                row = (error_row(study, sample, controller, RuntimeError("no FMU on host b"))
                       if (sample, controller) == error_at
                       else fly_sample(study, sample, controller))
                store.add(row, 0.1, "pid 1", 100.0)
        store.end_batch()
    finally:
        store.close()


@pytest.mark.parametrize("error_at", [(2, "rmpc"), None])
def test_a_table_with_an_error_row_exits_1_naming_it(tmp_path: Path,
                                                     error_at: tuple[int, str] | None) -> None:
    _stored_study(tmp_path / "study", error_at)
    done = subprocess.run([sys.executable, "-m", "sil.cli", *BASE, "--out",
                           str(tmp_path / "study")], capture_output=True, text=True, timeout=120)
    last = done.stderr.strip().splitlines()[-1]
    if error_at is None:
        assert done.returncode == 0, done.stderr
        assert "8/8 rows" in last and "0 errors" in last
    else:
        assert done.returncode == 1, done.stderr
        assert last == ("sil study robustness: error: 1 of 8 rows are flights that raised, not "
                        "results (first: sample 2 rmpc, RuntimeError: no FMU on host b)")
