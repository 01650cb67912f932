"""Bad parameters are refused with a ValueError (ScenarioError) that names them."""

from __future__ import annotations

import copy
import math
import re
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

from controller.dlqr import dlqr
from controller.models import LinearModel, augment, translational_model
from controller.mpc import IncrementalMpc, MpcLimits
from controller.mpc_tuning import MpcTuning
from controller.params import QuadrotorParams
from sil.experiment.scenario import Scenario, ScenarioError

BASE = dict(
    kind="impc",
    period_s=0.05,
    prediction_horizon=10,
    control_horizon=1,
    output_weight=20.0,
    input_weight=0.01,
    tau=1.6,
    beta=0.92,
)


def test_base_tuning_is_valid() -> None:
    assert MpcTuning(**BASE).sigma == pytest.approx(0.92 / 1.6)  # type: ignore[arg-type]


@pytest.mark.parametrize(
    ("override", "pattern"),
    [
        ({"prediction_horizon": 2, "control_horizon": 3}, r"Np = 2.*Nc = 3"),
        ({"control_horizon": 0}, r"Nc"),
        ({"tau": 1.0}, r"tau"),
        ({"tau": 0.5}, r"tau"),
        ({"beta": 0.0}, r"beta"),
        ({"beta": 1.0}, r"beta"),
        ({"beta": 1.5}, r"beta"),
        ({"beta": -0.1}, r"beta"),
        ({"beta": math.nan}, r"beta"),
        ({"output_weight": 0.0}, r"output_weight"),
        ({"output_weight": -1.0}, r"output_weight"),
        ({"input_weight": 0.0}, r"input_weight"),
        ({"input_weight": -0.01}, r"input_weight"),
        ({"period_s": 0.0}, r"period_s"),
        ({"kind": "lqr"}, r"kind"),
    ],
)
def test_bad_mpc_tuning_is_refused(override: dict[str, Any], pattern: str) -> None:
    with pytest.raises(ValueError, match=pattern):
        MpcTuning(**{**BASE, **override})  # type: ignore[arg-type]


def test_rmpc_does_not_need_tau_or_beta() -> None:
    tuning = MpcTuning(**{**BASE, "kind": "rmpc", "tau": 1.0, "beta": 1.0})  # type: ignore[arg-type]
    assert tuning.kind == "rmpc"


def test_dare_without_stabilising_solution_is_refused() -> None:
    params = QuadrotorParams()
    plant = translational_model(params, 0.05)
    dead = LinearModel(plant.A, np.zeros_like(plant.B), plant.C, plant.period_s)  # B = 0
    model = augment(dead)
    tuning = MpcTuning(**BASE)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="DARE"):
        IncrementalMpc(model, tuning, MpcLimits.unbounded(6, 3))
    Q = model.C_hat.T @ model.C_hat
    with pytest.raises(ValueError, match="stabilising"):
        dlqr(model.A_hat / 0.92, model.B_hat / 0.92, Q, np.eye(3))
    # The same construction with the real B works.
    assert IncrementalMpc(augment(plant), tuning, MpcLimits.unbounded(6, 3)).K_sigma.shape == (3, 9)


# ---------------------------------------------------------------- scenarios


def mutate(case2: dict[str, Any], edit: Callable[[dict[str, Any]], None]) -> dict[str, Any]:
    data = copy.deepcopy(case2)
    edit(data)
    return data


def set_key(path: str, value: Any) -> Callable[[dict[str, Any]], None]:
    def edit(data: dict[str, Any]) -> None:
        *tables, key = path.split(".")
        node = data
        for t in tables:
            node = node[t]
        node[key] = value

    return edit


def del_key(path: str) -> Callable[[dict[str, Any]], None]:
    def edit(data: dict[str, Any]) -> None:
        *tables, key = path.split(".")
        node = data
        for t in tables:
            node = node[t]
        del node[key]

    return edit


def set_item(path: str, index: int, value: Any) -> Callable[[dict[str, Any]], None]:
    def edit(data: dict[str, Any]) -> None:
        *tables, key = path.split(".")
        node = data
        for t in tables:
            node = node[t]
        node[key][index] = value

    return edit


def test_case_files_are_valid(case1_mapping: dict[str, Any], case2_mapping: dict[str, Any]) -> None:
    assert Scenario.from_mapping(case1_mapping).name == "case1"
    assert Scenario.from_mapping(case2_mapping).duration_s == 60.0


SCENARIO_ERRORS = [
    # unknown keys
    (set_key("limits.velocity_max", 1.5), "limits.velocity_max", "unknown"),
    (set_key("extra", {}), "extra", "unknown"),
    (set_key("scenario.durationn_s", 10.0), "scenario.durationn_s", "unknown"),
    # missing keys
    (del_key("limits.thrust_max_n"), "limits.thrust_max_n", "missing"),
    (del_key("scenario.duration_s"), "scenario.duration_s", "missing"),
    (del_key("formation"), "formation", "missing"),
    (del_key("trajectory.z"), "trajectory.z", "missing"),
    # out of range
    (set_key("limits.velocity_max_m_s", -1.0), "limits.velocity_max_m_s", "> 0"),
    (set_key("scenario.duration_s", 0.0), "scenario.duration_s", "> 0"),
    (set_key("formation.size_m", math.nan), "formation.size_m", "finite"),
    (set_key("limits.yaw_input_max", math.inf), "limits.yaw_input_max", "finite"),
    (set_item("disturbance.constant", 2, math.nan), "disturbance.constant[2]", "finite"),
    (
        set_item("formation.consensus_gain_n_per_m", 1, 0.0),
        "formation.consensus_gain_n_per_m[1]",
        "> 0",
    ),
    (set_key("limits.command_tilt_max_rad", 2.0), "limits.command_tilt_max_rad", "pi/2"),
    (set_key("formation.shape", "star"), "formation.shape", "one of"),
    (set_key("scenario.duration_s", "long"), "scenario.duration_s", "number"),
    (set_key("scenario.duration_s", True), "scenario.duration_s", "number"),
]


@pytest.mark.parametrize(
    ("edit", "key", "reason"), SCENARIO_ERRORS, ids=[f"{k}-{r}" for _, k, r in SCENARIO_ERRORS]
)
def test_bad_scenario_names_the_key(
    case2_mapping: dict[str, Any], edit: Callable[[dict[str, Any]], None], key: str, reason: str
) -> None:
    with pytest.raises(ScenarioError) as info:
        Scenario.from_mapping(mutate(case2_mapping, edit))
    message = str(info.value)
    assert message.startswith(f"{key}:"), message
    assert re.search(re.escape(reason), message), message
    assert isinstance(info.value, ValueError)


def test_bad_nested_entries_name_their_path(case2_mapping: dict[str, Any]) -> None:
    data = copy.deepcopy(case2_mapping)
    data["disturbance"]["impulse"][1]["end_s"] = 30.0  # before its start (33 s)
    with pytest.raises(ScenarioError, match=r"^disturbance\.impulse\[1\]\.end_s:"):
        Scenario.from_mapping(data)
    data = copy.deepcopy(case2_mapping)
    data["initial"]["positions_m"][1][2] = math.nan
    with pytest.raises(ScenarioError, match=r"^initial\.positions_m\[1\]:"):
        Scenario.from_mapping(data)
    data = copy.deepcopy(case2_mapping)
    data["trajectory"]["x"][1][0] = -1.0  # start times must increase
    with pytest.raises(ScenarioError, match=r"^trajectory\.x:"):
        Scenario.from_mapping(data)
