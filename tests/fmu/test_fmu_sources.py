"""An FMU's ``sources/`` alone rebuild it: the plant's (both FMI versions) and the scenario's
(an FMU on the shared instance), the headers of ``fmu/fmi_common`` that their layers share
included.

- every header of ``fmu/fmi_common`` a version's layers include is shipped under ``sources/``;
- the translation units of ``sources/buildDescription.xml``, compiled from the extracted
  ``sources/`` with nothing else on the include path, export every function of the version's
  standard header;
- the rebuilt plant flies bit for bit as the shipped binary does.
"""

from __future__ import annotations

import ctypes
import re
import shutil
import zipfile
from pathlib import Path

import fmpy
import numpy as np
import pytest

from fmu.build import (
    COMMON_HEADERS,
    binary_path,
    build_fmu,
    compile_library,
    fmi_common_dir,
    fmi_headers_dir,
)
from fmu.scenario_fmu import ScenarioFmu, build_scenario_fmu

#: What an importer needs besides the sources: C99, a shared library, libm.
_REBUILD_FLAGS = ("-std=c99", "-O2", "-fPIC", "-shared", "-Wall", "-Werror")
_INPUTS = {"thrust": 10.3, "torque_roll": 0.01, "torque_pitch": -0.02, "torque_yaw": 0.003,
           "dist_x": 0.1, "dist_z": -0.05}


def _rebuild(fmu: Path, directory: Path, fmi_version: int) -> Path:
    """Unzip ``fmu`` into ``directory``, compile its ``sources/`` into a library of its own."""
    with zipfile.ZipFile(fmu) as archive:
        archive.extractall(directory)
    sources = directory / "sources"
    for name in COMMON_HEADERS[fmi_version]:
        assert (sources / name).read_bytes() == (fmi_common_dir() / name).read_bytes(), name
    units = re.findall(r'<SourceFile name="([^"]+)"/>',
                       (sources / "buildDescription.xml").read_text())
    assert units and all((sources / unit).is_file() for unit in units)
    library = directory / f"rebuilt{fmpy.sharedLibraryExtension}"
    compile_library(sources, library, tuple(units), cflags=_REBUILD_FLAGS, libs=("-lm",))
    return library


def _standard_functions(fmi_version: int) -> list[str]:
    header = (fmi_headers_dir() / f"fmi{fmi_version}Functions.h").read_text()
    return sorted({line.split()[-1].rstrip(";") for line in header.splitlines()
                   if line.strip().startswith(f"FMI{fmi_version}_Export")})


def _fly(directory: Path) -> np.ndarray:
    """The plant's states over 1 s of held, non-zero inputs, as FMPy runs the unzipped FMU."""
    return fmpy.simulate_fmu(str(directory), stop_time=1.0, output_interval=0.01,
                             start_values=_INPUTS,
                             output=["x", "y", "z", "vx", "vy", "vz", "phi", "theta", "psi"])


@pytest.mark.parametrize("fmi_version", [2, 3])
def test_the_plant_rebuilds_from_its_sources(fmu_cache: Path, tmp_path: Path,
                                             fmi_version: int) -> None:
    fmu = build_fmu(cache_dir=fmu_cache, fmi_version=fmi_version)
    directory = tmp_path / "unzipped"
    library = _rebuild(fmu, directory, fmi_version)
    functions = _standard_functions(fmi_version)
    assert len(functions) == (44 if fmi_version == 2 else 75)
    dll = ctypes.CDLL(str(library))
    assert [name for name in functions if not hasattr(dll, name)] == []
    shipped = _fly(directory)
    # a copy with the rebuilt library in place of the shipped one (new files: nothing that is
    # loaded already is loaded again)
    copy = tmp_path / "rebuilt-fmu"
    shutil.copytree(directory, copy)
    (copy / binary_path(fmi_version)).write_bytes(library.read_bytes())
    rebuilt = _fly(copy)
    assert len(shipped) == 101 and abs(shipped["phi"][-1]) > 1e-3  # the inputs moved it
    assert shipped.tobytes() == rebuilt.tobytes()


@pytest.mark.parametrize("fmi_version", [2, 3])
def test_an_fmu_on_the_shared_instance_rebuilds_from_its_sources(tmp_path: Path,
                                                                 fmi_version: int) -> None:
    rng = np.random.default_rng(26)
    scenario = ScenarioFmu(0.01, 5, rng.normal(size=(1, 6, 7)), rng.normal(size=(1, 26, 6)),
                           "a rebuilt scenario")
    fmu = build_scenario_fmu(scenario, tmp_path / "scenario.fmu", fmi_version)
    library = _rebuild(fmu, tmp_path / "unzipped", fmi_version)
    dll = ctypes.CDLL(str(library))
    assert [name for name in _standard_functions(fmi_version) if not hasattr(dll, name)] == []
