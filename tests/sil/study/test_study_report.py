"""``sil study report``: the figures of synthetic studies with a known answer, the text that fits
80 columns, the figures written, and bad input in one line.

The rows are made here (every column of the engine's table, :func:`sil.study.sample_flight.
columns`) and, for the command, stored in a real study directory by the engine's
:class:`~sil.study.store.StudyStore` and read back by its :func:`~sil.study.store.read_rows`.
"""

from __future__ import annotations

import argparse
import json
import math
import re
import shlex
from pathlib import Path
from typing import Any

import matplotlib.image
import numpy as np
import pytest

from sil.study.report import (
    COLUMNS,
    StudyReportError,
    format_report,
    main_report,
    study_report,
)
from sil.study.report_plots import STUDY_FIGURES
from sil.study.robustness_spec import StudyError, StudySpec, Vary
from sil.study.sample_flight import columns
from sil.study.statistics import wilson_interval
from sil.study.store import StudyStore

UNCERTAINTY = {"mismatch": {"mass": 0.2, "inertia": 0.1},
               "wind": {"mean_m_s": [2.0, 0.0, 0.0], "w20_m_s": 5.0, "altitude_m": 2.0},
               "noise": {"position_std_m": 0.02, "velocity_std_m_s": 0.05,
                         "angle_std_rad": 0.005, "rate_std_rad_s": 0.01},
               "link": {"delay_ticks": 2, "loss_probability": 0.1}}


def study_spec(samples: int, controllers: tuple[str, ...] = ("impc", "rmpc", "smc")
               ) -> StudySpec:
    return StudySpec(case="2", controllers=controllers, samples=samples, seed=1, n_uavs=3,
                     duration_s=20.0, uncertainty=UNCERTAINTY,
                     vary=(Vary("wind.w20_m_s", 0.0, 6.0), Vary("link.delay_ticks", 0, 3, True)))


def make_rows(study: StudySpec, shift: dict[str, float], seed: int = 0) -> list[dict[str, Any]]:
    """Every sample x controller: the same lognormal draw per sample plus the controller's
    ``shift`` (and 1 cm of noise when the shift is not zero); no violation, all succeed."""
    rng = np.random.default_rng(seed)
    rows = []
    for sample in range(study.samples):
        tracking, formation = rng.lognormal(-2.0, 0.3, 2)
        for controller in study.controllers:
            noise = rng.normal(0.0, 0.01, 2) if shift[controller] else np.zeros(2)
            row: dict[str, Any] = {name: 0.0 if kind is float else 0 if kind is int else ""
                                   for name, kind in columns(study).items()}
            row.update(sample=sample, controller=controller, seed=100 + sample,
                       completed=True, stop_reason="end of scenario", success=True,
                       spec="{}", min_separation_m=1.5, **{"vary.wind.w20_m_s": 3.0,
                                                         "vary.link.delay_ticks": 1},
                       rms_tracking_m=float(tracking + shift[controller] + noise[0]),
                       rms_formation_m=float(formation + shift[controller] / 10 + noise[1]))
            rows.append(row)
    return rows


def config_of(study: StudySpec) -> dict[str, Any]:
    return study.to_mapping()


def comparison(report: dict[str, Any], figure: str, other: str) -> dict[str, Any]:
    return next(c for c in report["comparisons"] if c["figure"] == figure and c["other"] == other)


def test_a_constant_shift_is_found_with_its_interval() -> None:
    study = study_spec(120)
    report = study_report(make_rows(study, {"impc": 0.0, "rmpc": 0.1, "smc": 0.0}),
                          config_of(study))
    tracking = comparison(report, "rms_tracking_m", "rmpc")
    assert tracking["subject"] == "impc" and tracking["pairs"] == 120
    assert tracking["low"] < -0.1 < tracking["high"] < 0.0
    assert tracking["significant"] and tracking["p_value"] < 1e-10
    assert re.fullmatch(r"IMPC tracks better than RMPC: median difference \(HL\) -0\.\d+ m "
                        r"\[-0\.\d+, -0\.\d+\], p < 1e-16, 120 pairs", tracking["verdict"])
    formation = comparison(report, "rms_formation_m", "rmpc")
    assert formation["conclusion"] == "IMPC holds the formation better than RMPC"
    assert formation["low"] < -0.01 < formation["high"]


