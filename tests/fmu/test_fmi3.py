"""The plant FMU in FMI 3.0: one model, two API layers, the same plant bit for bit.

The FMI 3.0 build runs the same model.c and instance.c as the FMI 2.0 one under
fmi3Functions.c, with a description generated from the FMI 2.0 table: FMPy validates and
simulates both, a formation flies the same on either to the last bit, and the FMI 3.0 layer
refuses what the FMI 2.0 one refuses, saying the same.
"""

from __future__ import annotations

import ctypes
import dataclasses
import math
import os
import subprocess
import sys
import zipfile
from collections.abc import Callable, Iterator
from pathlib import Path

import fmpy
import numpy as np
import pytest
from fmpy.fmi3 import FMU3Slave
from fmpy.validation import validate_fmu as fmpy_validate_fmu
from test_fmu_robustness import DT, HOVER
from test_fmu_robustness import _drive as drive

from fmu import build
from fmu.build import FmuBuildError, build_fmu, ensure_fmu, fmu_sources_dir, variables_header
from fmu.fmi_api import Fmi2Api, Fmi3Api
from fmu.info import describe_fmu
from fmu.plant import INPUT_NAMES, PlantError, QuadrotorPlant
from fmu.validation import validate_fmu


@pytest.fixture(scope="module")
def fmu3_path(fmu_cache: Path) -> Path:
    """The FMI 3.0 FMU built (once) from the current sources."""
    return build_fmu(cache_dir=fmu_cache, fmi_version=3)


@pytest.fixture
def make_both(fmu_path: Path, fmu3_path: Path) -> Iterator[Callable[..., tuple[QuadrotorPlant,
                                                                              QuadrotorPlant]]]:
    """Factory of a pair of plants (FMI 2.0, FMI 3.0) made alike; all closed at teardown."""
    plants: list[QuadrotorPlant] = []

    def factory(**kwargs: object) -> tuple[QuadrotorPlant, QuadrotorPlant]:
        pair = (QuadrotorPlant(fmu_path, **kwargs),  # type: ignore[arg-type]
                QuadrotorPlant(fmu3_path, **kwargs))  # type: ignore[arg-type]
        plants.extend(pair)
        return pair

    yield factory
    for plant in plants:
        plant.close()


def as_fmi2(message: str) -> str:
    """An FMI 3.0 layer's message in the FMI 2.0 layer's words (its function names)."""
    for field in dataclasses.fields(Fmi3Api.names):
        message = message.replace(getattr(Fmi3Api.names, field.name),
                                  getattr(Fmi2Api.names, field.name))
    return message.replace("fmi3EnterInitializationMode", "fmi2EnterInitializationMode")


# ------------------------------------------------------------------ build and description


def test_fmpy_validates_both_fmus(fmu_path: Path, fmu3_path: Path) -> None:
    for path in (fmu_path, fmu3_path):
        assert fmpy_validate_fmu(str(path)) == [], path
        assert validate_fmu(path) == [], path  # ours too: FMPy's, the archive, a free fall
    versions = [fmpy.read_model_description(str(p)).fmiVersion for p in (fmu_path, fmu3_path)]
    assert versions == ["2.0", "3.0"]


def test_fmpy_simulates_the_fmi3_fmu_as_the_fmi2_one(fmu_path: Path, fmu3_path: Path) -> None:
    runs = [fmpy.simulate_fmu(str(p), fmi_type="CoSimulation", stop_time=1.0,
                              output_interval=0.01, start_values={"z0": 2.0, "thrust": 3.0},
                              output=["z", "vz"]) for p in (fmu_path, fmu3_path)]
    fmi2, fmi3 = runs
    assert len(fmi3) == 101
    acceleration = 3.0 / 0.65 - 9.81
    assert fmi3["z"][-1] == pytest.approx(2.0 + acceleration / 2, abs=1e-9)
    assert fmi3["vz"][-1] == pytest.approx(acceleration, abs=1e-9)
    for name in ("time", "z", "vz"):
        assert np.array_equal(fmi2[name], fmi3[name]), name


