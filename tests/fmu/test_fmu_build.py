"""Building, caching, packaging, validation and description of the Quadrotor FMU."""

from __future__ import annotations

import re
import threading
import zipfile
from pathlib import Path

import fmpy
import numpy as np
import pytest
from fmpy.validation import validate_fmu as fmpy_validate_fmu

from fmu import build
from fmu.build import FmuBuildError, build_fmu, cache_root, fmu_sources_dir, source_hash
from fmu.info import describe_fmu
from fmu.plant import INPUT_NAMES, OUTPUT_NAMES, PARAMETER_NAMES, QuadrotorPlant
from fmu.validation import validate_fmu


def test_validation_reports_no_problem(fmu_path: Path) -> None:
    assert fmpy_validate_fmu(str(fmu_path)) == []
    assert validate_fmu(fmu_path) == []


def test_validation_reports_problems(tmp_path: Path) -> None:
    assert validate_fmu(tmp_path / "missing.fmu")
    bogus = tmp_path / "bogus.fmu"
    bogus.write_bytes(b"not a zip")
    assert validate_fmu(bogus)


def test_source_fmu_layout(fmu_path: Path) -> None:
    with zipfile.ZipFile(fmu_path) as zf:
        names = set(zf.namelist())
    assert "modelDescription.xml" in names
    assert f"binaries/{fmpy.platform}/Quadrotor{fmpy.sharedLibraryExtension}" in names
    assert "binaries/linux64/Quadrotor.so" in names or fmpy.platform != "linux64"
    for source in (
        "model.c",
        "model.h",
        "fmi2Functions.c",
        "variables.h",
        "buildDescription.xml",
        "fmi2Functions.h",
        "fmi2FunctionTypes.h",
        "fmi2TypesPlatform.h",
    ):
        assert f"sources/{source}" in names
    md = fmpy.read_model_description(str(fmu_path))
    assert md.coSimulation.modelIdentifier == "Quadrotor"
    assert md.coSimulation.canHandleVariableCommunicationStepSize
    assert md.coSimulation.canGetAndSetFMUstate
    assert md.coSimulation.canSerializeFMUstate
    assert float(md.defaultExperiment.stepSize) == 0.01


def test_guid_and_value_references_come_from_the_description(fmu_path: Path) -> None:
    """The C sources carry no value reference or GUID of their own: the shipped header has
    them, generated from the shipped modelDescription.xml."""
    md = fmpy.read_model_description(str(fmu_path))
    with zipfile.ZipFile(fmu_path) as zf:
        header = zf.read("sources/variables.h").decode()
    assert f'#define QR_GUID "{md.guid}"' in header
    for v in md.modelVariables:
        assert re.search(rf"^    VR_{v.name.upper()} = +{v.valueReference}, ", header, re.M)
    assert "#define VR_INPUT0 12u" in header and "#define NVR 34u" in header
    glue = (fmu_sources_dir() / "fmi2Functions.c").read_text()
    assert md.guid not in glue and not re.search(r"#define (VR_\w+|NVR) \d", glue)
    assert not (fmu_sources_dir() / "variables.h").exists()  # generated, never checked in


def test_all_fmi2_functions_are_exported(fmu_path: Path, tmp_path: Path) -> None:
    import ctypes

    with zipfile.ZipFile(fmu_path) as zf:
        lib = Path(
            zf.extract(f"binaries/{fmpy.platform}/Quadrotor{fmpy.sharedLibraryExtension}", tmp_path)
        )
    dll = ctypes.CDLL(str(lib))
    header = (build.fmi_headers_dir() / "fmi2Functions.h").read_text()
    names = sorted(
        {
            line.split()[-1].rstrip(";")
            for line in header.splitlines()
            if line.strip().startswith("FMI2_Export")
        }
    )
    assert len(names) == 44
    for name in names:
        assert hasattr(dll, name), name