def test_the_worse_subject_is_said_to_be_worse() -> None:
    study = study_spec(80)
    report = study_report(make_rows(study, {"impc": 0.05, "rmpc": 0.0, "smc": 0.0}),
                          config_of(study))
    assert comparison(report, "rms_tracking_m", "smc")["conclusion"] == \
        "SMC tracks better than IMPC"


def test_identical_controllers_show_no_significant_difference() -> None:
    study = study_spec(50)
    report = study_report(make_rows(study, {"impc": 0.0, "rmpc": 0.0, "smc": 0.0}),
                          config_of(study))
    for entry in report["comparisons"]:
        assert not entry["significant"] and entry["p_value"] == 1.0
        assert entry["zeros"] == 50 and entry["estimate"] == 0.0
        assert entry["conclusion"] == "no significant difference at 5 %"
    assert "-> no significant difference at 5 %" in format_report(report)


def test_symmetric_differences_are_not_called_a_difference() -> None:
    """Half the samples IMPC is 0.25 m better, half 0.25 m worse (exact in binary): T+ = T-,
    p = 1."""
    study = study_spec(40)
    rows = make_rows(study, {"impc": 0.0, "rmpc": 0.0, "smc": 0.0})
    for row in rows:
        row["rms_tracking_m"] = 1.0
        if row["controller"] == "rmpc":
            row["rms_tracking_m"] += 0.25 if row["sample"] % 2 else -0.25
    tracking = comparison(study_report(rows, config_of(study)), "rms_tracking_m", "rmpc")
    assert tracking["p_value"] == pytest.approx(1.0) and not tracking["significant"]
    assert tracking["low"] <= 0.0 <= tracking["high"]  # ties: the interval may be [0, 0]


def test_a_flight_without_a_figure_is_excluded_and_counted() -> None:
    study = study_spec(30)
    rows = make_rows(study, {"impc": 0.0, "rmpc": 0.1, "smc": 0.2})
    lost = next(r for r in rows if r["sample"] == 4 and r["controller"] == "rmpc")
    lost.update(rms_tracking_m=math.nan, crashed=1, completed=False, success=False,
                stop_reason="UAV 2 crashed")
    report = study_report(rows, config_of(study))
    tracking = comparison(report, "rms_tracking_m", "rmpc")
    assert (tracking["pairs"], tracking["excluded"], tracking["unpaired"]) == (29, 1, 0)
    assert comparison(report, "rms_formation_m", "rmpc")["pairs"] == 30
    errors = report["controllers"]["rmpc"]["errors"]["rms_tracking_m"]
    assert (errors["n"], errors["excluded"]) == (29, 1)
    assert report["controllers"]["rmpc"]["success"]["k"] == 29
    assert "RMS tracking error, IMPC - RMPC, 29 pairs, 1 excluded: no figure:" in \
        format_report(report)
    json.dumps(report, allow_nan=False)  # strict JSON: the NaN is a null


def test_rates_and_their_wilson_intervals() -> None:
    study = study_spec(40, ("impc", "rmpc"))
    rows = make_rows(study, {"impc": 0.0, "rmpc": 0.1})
    impc = [r for r in rows if r["controller"] == "impc"]
    for row in impc[:10]:
        row["speed_time_above_s"] = 0.25
    for row in impc[:4]:
        row.update(softened_ticks=3, success=False)
    impc[15]["stop_reason"] = "error: RuntimeError: a bug"  # no figures: not in the rates
    impc[15].update(speed_time_above_s=math.nan, success=False, completed=False)
    figures = study_report(rows, config_of(study))["controllers"]["impc"]
    assert figures["flight_errors"] == 1
    assert figures["success"] == {"k": 35, "n": 40, "rate": 35 / 40,
                                  "ci": list(wilson_interval(35, 40))}
    violations = figures["violations"]
    assert (violations["speed above bound"]["k"],
            violations["speed above bound"]["n"]) == (10, 39)
    assert (violations["softened ticks"]["k"], violations["softened ticks"]["n"]) == (4, 39)
    assert violations["stopped early"]["k"] == 0 and violations["crashed"]["rate"] == 0.0