def test_the_fmi3_description_is_the_fmi2_table(fmu_path: Path, fmu3_path: Path) -> None:
    md2 = fmpy.read_model_description(str(fmu_path))
    md3 = fmpy.read_model_description(str(fmu3_path))
    assert md3.instantiationToken == md2.guid
    time, *table = md3.modelVariables
    assert (time.name, time.causality, time.valueReference) == ("time", "independent", 34)
    assert [v.type for v in table] == ["Float64"] * 34
    rows2 = describe_fmu(fmu_path)
    rows3 = [r for r in describe_fmu(fmu3_path) if r["causality"] != "independent"]
    assert rows3 == rows2  # names, value references, causality, variability, unit, start, text
    cs2, cs3 = md2.coSimulation, md3.coSimulation
    for flag in ("canHandleVariableCommunicationStepSize", "canGetAndSetFMUstate",
                 "canSerializeFMUstate", "modelIdentifier"):
        assert getattr(cs3, flag) == getattr(cs2, flag), flag
    assert md3.defaultExperiment.stepSize == md2.defaultExperiment.stepSize == "0.01"
    assert [u.name for u in md3.unitDefinitions] == [u.name for u in md2.unitDefinitions]
    outputs = [u.variable.name for u in md3.outputs]
    assert outputs == [v.name for v in table if v.causality == "output"]
    initial = {u.variable.name: [d.name for d in u.dependencies] for u in md3.initialUnknowns}
    assert initial["x"] == ["x0"] and initial["z"] == ["z0"] and initial["vx"] == []
    # one header for both: the FMI 3.0 description generates the FMI 2.0 table's
    assert variables_header(fmu3_path) == variables_header(fmu_sources_dir()
                                                           / "modelDescription.xml")


def test_fmi3_archive_layout(fmu3_path: Path) -> None:
    with zipfile.ZipFile(fmu3_path) as zf:
        names = set(zf.namelist())
        build_description = zf.read("sources/buildDescription.xml").decode()
    assert f"binaries/{fmpy.platform_tuple}/Quadrotor{fmpy.sharedLibraryExtension}" in names
    for source in ("model.c", "model.h", "instance.c", "instance.h", "fmi3Functions.c",
                   "variables.h", "fmi3Functions.h", "fmi3FunctionTypes.h",
                   "fmi3PlatformTypes.h", "buildDescription.xml"):
        assert f"sources/{source}" in names, source
    assert "sources/fmi2Functions.c" not in names
    assert build_description.count("<SourceFile ") == 3 and "fmi3Functions.c" in build_description
    shared = fmu_sources_dir()
    for glue in ("fmi3Functions.c", "instance.c"):  # the GUID and VRs come from variables.h
        text = (shared / glue).read_text()
        assert "58305f09" not in text and "#define NVR" not in text


def test_all_fmi3_functions_are_exported(fmu3_path: Path, tmp_path: Path) -> None:
    with zipfile.ZipFile(fmu3_path) as zf:
        lib = Path(zf.extract(build.binary_path(3), tmp_path))
    dll = ctypes.CDLL(str(lib))
    header = (build.fmi_headers_dir() / "fmi3Functions.h").read_text()
    names = sorted({line.split()[-1].rstrip(";") for line in header.splitlines()
                    if line.strip().startswith("FMI3_Export")})
    assert len(names) == 75
    missing = [name for name in names if not hasattr(dll, name)]
    assert missing == []
    assert not hasattr(dll, "qr_do_step")  # the shared instance is not exported


def test_versions_are_cached_apart(fmu_path: Path, fmu3_path: Path, fmu_cache: Path,
                                   monkeypatch: pytest.MonkeyPatch) -> None:
    assert fmu_path != fmu3_path and fmu_path.parent != fmu3_path.parent
    assert fmu3_path == fmu_cache / "fmu" / build.source_hash(3) / "Quadrotor.fmu"
    assert build.source_hash(3) != build.source_hash(2) == build.source_hash()

    def no_compile(*_args: object) -> None:
        raise AssertionError("rebuilt although cached")

    monkeypatch.setattr(build, "_compile", no_compile)
    monkeypatch.setenv("FORMATION_SIL_CACHE", str(fmu_cache))
    assert ensure_fmu(fmi_version=3) == fmu3_path
    assert ensure_fmu() == fmu_path
    with pytest.raises(FmuBuildError, match="FMI version 4 is not built"):
        build_fmu(cache_dir=fmu_cache, fmi_version=4)


def test_sil_fmu_build_fmi3_prints_the_path_last(fmu3_path: Path, fmu_cache: Path) -> None:
    sil = Path(sys.executable).with_name("sil")
    env = {**os.environ, "FORMATION_SIL_CACHE": str(fmu_cache)}
    built = subprocess.run([str(sil), "fmu", "build", "--fmi", "3"], capture_output=True,
                           text=True, env=env, timeout=120, check=False)
    assert built.returncode == 0, built.stderr
    assert Path(built.stdout.strip().splitlines()[-1]) == fmu3_path
    valid = subprocess.run([str(sil), "fmu", "validate", "--fmi", "3"], capture_output=True,
                           text=True, env=env, timeout=120, check=False)
    assert valid.returncode == 0, valid.stdout + valid.stderr
    assert valid.stdout.strip() == f"{fmu3_path}: valid"
    both = subprocess.run([str(sil), "fmu", "validate", str(fmu3_path), "--fmi", "3"],
                          capture_output=True, text=True, env=env, timeout=120, check=False)
    assert both.returncode == 2 and "not both" in both.stderr