def test_build_cache_returns_same_path_without_rebuild(
    fmu_path: Path, fmu_cache: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    mtime = fmu_path.stat().st_mtime_ns

    def no_compile(*_args: object) -> None:
        raise AssertionError("rebuilt although cached")

    monkeypatch.setattr(build, "_compile", no_compile)
    assert build_fmu(cache_dir=fmu_cache) == fmu_path
    assert fmu_path.stat().st_mtime_ns == mtime
    assert fmu_path == fmu_cache / "fmu" / source_hash() / "Quadrotor.fmu"
    monkeypatch.setenv("FORMATION_SIL_CACHE", str(fmu_cache))
    assert build.ensure_fmu() == fmu_path


def test_cache_root_resolution(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.setenv("FORMATION_SIL_CACHE", str(tmp_path))
    assert cache_root() == tmp_path
    assert cache_root(tmp_path / "x") == tmp_path / "x"
    monkeypatch.delenv("FORMATION_SIL_CACHE")
    assert cache_root() == Path.home() / ".cache" / "formation-sil"


def test_source_hash_is_stable() -> None:
    h = source_hash()
    assert h == source_hash()
    assert len(h) == 16 and int(h, 16) >= 0


def test_concurrent_forced_builds(tmp_path: Path) -> None:
    results: list[Path] = []
    errors: list[BaseException] = []

    def worker() -> None:
        try:
            results.append(build_fmu(force=True, cache_dir=tmp_path))
        except BaseException as exc:  # collected and asserted below
            errors.append(exc)

    threads = [threading.Thread(target=worker) for _ in range(2)]
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    assert not errors
    assert len(set(results)) == 1
    assert validate_fmu(results[0], simulate=False) == []
    leftovers = [p for p in results[0].parent.iterdir() if p.name != "Quadrotor.fmu"]
    assert leftovers == []


def test_missing_compiler(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.setenv("CC", "definitely-not-a-c-compiler-xyz")
    with pytest.raises(FmuBuildError, match="not found"):
        build_fmu(cache_dir=tmp_path)


def test_compiler_error_carries_stderr(monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    monkeypatch.setattr(
        build,
        "CFLAGS",
        (*build.CFLAGS, "-DQR_SYNTAX_ERROR", "-include", "/nonexistent/header-xyz.h"),
    )
    with pytest.raises(FmuBuildError, match=r"header-xyz\.h") as excinfo:
        build_fmu(cache_dir=tmp_path)
    assert "Compiling the FMU failed" in str(excinfo.value)
    assert not list(tmp_path.rglob("*.fmu"))  # nothing half-written is left behind


def test_describe_fmu_round_trip(fmu_path: Path) -> None:
    rows = describe_fmu(fmu_path)
    by_causality = {
        c: [r["name"] for r in rows if r["causality"] == c]
        for c in ("input", "output", "parameter")
    }
    assert tuple(by_causality["input"]) == INPUT_NAMES
    assert tuple(by_causality["output"]) == OUTPUT_NAMES
    assert tuple(by_causality["parameter"]) == PARAMETER_NAMES
    assert len(rows) == len(INPUT_NAMES) + len(OUTPUT_NAMES) + len(PARAMETER_NAMES)
    units = {r["name"]: r["unit"] for r in rows}
    assert units["thrust"] == "N" and units["torque_yaw"] == "N.m" and units["Ixx"] == "kg.m2"
    assert units["dist_roll"] == "rad/s2" and units["dist_x"] == "m/s2" and units["psi"] == "rad"
    starts = {r["name"]: r["start"] for r in rows if r["causality"] == "parameter"}
    assert starts == {
        "mass": 0.65,
        "arm_length": 0.23,
        "Ixx": 7.5e-3,
        "Iyy": 7.5e-3,
        "Izz": 1.3e-2,
        "Jr": 6e-5,
        "g": 9.81,
        "x0": 0.0,
        "y0": 0.0,
        "z0": 0.0,
        "h_internal": 1e-3,
    }
    assert all(r["start"] == 0.0 for r in rows if r["causality"] == "input")
    assert all(r["variability"] == "fixed" for r in rows if r["causality"] == "parameter")
    assert all(r["description"] for r in rows)

    # value references from the description address the same variables in the binary
    with QuadrotorPlant(fmu_path) as plant:
        for r in rows:
            assert plant.value_reference(r["name"]) == r["value_reference"]
        values = np.arange(1.0, len(INPUT_NAMES) + 1)
        plant.bind_inputs(INPUT_NAMES).set(values)
        np.testing.assert_array_equal(plant.get(INPUT_NAMES), values)
        np.testing.assert_array_equal(
            plant.get(PARAMETER_NAMES), [starts[n] for n in PARAMETER_NAMES]
        )
