"""One flight of a study: its row by the module's definitions, a crash and an error as rows,
and the sample re-flown with a full log (read back)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from controller.params import QuadrotorParams
from controller.tunings import get_tuning
from sil.experiment.scenario_files import load_case
from sil.simulation.closed_loop import fly_in_process
from sil.simulation.envelope import collision_distance_m
from sil.study.robustness_spec import StudyError, save_study, study_from_options
from sil.study.sample_flight import (
    FORMATION_BOUND_M,
    TRANSIENT_S,
    columns,
    flight_metrics,
    fly_sample,
    refly,
)
from sil.wire.results import FlightResult

#: Case 2, 3 UAVs, 7 s: past the transient, with every kind of uncertainty.
STUDY = study_from_options(
    "2", ("impc", "rmpc"), 3, 11, 3, 7.0, "default",
    {"mismatch": {"mass": 0.1}, "noise": {"position_std_m": 0.01}, "wind": {"altitude_m": 2.0},
     "link": {"delay_ticks": 1}},
    ["wind.w20_m_s=0:3", "link.loss_probability=0:0.3"])


def flown(sample: int, controller: str) -> FlightResult:
    scenario = load_case("2").with_uncertainty(STUDY.sample_spec(sample))
    return fly_in_process(scenario, get_tuning("default"), 3, controller, duration_s=7.0)


def test_a_row_holds_the_draw_and_the_metrics_by_their_definitions() -> None:
    row = fly_sample(STUDY, 1, "impc")
    assert list(row) == list(columns(STUDY))
    table = STUDY.sample_mapping(1)
    assert json.loads(row["spec"]) == table and row["seed"] == table["seed"]
    assert row["vary.wind.w20_m_s"] == table["wind"]["w20_m_s"]
    result = flown(1, "impc")
    assert row == {**row, **flight_metrics(result)}  # the same flight, bit for bit
    after = result.time_s >= TRANSIENT_S
    tracking, formation = result.tracking_error()[after], result.formation_error()[after]
    assert row["rms_tracking_m"] == pytest.approx(np.sqrt(np.mean(tracking**2)), rel=1e-12)
    assert row["max_formation_m"] == pytest.approx(formation.max(), rel=1e-12)
    assert 0.0 < row["rms_formation_m"] <= row["max_formation_m"]  # the uncertainty's doing
    positions = result.states[:, :, :3]
    pairs = [np.linalg.norm(positions[:, i] - positions[:, j], axis=1)
             for i, j in ((0, 1), (0, 2), (1, 2))]
    assert row["min_separation_m"] == pytest.approx(min(p.min() for p in pairs), rel=1e-12)
    assert row["peak_speed_m_s"] == result.state_peaks[..., :3].max()
    assert row["speed_time_above_s"] == result.bound_excess[..., 0].sum(axis=0).max()
    assert row["softened_ticks"] == result.softened_ticks().sum()
    assert row["success"] == (row["completed"] and row["crashed"] == 0
                              and row["min_separation_m"] >= collision_distance_m(QuadrotorParams())
                              and row["max_formation_m"] <= FORMATION_BOUND_M)


def test_the_draw_is_common_to_every_controller() -> None:
    rows = [fly_sample(STUDY, 2, c) for c in STUDY.controllers]
    draw = ("seed", "spec", "vary.wind.w20_m_s", "vary.link.loss_probability")
    assert [{k: r[k] for k in draw} for r in rows] == [{k: rows[0][k] for k in draw}] * 2
    assert rows[0]["rms_tracking_m"] != rows[1]["rms_tracking_m"]


def test_a_crash_is_a_result_and_an_error_is_a_row() -> None:
    gale = study_from_options("2", ("impc",), 1, 1, 2, 6.0, "default",
                              {"wind": {"mean_m_s": [40.0, 0.0, 0.0]}}, [])
    crashed = fly_sample(gale, 0, "impc")
    assert crashed["crashed"] == 2 and not crashed["completed"] and not crashed["success"]
    assert crashed["stop_reason"].startswith("every vehicle crashed")
    assert math.isnan(crashed["max_formation_m"])  # both down before the transient ended
    broken = fly_sample(gale, 0, "no-such-controller")
    assert broken["stop_reason"].startswith("error: ") and not broken["success"]
    assert list(broken) == list(columns(gale)) and math.isnan(broken["rms_tracking_m"])


def test_refly_logs_the_same_flight(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    from sil.logs.summary import flight_from_log

    save_study(tmp_path, STUDY, "csv")
    log = tmp_path / "again.mcap"
    refly(tmp_path, 0, "rmpc", log)
    assert f"logged to {log}" in capsys.readouterr().err
    logged, _ = flight_from_log(log)
    reference = flown(0, "rmpc")
    assert np.array_equal(logged.states, reference.states)
    with pytest.raises(StudyError, match=r"samples 0 \.\. 2"):
        refly(tmp_path, 3, "rmpc", log)
    with pytest.raises(StudyError, match="the study flies impc, rmpc"):
        refly(tmp_path, 0, "smc", log)