# ------------------------------------------------------------------ the same plant


def test_a_formation_flies_the_same_on_both(fmu_path: Path, fmu3_path: Path) -> None:
    from controller.tunings import get_tuning
    from sil.experiment.scenario_files import load_case
    from sil.simulation.closed_loop import fly_in_process

    scenario, tuning = load_case(2), get_tuning("default")
    flights = [fly_in_process(scenario, tuning, 3, "impc", fmu_path=path, duration_s=6.0)
               for path in (fmu_path, fmu3_path)]
    fmi2, fmi3 = flights
    assert fmi2.completed and fmi3.completed and len(fmi2.time_s) == 120  # the TS at 20 Hz
    arrays = [f.name for f in dataclasses.fields(fmi2)
              if isinstance(getattr(fmi2, f.name), np.ndarray)]
    assert {"time_s", "states", "references", "targets", "peak_inputs", "state_peaks"} <= set(
        arrays)
    for name in arrays:
        assert np.array_equal(getattr(fmi2, name), getattr(fmi3, name)), name
    def untimed(flight: object) -> list[list[object]]:  # qp_time_s is the wall clock's
        return [[dataclasses.replace(d, qp_time_s=0.0) for d in tick]
                for tick in flight.diagnostics]  # type: ignore[attr-defined]

    assert untimed(fmi2) == untimed(fmi3)
    assert fmi2.crashed == fmi3.crashed and fmi2.attitude_qp_failures == fmi3.attitude_qp_failures


def test_snapshot_restore_on_fmi3(make_both: Callable[..., tuple[QuadrotorPlant,
                                                                 QuadrotorPlant]]) -> None:
    fmi2, fmi3 = make_both(parameters={"z0": 3.0})
    assert (fmi2.fmi_version, fmi3.fmi_version) == (2, 3)
    for plant in (fmi2, fmi3):
        plant.bind_inputs(INPUT_NAMES).set([HOVER, 0, 0, 0, 30.0, 0.01, 0, 0, 0.02, 0, 0])
        drive(plant, 100)
    blob = fmi3.snapshot()
    assert blob == fmi2.snapshot()  # one instance.c: the same state, serialized alike
    t_snap = fmi3.time
    first = drive(fmi3, 200, start=100)
    fmi3.restore(blob)
    assert fmi3.time == t_snap
    assert np.array_equal(drive(fmi3, 200, start=100), first)
    _, other = make_both(name="uav2")
    other.restore(blob)  # a state can be moved to another instance
    assert np.array_equal(drive(other, 200, start=100), first)
    fmi2.restore(blob)  # an FMI 3.0 state restores an FMI 2.0 instance: they are one
    assert np.array_equal(drive(fmi2, 200, start=100), first)
    with pytest.raises(PlantError, match="fmi3DeserializeFMUState"):
        fmi3.restore(b"not a state")
    damaged = bytearray(blob)
    damaged[0] ^= 0xFF
    with pytest.raises(PlantError, match="not a serialized state"):
        fmi3.restore(bytes(damaged))


# ------------------------------------------------------------------ the same refusals


@pytest.mark.parametrize(("name", "value"), [
    ("mass", 0.0), ("mass", math.nan), ("Ixx", 0.0), ("Jr", -1e-6), ("arm_length", -0.2),
    ("g", -9.81), ("h_internal", 0.0), ("z0", math.inf),
])
def test_bad_parameters_are_refused_alike(fmu_path: Path, fmu3_path: Path, name: str,
                                          value: float) -> None:
    errors = []
    for path in (fmu_path, fmu3_path):
        with pytest.raises(PlantError, match=r"ExitInitializationMode failed .* status ERROR"
                           ) as error:
            QuadrotorPlant(path, parameters={name: value})
        errors.append(str(error.value))
    assert rf"Invalid parameter {name} = " in errors[1]
    assert errors[1].startswith("fmi3ExitInitializationMode failed")
    assert as_fmi2(errors[1]) == errors[0]


def _fault(plant: QuadrotorPlant, fault: str) -> None:
    """Provoke one refusal (each raises PlantError)."""
    if fault == "nan input":
        plant.bind_inputs(["dist_pitch"]).set([math.nan])
        plant.step(DT)
    elif fault == "overflow":
        plant.bind_inputs(["thrust"]).set([1e308])
        plant.step(DT)
    elif fault == "negative step":
        plant.step(-DT)
    elif fault == "h_internal > step":
        plant.step(5e-4)
    elif fault == "output set":
        port = plant.bind_inputs(["thrust"])
        port._vrs[0] = plant.value_reference("z")
        port.set([1.0])
    elif fault == "parameter after initialization":
        port = plant.bind_inputs(["thrust"])
        port._vrs[0] = plant.value_reference("mass")
        port.set([1.0])
    elif fault == "unknown value reference":
        port = plant.bind_inputs(["thrust"])
        port._vrs[0] = 99
        port.set([1.0])


