"""Validation of the built Quadrotor FMU, FMI 2.0 or FMI 3.0."""

from __future__ import annotations

import math
import zipfile
from pathlib import Path

import fmpy
from fmpy.model_description import read_build_description
from fmpy.validation import validate_fmu as fmpy_validate_fmu

from fmu.build import (
    MODEL_IDENTIFIER,
    VARIABLES_HEADER,
    FmuBuildError,
    binary_path,
    variables_header,
)
from fmu.plant import INPUT_NAMES, OUTPUT_NAMES, PARAMETER_NAMES

__all__ = ["validate_fmu"]

_EXPECTED_CAUSALITY = (
    [(n, "input") for n in INPUT_NAMES]
    + [(n, "output") for n in OUTPUT_NAMES]
    + [(n, "parameter") for n in PARAMETER_NAMES]
)
_CAPABILITIES = (
    "canHandleVariableCommunicationStepSize",
    "canGetAndSetFMUstate",  # FMPy's name of FMI 3.0's canGetAndSetFMUState too
    "canSerializeFMUstate",
)
#: The fmiVersion of each build, and its version number.
_VERSIONS = {"2.0": 2, "3.0": 3}


def _fmi_version(path: Path) -> int | None:
    """2 or 3 from the FMU's modelDescription.xml; None if it is neither (or unreadable)."""
    try:
        return _VERSIONS.get(fmpy.read_model_description(str(path), validate=False).fmiVersion)
    except Exception:  # FMPy raises what its XML parser raises; reported by its validation
        return None


def _check_archive(path: Path, fmi_version: int) -> list[str]:
    problems: list[str] = []
    with zipfile.ZipFile(path) as zf:
        names = set(zf.namelist())
    for required in ("modelDescription.xml", binary_path(fmi_version),
                     "sources/buildDescription.xml", f"sources/{VARIABLES_HEADER}"):
        if required not in names:
            problems.append(f"{required} is missing from the FMU archive")
    return problems


def _check_description(path: Path) -> list[str]:
    problems: list[str] = []
    md = fmpy.read_model_description(str(path), validate=False)
    cs = md.coSimulation
    if cs is None:
        return [*problems, "the FMU does not support Co-Simulation"]
    if cs.modelIdentifier != MODEL_IDENTIFIER:
        problems.append(f"modelIdentifier is {cs.modelIdentifier!r}, expected {MODEL_IDENTIFIER!r}")
    for flag in _CAPABILITIES:
        if not getattr(cs, flag, False):
            problems.append(f"capability {flag} is not set")
    with zipfile.ZipFile(path) as zf:
        names = set(zf.namelist())
    sources = [
        f for bc in md.buildConfigurations for fs in bc.sourceFileSets for f in fs.sourceFiles
    ]
    if not sources:
        problems.append("the FMU lists no source files")
    for source in sources:
        if f"sources/{source}" not in names:
            problems.append(f"source file {source} listed by the FMU is missing")
    problems += _check_variables_header(path)
    variables = {v.name: v for v in md.modelVariables}
    for name, causality in _EXPECTED_CAUSALITY:
        v = variables.get(name)
        if v is None:
            problems.append(f"variable {name!r} is missing")
        elif v.causality != causality:
            problems.append(
                f"variable {name!r} has causality {v.causality!r}, expected {causality!r}"
            )
    try:
        configs = read_build_description(str(path), validate=True)
        if not configs or configs[0].modelIdentifier != MODEL_IDENTIFIER:
            problems.append("sources/buildDescription.xml has no configuration for Quadrotor")
    except Exception as exc:  # report any failure as a problem
        problems.append(f"sources/buildDescription.xml is invalid: {exc}")
    return problems


def _check_variables_header(path: Path) -> list[str]:
    """The shipped variables.h is the one the shipped modelDescription.xml generates."""
    try:
        expected = variables_header(path)
    except FmuBuildError as exc:
        return [str(exc)]
    with zipfile.ZipFile(path) as zf:
        shipped = zf.read(f"sources/{VARIABLES_HEADER}").decode()
    if shipped != expected:
        return [f"sources/{VARIABLES_HEADER} is not the one modelDescription.xml generates"]
    return []


def _check_simulation(path: Path) -> list[str]:
    """Load the binary and run a 1 s free fall through FMPy's own simulator."""
    try:
        result = fmpy.simulate_fmu(
            str(path),
            fmi_type="CoSimulation",
            stop_time=1.0,
            output_interval=0.01,
            output=["z", "vz"],
        )
    except Exception as exc:  # report any failure as a problem
        return [f"simulate_fmu failed: {exc}"]
    z, vz = float(result["z"][-1]), float(result["vz"][-1])
    g = 9.81
    if not (math.isclose(z, -g / 2, abs_tol=1e-9) and math.isclose(vz, -g, abs_tol=1e-9)):
        return [f"free fall check failed: z(1)={z!r}, vz(1)={vz!r}, expected {-g / 2}, {-g}"]
    return []


def validate_fmu(path: Path | str, simulate: bool = True) -> list[str]:
    """Validate the Quadrotor FMU, FMI 2.0 or FMI 3.0 (its ``fmiVersion`` says which).

    Runs FMPy's validation (schema, variable names, ModelStructure, units, start values),
    checks the archive layout, capabilities, variable names and causalities, that the shipped
    ``sources/variables.h`` is the one its ``modelDescription.xml`` generates (for FMI 3.0:
    that the generated description holds the same table), the ``buildDescription.xml``, and
    (optionally) that the binary loads and a 1 s free fall simulated with
    :func:`fmpy.simulate_fmu` matches ``-g t**2 / 2``.

    Parameters
    ----------
    path
        Path of the ``.fmu`` file.
    simulate
        Also load the binary and run the short simulation.

    Returns
    -------
    list of str
        The problems found; empty if the FMU is valid.
    """
    path = Path(path)
    if not path.is_file():
        return [f"FMU file not found: {path}"]
    try:
        with zipfile.ZipFile(path) as zf:
            bad = zf.testzip()
    except zipfile.BadZipFile as exc:
        return [f"not a valid ZIP archive: {exc}"]
    if bad is not None:
        return [f"corrupt entry in FMU archive: {bad}"]
    problems = list(fmpy_validate_fmu(str(path)))
    fmi_version = _fmi_version(path)
    if fmi_version is None:
        return [*problems, "not an FMI 2.0 or 3.0 FMU (fmiVersion)"]
    problems += _check_archive(path, fmi_version)
    if problems:
        return problems
    problems += _check_description(path)
    if simulate and not problems:
        problems += _check_simulation(path)
    return problems