def test_the_subject_is_impc_whatever_the_order_else_the_first_listed() -> None:
    study = study_spec(20, ("rmpc", "impc"))
    report = study_report(make_rows(study, {"impc": 0.0, "rmpc": 0.1}), config_of(study))
    assert {(c["subject"], c["other"]) for c in report["comparisons"]} == {("impc", "rmpc")}
    study = study_spec(20, ("smc", "rmpc"))
    report = study_report(make_rows(study, {"smc": 0.0, "rmpc": 0.1}), config_of(study))
    assert {(c["subject"], c["other"]) for c in report["comparisons"]} == {("smc", "rmpc")}
    study = study_spec(20, ("impc",))
    assert study_report(make_rows(study, {"impc": 0.0}), config_of(study))["comparisons"] == []


def test_the_worst_flights_crashed_first_then_stopped_then_largest_error() -> None:
    study = study_spec(20)
    rows = make_rows(study, {"impc": 0.0, "rmpc": 0.1, "smc": 0.2})
    by_key = {(r["sample"], r["controller"]): r for r in rows}
    by_key[(7, "impc")].update(crashed=2, completed=False, rms_tracking_m=0.01)
    by_key[(3, "rmpc")].update(crashed=1, completed=False, rms_tracking_m=math.nan)
    by_key[(9, "rmpc")].update(completed=False, stop_reason="error: boom",
                               rms_tracking_m=math.nan)
    by_key[(12, "impc")].update(rms_tracking_m=5.0)
    worst = study_report(rows, config_of(study), directory="runs/s1")["worst"]
    assert [(w["sample"], w["controller"]) for w in worst[:4]] == [
        (7, "impc"), (3, "rmpc"), (9, "rmpc"), (12, "impc")]
    smc = sorted((r for r in rows if r["controller"] == "smc"),
                 key=lambda r: -r["rms_tracking_m"])
    assert (worst[4]["sample"], worst[4]["controller"]) == (smc[0]["sample"], "smc")
    assert worst[0]["command"] == "sil study refly runs/s1 7 impc"


def test_the_text_fits_80_columns() -> None:
    study = study_spec(300)
    rows = make_rows(study, {"impc": 0.0, "rmpc": 0.1, "smc": 0.3})
    rows[1].update(rms_tracking_m=math.nan, completed=False, crashed=3, success=False,
                   stop_reason="error: " + "a very long reason " * 20)
    for row in rows:
        row["rms_formation_m"] *= 1e6  # wide numbers
    report = study_report(rows, config_of(study), directory="/tmp/studies/case-2")
    text = format_report(report)
    assert max(len(line) for line in text.splitlines()) <= COLUMNS
    for expected in ("Robustness study /tmp/studies/case-2: case 2, 3 UAVs, 20 s",
                     "varied per sample: wind.w20_m_s uniform on [0, 6), link.delay_ticks",
                     "success: completed, no vehicle crashed", "sil study refly",
                     "  success            100.0 [98.7,100.0]"):
        assert expected in text


def test_a_long_directory_splits_its_command_with_continuations() -> None:
    directory = "/tmp/a-rather-long-study-directory/for-case-2/with space"  # 58 quoted
    study = study_spec(10)
    report = study_report(make_rows(study, {"impc": 0.0, "rmpc": 0.1, "smc": 0.3}),
                          config_of(study), directory=directory)
    text = format_report(report)
    assert max(len(line) for line in text.splitlines()) <= COLUMNS
    command = report["worst"][0]["command"]
    start = text.index("  sil study refly \\\n")
    joined = text[start:].split("\n", 3)
    assert shlex.split(" ".join(joined[:3]).replace("\\ ", " ")) == shlex.split(command)
    assert shlex.split(command)[3] == directory


def test_no_rows_is_one_line() -> None:
    with pytest.raises(StudyReportError, match=r"^DIR: the study has no results yet$"):
        study_report([], config_of(study_spec(3)))