@pytest.mark.parametrize("fault", ["nan input", "overflow", "negative step", "h_internal > step",
                                   "output set", "parameter after initialization",
                                   "unknown value reference"])
def test_faults_are_refused_alike(make_both: Callable[..., tuple[QuadrotorPlant,
                                                                 QuadrotorPlant]],
                                  fault: str) -> None:
    pair = make_both(parameters={"z0": 1.0})
    errors, states = [], []
    for plant in pair:
        drive(plant, 5)
        before = plant.read_outputs()
        with pytest.raises(PlantError, match="status ERROR") as error:
            _fault(plant, fault)
        errors.append(str(error.value))
        assert np.array_equal(plant.read_outputs(), before)  # the state is unchanged
        states.append(before)
    assert as_fmi2(errors[1]) == errors[0], errors
    assert np.array_equal(states[0], states[1])


# ------------------------------------------------------------------ the FMI 3.0 layer itself


@pytest.fixture
def fmi3_slave(fmu3_path: Path, tmp_path: Path) -> Iterator[tuple[FMU3Slave, list[str]]]:
    """FMPy's own FMI 3.0 slave of the FMU, and the messages its logger received."""
    directory = fmpy.extract(str(fmu3_path), str(tmp_path / "unzipped"))
    md = fmpy.read_model_description(directory)
    slave = FMU3Slave(guid=md.guid, unzipDirectory=directory,
                      modelIdentifier=md.coSimulation.modelIdentifier, instanceName="raw")
    messages: list[str] = []

    def log(_env: object, status: int, _category: bytes, message: bytes) -> None:
        messages.append(f"{status} {message.decode()}")

    slave.log_messages = log  # type: ignore[attr-defined]
    yield slave, messages
    slave.freeLibrary()


def test_the_fmi3_layer_refuses_what_it_does_not_do(fmi3_slave: tuple[FMU3Slave,
                                                                      list[str]]) -> None:
    slave, messages = fmi3_slave
    log = slave.log_messages  # type: ignore[attr-defined]
    with pytest.raises(Exception, match="Failed to instantiate"):
        slave.instantiate(eventModeUsed=True, logMessage=log)
    assert messages.pop() == ("3 fmi3InstantiateCoSimulation: eventModeUsed, but this FMU has "
                              "no Event Mode (hasEventMode=false).")
    slave.guid = "{00000000-0000-0000-0000-000000000000}"
    with pytest.raises(Exception, match="Failed to instantiate"):
        slave.instantiate(logMessage=log)
    assert messages.pop().startswith("3 fmi3InstantiateCoSimulation: instantiationToken does "
                                     "not match {58305f09")


def test_the_fmi3_layer_serves_time_and_scalars(fmi3_slave: tuple[FMU3Slave,
                                                                  list[str]]) -> None:
    slave, messages = fmi3_slave
    slave.instantiate(logMessage=slave.log_messages)  # type: ignore[attr-defined]
    try:
        slave.enterInitializationMode(startTime=1.5)
        slave.setFloat64([32], [4.0])  # z0
        slave.exitInitializationMode()
        assert slave.getFloat64([34, 2]) == [1.5, 4.0]  # time, z
        event, terminate, early, last = slave.doStep(1.5, 0.25)
        assert (event, terminate, early, last) == (False, False, False, 1.75)
        assert slave.getFloat64([34]) == [1.75]
        with pytest.raises(Exception, match="fmi3SetFloat64"):
            slave.setFloat64([34], [0.0])
        assert messages.pop() == ("3 fmi3SetFloat64: time is the independent variable and "
                                  "cannot be set.")
        values = (ctypes.c_double * 2)()
        vrs = (ctypes.c_uint * 2)(0, 1)
        status = slave._functions["fmi3GetFloat64"](slave.component, vrs, 2, values, 3)
        assert status == 3 and "nValues = 3, expected nValueReferences = 2" in messages.pop()
        with pytest.raises(Exception, match="fmi3EnterStepMode"):
            slave.enterStepMode()
        assert messages.pop() == "3 fmi3EnterStepMode is not supported: hasEventMode=false."
        slave.terminate()
    finally:
        slave.fmi3FreeInstance(slave.component)  # the fixture unloads the library
