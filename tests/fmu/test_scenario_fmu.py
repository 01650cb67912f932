"""The scenario FMU (:mod:`fmu.scenario_fmu`): a formation's reference trajectory and
disturbances as an FMI 2.0 and 3.0 co-simulation FMU on the shared instance (fmu/fmi_instance).

- FMPy validates both versions; the description declares outputs only, with the units of the
  controller's reference inputs and of the plant's disturbance inputs;
- run in FMPy, every output at every communication point ``t_n`` is the table's entry, bit for
  bit: the reference of tick ``floor(n / steps_per_tick)``, the disturbance row ``n``;
- a step past the scenario's end and a step of another size are refused (an error, logged);
- a saved (and a serialized) FMU state gives back the outputs of its point, and steps on from
  there;
- bad tables are one-line build errors.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import FMU2Slave
from fmpy.fmi3 import FMU3Slave
from fmpy.validation import validate_fmu

from fmu.build import FmuBuildError
from fmu.controller_fmu import REFERENCE_NAMES
from fmu.scenario_fmu import (
    DISTURBANCE_NAMES,
    MODEL_IDENTIFIER,
    ScenarioFmu,
    build_scenario_fmu,
    scenario_variables,
)

N_UAVS, N_STEPS, STEPS_PER_TICK, PERIOD_S = 2, 25, 5, 0.01
START_S = 0.25
PLANT_TABLE = Path(__file__).resolve().parents[2] / "fmu" / "quadrotor" / "modelDescription.xml"


def _scenario(n_steps: int = N_STEPS) -> ScenarioFmu:
    """Random tables, with the awkward doubles too (subnormal, -0.0, huge)."""
    rng = np.random.default_rng(26)
    references = rng.normal(size=(N_UAVS, n_steps // STEPS_PER_TICK + 1, 7)) * 10.0
    disturbances = rng.normal(size=(N_UAVS, n_steps + 1, 6))
    references[0, 1, :3] = [5e-324, -0.0, 1.7976931348623157e308]
    disturbances[1, 3, :2] = [np.nextafter(0.0, 1.0), -1e-310]
    return ScenarioFmu(PERIOD_S, STEPS_PER_TICK, references, disturbances, "a test scenario")


@pytest.fixture(scope="module")
def scenario() -> ScenarioFmu:
    return _scenario()


@pytest.fixture(scope="module")
def fmus(scenario: ScenarioFmu, tmp_path_factory: pytest.TempPathFactory) -> dict[int, Path]:
    directory = tmp_path_factory.mktemp("scenario-fmus")
    return {v: build_scenario_fmu(scenario, directory / f"scenario-fmi{v}.fmu", v)
            for v in (2, 3)}


class Slave:
    """An initialised FMPy slave of the scenario FMU at ``START_S``, either version."""

    def __init__(self, path: Path, directory: Path) -> None:
        md = read_model_description(str(path))
        self.v3 = md.fmiVersion.startswith("3")
        cls = FMU3Slave if self.v3 else FMU2Slave
        self.fmu = cls(guid=md.guid, unzipDirectory=extract(str(path), str(directory)),
                       modelIdentifier=md.coSimulation.modelIdentifier, instanceName="scenario")
        self.refs = [v.valueReference for v in md.modelVariables if v.causality == "output"]
        self.fmu.instantiate()
        if self.v3:
            self.fmu.enterInitializationMode(startTime=START_S)
        else:
            self.fmu.setupExperiment(startTime=START_S)
            self.fmu.enterInitializationMode()
        self.fmu.exitInitializationMode()

    def outputs(self) -> np.ndarray:
        get = self.fmu.getFloat64 if self.v3 else self.fmu.getReal
        return np.array(get(self.refs))

    def step(self, n: int, h: float = PERIOD_S) -> None:
        """The step from communication point ``n``."""
        self.fmu.doStep(currentCommunicationPoint=START_S + n * PERIOD_S,
                        communicationStepSize=h)

    def get_state(self) -> object:
        return self.fmu.getFMUState() if self.v3 else self.fmu.getFMUstate()

    def set_state(self, state: object) -> None:
        (self.fmu.setFMUState if self.v3 else self.fmu.setFMUstate)(state)

    def round_trip(self, state: object) -> object:
        """``state`` serialized and deserialized."""
        blob = (self.fmu.serializeFMUState if self.v3 else self.fmu.serializeFMUstate)(state)
        return (self.fmu.deserializeFMUState if self.v3 else self.fmu.deSerializeFMUstate)(blob)

    def close(self) -> None:
        self.fmu.terminate()
        self.fmu.freeInstance()


def _expected(scenario: ScenarioFmu, n: int) -> np.ndarray:
    """The outputs at communication point ``n``, from the tables."""
    rows = [np.concatenate([scenario.references[i, n // STEPS_PER_TICK],
                            scenario.disturbances[i, n]]) for i in range(N_UAVS)]
    return np.concatenate(rows)


@pytest.mark.parametrize("version", [2, 3])
def test_fmpy_validates_the_scenario_fmu(fmus: dict[int, Path], version: int) -> None:
    assert validate_fmu(str(fmus[version])) == []
    md = read_model_description(str(fmus[version]))
    assert md.fmiVersion == f"{version}.0" and md.coSimulation.modelIdentifier == MODEL_IDENTIFIER
    assert float(md.defaultExperiment.stepSize) == PERIOD_S
    assert not md.coSimulation.canHandleVariableCommunicationStepSize
    assert md.coSimulation.canGetAndSetFMUstate and md.coSimulation.canSerializeFMUstate


@pytest.mark.parametrize("version", [2, 3])
def test_the_description_declares_outputs_with_the_importers_units(
        scenario: ScenarioFmu, fmus: dict[int, Path], version: int) -> None:
    md = read_model_description(str(fmus[version]))
    table = [v for v in md.modelVariables if v.causality != "independent"]
    assert [v.name for v in table] == [v.name for v in scenario_variables(scenario)]
    assert len(table) == N_UAVS * 13 and {v.causality for v in table} == {"output"}
    plant = {v.name: v for v in read_model_description(str(PLANT_TABLE)).modelVariables}
    units = {v.name: v.unit for v in table}
    for i in range(1, N_UAVS + 1):
        for name, unit, _ in REFERENCE_NAMES:  # the controller FMU's reference inputs
            assert units[f"uav{i}_{name}"] == unit
        for name, _, _ in DISTURBANCE_NAMES:  # the plant FMU's disturbance inputs
            assert units[f"uav{i}_{name}"] == plant[name].unit and plant[name].causality == "input"
    assert units["uav2_psi_r"] == "rad" and units["uav1_dist_z"] == "m/s2"
    assert units["uav1_dist_roll"] == "rad/s2" and units["uav2_vx_r"] == "m/s"
    starts = np.array([float(v.start) for v in table])
    assert np.array_equal(starts, _expected(scenario, 0))


@pytest.mark.parametrize("version", [2, 3])
def test_every_output_at_every_point_is_the_table_bit_for_bit(
        scenario: ScenarioFmu, fmus: dict[int, Path], tmp_path: Path, version: int) -> None:
    slave = Slave(fmus[version], tmp_path)
    seen = [slave.outputs()]
    for n in range(N_STEPS):
        slave.step(n)
        seen.append(slave.outputs())
    slave.close()
    expected = np.array([_expected(scenario, n) for n in range(N_STEPS + 1)])
    assert np.array(seen).tobytes() == expected.tobytes()  # -0.0 and subnormals included
    assert np.signbit(np.array(seen)[5, 1])  # reference tick 1 of UAV 1: y_r = -0.0


@pytest.mark.parametrize("version", [2, 3])
def test_a_step_past_the_end_and_a_wrong_step_are_errors(
        scenario: ScenarioFmu, fmus: dict[int, Path], tmp_path: Path, version: int,
        capsys: pytest.CaptureFixture[str]) -> None:
    slave = Slave(fmus[version], tmp_path)
    with pytest.raises(FMICallException):
        slave.step(0, h=2 * PERIOD_S)
    assert "a communication step of 0.02 s" in capsys.readouterr().out
    assert np.array_equal(slave.outputs(), _expected(scenario, 0))  # nothing was done
    for n in range(N_STEPS):
        slave.step(n)
    last = slave.outputs()
    with pytest.raises(FMICallException):
        slave.step(N_STEPS)
    log = capsys.readouterr().out
    end = START_S + N_STEPS * PERIOD_S
    assert "[ERROR]" in log and f"the scenario ends at t = {end!r} s" in log, log
    assert f"its {N_STEPS} steps of T_R = 0.01 s (0.25 s) done" in log, log
    assert np.array_equal(slave.outputs(), last)
    slave.close()


@pytest.mark.parametrize("version", [2, 3])
def test_a_saved_state_gives_back_its_point(scenario: ScenarioFmu, fmus: dict[int, Path],
                                            tmp_path: Path, version: int) -> None:
    slave = Slave(fmus[version], tmp_path)
    for n in range(7):
        slave.step(n)
    saved = slave.get_state()
    for n in range(7, 18):
        slave.step(n)
    assert np.array_equal(slave.outputs(), _expected(scenario, 18))
    for state in (saved, slave.round_trip(saved)):
        slave.set_state(state)
        assert np.array_equal(slave.outputs(), _expected(scenario, 7))
        slave.step(7)  # its time is the saved point's again
        assert np.array_equal(slave.outputs(), _expected(scenario, 8))
    slave.close()


@pytest.mark.parametrize(("change", "message"), [
    ({"references": np.zeros((0, 6, 7))}, "n_uavs >= 1"),
    ({"references": np.zeros((2, 6, 6))}, "expected (n_uavs >= 1, n_ticks + 1, 7)"),
    ({"references": np.zeros((2, 5, 7))}, "references of 5 ticks"),
    ({"disturbances": np.zeros((3, 26, 6))}, "disturbances of shape (3, 26, 6)"),
    ({"disturbances": np.zeros((2, 1, 6))}, "n_steps + 1 >= 2"),
    ({"steps_per_tick": 0}, "steps_per_tick = 0"),
    ({"period_s": -0.01}, "T_R = -0.01 s"),
    ({"period_s": float("nan")}, "T_R = nan s"),
])
def test_bad_tables_are_one_line_errors(scenario: ScenarioFmu, change: dict,
                                        message: str) -> None:
    fields = {"period_s": PERIOD_S, "steps_per_tick": STEPS_PER_TICK,
              "references": scenario.references, "disturbances": scenario.disturbances,
              "description": "bad", **change}
    with pytest.raises(FmuBuildError) as caught:
        ScenarioFmu(**fields)
    assert message in str(caught.value) and "\n" not in str(caught.value)


def test_a_value_that_is_not_finite_is_named(scenario: ScenarioFmu) -> None:
    disturbances = scenario.disturbances.copy()
    disturbances[1, 4, 2] = np.inf
    with pytest.raises(FmuBuildError, match=r"disturbances\[1, 4, 2\] is inf"):
        ScenarioFmu(PERIOD_S, STEPS_PER_TICK, scenario.references, disturbances, "bad")


def test_an_unknown_fmi_version_is_refused(scenario: ScenarioFmu, tmp_path: Path) -> None:
    with pytest.raises(FmuBuildError, match="choose 2 or 3"):
        build_scenario_fmu(scenario, tmp_path / "s.fmu", 4)
    assert not (tmp_path / "s.fmu").exists()