# --- the command, on a real study directory -------------------------------------------------

def stored(directory: Path, study: StudySpec, rows: list[dict[str, Any]],
           row_format: str = "csv") -> Path:
    store = StudyStore.open(directory, study, row_format)
    try:
        for row in rows:
            store.add(row, wall_s=1.0, worker="test", rss_mib=100.0)
    finally:
        store.close()
    return directory


def args(directory: Path, plot: Path | None = None, as_json: bool = False) -> Any:
    return argparse.Namespace(dir=str(directory), plot=None if plot is None else str(plot),
                              json=as_json)


@pytest.mark.parametrize("row_format", ["csv", "parquet"])
def test_the_command_reads_a_study_and_writes_its_figures(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], monkeypatch: pytest.MonkeyPatch,
        row_format: str) -> None:
    monkeypatch.chdir(tmp_path)  # the directories as a user names them: short and relative
    study = study_spec(60)
    rows = make_rows(study, {"impc": 0.0, "rmpc": 0.1, "smc": 0.3})
    rows[2]["rms_formation_m"] = math.nan
    directory = stored(Path("study"), study, rows, row_format)
    plots = Path("plots")
    assert main_report(args(directory, plots)) == 0
    out = capsys.readouterr().out
    assert max(len(line) for line in out.splitlines()) <= COLUMNS
    assert "-> IMPC tracks better than RMPC" in out
    assert f"sil study refly {directory} " in out
    for name in STUDY_FIGURES:
        assert f"wrote {plots / name}" in out
        image = matplotlib.image.imread(plots / name)
        assert image.shape[0] > 300 and image.shape[1] > 600
        assert np.ptp(image[..., :3]) > 0.5  # drawn, not blank
    assert main_report(args(directory, as_json=True)) == 0
    report = json.loads(capsys.readouterr().out)
    assert report == json.loads(json.dumps(study_report(rows, study.to_mapping(),
                                                        str(directory)), allow_nan=False))


def test_a_controller_without_any_figure_still_plots(tmp_path: Path) -> None:
    from sil.study.report_plots import plot_study

    study = study_spec(10)
    rows = make_rows(study, {"impc": 0.0, "rmpc": 0.1, "smc": 0.3})
    for row in rows:
        if row["controller"] == "smc":
            row["rms_tracking_m"] = row["rms_formation_m"] = math.nan
        elif row["sample"] == 0:
            row["rms_tracking_m"] = 100.0  # a span beyond LOG_SPAN: a log axis
    paths = plot_study(rows, list(study.controllers), tmp_path, "title")
    assert [p.name for p in paths] == list(STUDY_FIGURES)
    assert all(matplotlib.image.imread(p).size for p in paths)


def bad_directories(tmp_path: Path) -> dict[str, tuple[Path, str]]:
    foreign = tmp_path / "foreign"
    foreign.mkdir()
    (foreign / "notes.txt").write_text("not a study\n")
    empty = stored(tmp_path / "empty", study_spec(3), [])
    return {"missing": (tmp_path / "nowhere", "no such study directory"),
            "foreign": (foreign, "not a study directory (no study.json)"),
            "empty": (empty, "the study has no results yet")}


@pytest.mark.parametrize("case", ["missing", "foreign", "empty"])
def test_bad_study_directories_are_one_line(tmp_path: Path, case: str) -> None:
    directory, message = bad_directories(tmp_path)[case]
    with pytest.raises(StudyError) as raised:
        main_report(args(directory))
    assert message in str(raised.value) and "\n" not in str(raised.value)
    assert isinstance(raised.value, ValueError)


def test_a_plot_directory_that_is_a_file_is_one_line(tmp_path: Path) -> None:
    study = study_spec(5)
    directory = stored(tmp_path / "study", study, make_rows(study, {"impc": 0.0, "rmpc": 0.1,
                                                                     "smc": 0.3}))
    blocker = tmp_path / "plots"
    blocker.write_text("a file\n")
    with pytest.raises(StudyReportError, match=r"^--plot .*plots: [^\n]+$"):
        main_report(args(directory, blocker))
