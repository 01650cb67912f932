"""Package a model on the shared FMU instance as a co-simulation FMU (FMI 2.0 or 3.0).

The shared instance (``fmu/fmi_instance``: ``instance.c`` knowing no FMI version and no model,
under the two thin API layers ``fmi2Functions.c`` and ``fmi3Functions.c``) holds a flat array
of doubles by value reference, the state machine, the get/set checks, the fixed communication
step ``T_R``, the FMU state and its serialized form, and the log messages; a model fills the
hooks of ``model_hooks.h`` (its state, period, instantiation check, reset, step and relink after
a restore).  The formation controller (:mod:`fmu.controller_fmu`) and the scenario
(:mod:`fmu.scenario_fmu`) are two such models.

What a model hands over is an :class:`InstanceFmu`: its variables as one table, from which the
``modelDescription.xml`` of either version (:func:`model_description`) and the C header
``variables.h`` (:func:`variables_header`) are written, so the two never disagree; its C files;
its flags.  :func:`build_instance_fmu` compiles and zips it with the machine's compiler and the
plant's archive helpers (:mod:`fmu.build`).
"""

from __future__ import annotations

import hashlib
import tempfile
import uuid
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

from fmu.build import (
    API_SOURCES,
    COMMON_HEADERS,
    FMI_HEADERS,
    VARIABLES_HEADER,
    FmuBuildError,
    binary_path,
    compile_library,
    fmi_common_dir,
    fmi_headers_dir,
    source_build_description,
    write_fmu_archive,
)
from fmu.fmi3_description import TIME_NAME

__all__ = [
    "INSTANCE_FILES",
    "InstanceFmu",
    "Variable",
    "build_instance_fmu",
    "compiled_sources",
    "instance_guid",
    "instance_sources_dir",
    "model_description",
    "variables_header",
]

#: The shared instance's own files (``fmu/fmi_instance``), besides the API layers.
INSTANCE_FILES = ("instance.h", "model_hooks.h", "instance.c")
#: Added to a model's flags: a shared library, only the FMI functions exported.
_LIBRARY_FLAGS = ("-fPIC", "-shared", "-fvisibility=hidden", "-Wall", "-Wextra", "-Werror")
#: The units the models declare, in SI base units.
_UNITS = {"m": {"m": 1}, "m/s": {"m": 1, "s": -1}, "m/s2": {"m": 1, "s": -2},
          "rad": {"rad": 1}, "rad/s": {"rad": 1, "s": -1}, "rad/s2": {"rad": 1, "s": -2},
          "N": {"kg": 1, "m": 1, "s": -2}, "N.m": {"kg": 1, "m": 2, "s": -2}, "s": {"s": 1}}


@dataclass(frozen=True)
class Variable:
    """One scalar of an FMU on the shared instance.

    Attributes
    ----------
    name, causality, unit, description : str
        ``causality`` is ``"input"`` or ``"output"``; ``unit`` ``""`` for none.
    integer : bool
        An Integer (FMI 3.0: Int32) variable, else a Real (Float64).
    start : float
        Its start value (an input's, and an output's before the first step).
    """

    name: str
    causality: str
    unit: str
    description: str
    start: float
    integer: bool = False


@dataclass(frozen=True)
class InstanceFmu:
    """What an FMU on the shared instance is made of.

    Attributes
    ----------
    model_identifier, guid, description : str
        As the ``modelDescription.xml`` says them.
    generator : str
        The module that writes it (``fmu/controller_fmu.py``), for ``generationTool``.
    period_s : float
        ``T_R``: the fixed communication step (``ci_model_period`` returns the same).
    variables : tuple of Variable
        In value-reference order (0, 1, 2, ...).
    model_header, model_state : str
        The model's header that ``variables.h`` includes, and its state's C type
        (``CI_MODEL_STATE``).
    macros : tuple of (str, str)
        The model's own ``#define NAME VALUE`` of ``variables.h``.
    sources : dict of str to bytes
        The model's files (generated and hand-written, C and headers) by name, shipped under
        ``sources/``.
    units : tuple of str
        Which of them are translation units, compiled after ``instance.c``.
    cflags : tuple of str
        How the model's C must be compiled.
    log_categories : tuple of (str, str)
        The log categories the FMU uses, with what each carries.
    """

    model_identifier: str
    guid: str
    description: str
    generator: str
    period_s: float
    variables: tuple[Variable, ...]
    model_header: str
    model_state: str
    macros: tuple[tuple[str, str], ...]
    sources: dict[str, bytes]
    units: tuple[str, ...]
    cflags: tuple[str, ...]
    log_categories: tuple[tuple[str, str], ...]


def instance_sources_dir() -> Path:
    """The shared instance's directory, ``fmu/fmi_instance``."""
    return Path(__file__).resolve().parent / "fmi_instance"


def instance_guid(digest: hashlib._Hash) -> str:
    """A GUID of a model's ``digest`` (its generated C, variables, flags) and of the shared
    instance's files (``fmu/fmi_common``'s headers too): the same export gives the same GUID.

    Parameters
    ----------
    digest : hashlib._Hash
        A SHA-256 of what makes the model (updated here with the instance's files).

    Returns
    -------
    str
        ``{xxxxxxxx-...}``.
    """
    own, common = instance_sources_dir(), fmi_common_dir()
    for name in (*INSTANCE_FILES, *API_SOURCES.values()):
        digest.update(name.encode() + b"\0" + (own / name).read_bytes())
    for name in sorted({name for names in COMMON_HEADERS.values() for name in names}):
        digest.update(name.encode() + b"\0" + (common / name).read_bytes())
    return "{" + str(uuid.UUID(bytes=digest.digest()[:16], version=4)) + "}"


def compiled_sources(fmu: InstanceFmu, fmi_version: int) -> tuple[str, ...]:
    """The translation units of the FMU of ``fmi_version``: the instance, the model's, the
    version's layer."""
    return ("instance.c", *fmu.units, API_SOURCES[fmi_version])


def variables_header(fmu: InstanceFmu) -> str:
    """The C header ``variables.h`` that the instance and the model include.

    Parameters
    ----------
    fmu : InstanceFmu

    Returns
    -------
    str
        The model's header included; ``CI_GUID``, ``CI_NVR``, ``CI_VR_TIME`` (FMI 3.0's time,
        after the table), ``CI_MODEL_STATE`` and the model's macros; the tables ``kCiNames``,
        ``kCiKind`` (1: Integer), ``kCiOutput`` (1: an output, not settable) and
        ``kCiStart``.
    """
    variables = fmu.variables
    lines = [
        f"/* {VARIABLES_HEADER}: the variables of the FMU {fmu.model_identifier}, generated by",
        f" * {fmu.generator} with its modelDescription.xml (their one table). */",
        "#ifndef CI_VARIABLES_H",
        "#define CI_VARIABLES_H",
        "",
        f'#include "{fmu.model_header}"',
        "",
        f'#define CI_GUID "{fmu.guid}"',
        f"#define CI_NVR {len(variables)}u",
        "#define CI_VR_TIME CI_NVR /* time, the independent variable of FMI 3.0 */",
        f"#define CI_MODEL_STATE {fmu.model_state}",
        *(f"#define {name} {value}" for name, value in fmu.macros),
        "",
        "static const char *const kCiNames[CI_NVR] = {",
        *(f'    "{v.name}",' for v in variables),
        "};",
        "static const int kCiKind[CI_NVR] = {",
        *(f"    {int(v.integer)}, /* {v.name} */" for v in variables),
        "};",
        "static const int kCiOutput[CI_NVR] = {",
        *(f"    {int(v.causality == 'output')}, /* {v.name} */" for v in variables),
        "};",
        "static const double kCiStart[CI_NVR] = {",
        *(f"    {float(v.start)!r}, /* {v.name} */" for v in variables),
        "};",
        "",
        "#endif /* CI_VARIABLES_H */",
        "",
    ]
    return "\n".join(lines)


def _number(value: float) -> str:
    return repr(float(value)) if not float(value).is_integer() else str(int(value))


def _check_version(fmi_version: int) -> None:
    if fmi_version not in API_SOURCES:
        raise FmuBuildError(f"FMI version {fmi_version!r} is not built: choose 2 or 3")


def _co_simulation(root: ET.Element, fmu: InstanceFmu, v3: bool) -> None:
    cs = ET.SubElement(root, "CoSimulation", modelIdentifier=fmu.model_identifier)
    flags = {"needsExecutionTool": "false", "canHandleVariableCommunicationStepSize": "false",
             "canBeInstantiatedOnlyOncePerProcess": "false"}
    if v3:
        flags.update(canGetAndSetFMUState="true", canSerializeFMUState="true",
                     providesDirectionalDerivatives="false", hasEventMode="false",
                     providesIntermediateUpdate="false", mightReturnEarlyFromDoStep="false",
                     fixedInternalStepSize=repr(fmu.period_s))
    else:
        flags.update(canInterpolateInputs="false", maxOutputDerivativeOrder="0",
                     canRunAsynchronuously="false", canNotUseMemoryManagementFunctions="true",
                     canGetAndSetFMUstate="true", canSerializeFMUstate="true",
                     providesDirectionalDerivative="false")
    for name, value in flags.items():
        cs.set(name, value)
    if not v3:
        files = ET.SubElement(cs, "SourceFiles")
        for name in compiled_sources(fmu, 2):
            ET.SubElement(files, "File", name=name)


def _model_variables(root: ET.Element, fmu: InstanceFmu, v3: bool) -> None:
    table = ET.SubElement(root, "ModelVariables")
    if v3:
        ET.SubElement(table, "Float64", name=TIME_NAME, valueReference=str(len(fmu.variables)),
                      causality="independent", variability="continuous", unit="s",
                      description="Simulation time")
    for vr, v in enumerate(fmu.variables):
        attributes = {"name": v.name, "valueReference": str(vr), "causality": v.causality,
                      "variability": ("discrete" if v.integer or v.causality == "output"
                                      else "continuous")}
        if v.causality == "output":
            attributes["initial"] = "exact"
        attributes["description"] = v.description
        typed = {"unit": v.unit} if v.unit else {}
        typed["start"] = _number(v.start)
        if v3:
            ET.SubElement(table, "Int32" if v.integer else "Float64", {**attributes, **typed})
        else:
            scalar = ET.SubElement(table, "ScalarVariable", attributes)
            ET.SubElement(scalar, "Integer" if v.integer else "Real", typed)
    structure = ET.SubElement(root, "ModelStructure")
    outputs = structure if v3 else ET.SubElement(structure, "Outputs")
    for vr, v in enumerate(fmu.variables):
        if v.causality == "output":
            if v3:
                ET.SubElement(outputs, "Output", valueReference=str(vr), dependencies="")
            else:
                ET.SubElement(outputs, "Unknown", index=str(vr + 1), dependencies="")


def model_description(fmu: InstanceFmu, fmi_version: int = 2) -> str:
    """The ``modelDescription.xml`` of the FMU, FMI 2.0 or 3.0 Co-Simulation.

    Parameters
    ----------
    fmu : InstanceFmu
    fmi_version : {2, 3}

    Returns
    -------
    str
        The description: the inputs continuous (the Integer ones discrete), the outputs
        discrete with ``initial="exact"`` (they hold between communication points), no
        direct feedthrough; the fixed communication step ``T_R`` as the default experiment's
        step size (``canHandleVariableCommunicationStepSize="false"``); state save/restore and
        serialization.

    Raises
    ------
    FmuBuildError
        A version other than 2 and 3.
    """
    _check_version(fmi_version)
    v3 = fmi_version == 3
    root = ET.Element("fmiModelDescription", fmiVersion="3.0" if v3 else "2.0",
                      modelName=fmu.model_identifier, description=fmu.description,
                      generationTool=f"formation-sil ({fmu.generator})",
                      variableNamingConvention="flat")
    root.set("instantiationToken" if v3 else "guid", fmu.guid)
    if not v3:
        root.set("numberOfEventIndicators", "0")
    _co_simulation(root, fmu, v3)
    units = ET.SubElement(root, "UnitDefinitions")
    for unit in sorted({v.unit for v in fmu.variables if v.unit} | ({"s"} if v3 else set())):
        ET.SubElement(ET.SubElement(units, "Unit", name=unit), "BaseUnit",
                      {k: str(e) for k, e in _UNITS[unit].items()})
    categories = ET.SubElement(root, "LogCategories")
    for name, text in fmu.log_categories:
        ET.SubElement(categories, "Category", name=name, description=text)
    ET.SubElement(root, "DefaultExperiment", startTime="0", stepSize=repr(fmu.period_s))
    _model_variables(root, fmu, v3)
    ET.indent(root, space="  ")
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, "unicode") + "\n"


def _build_description(fmu: InstanceFmu, fmi_version: int) -> str:
    return source_build_description(fmu.model_identifier, compiled_sources(fmu, fmi_version))


def build_instance_fmu(fmu: InstanceFmu, out: Path, fmi_version: int = 2) -> Path:
    """Compile and zip the FMU.

    The archive holds ``modelDescription.xml``, the library under ``binaries/``
    (:func:`fmu.build.binary_path`) and ``sources/`` (``variables.h``, the model's files, the
    instance, the version's layer, its headers of ``fmu/fmi_common``, the FMI headers and
    ``buildDescription.xml``): no Python is
    needed to import it, or to rebuild it.

    Parameters
    ----------
    fmu : InstanceFmu
    out : Path
        The ``.fmu`` to write (replaced atomically).
    fmi_version : {2, 3}

    Returns
    -------
    Path
        ``out``.

    Raises
    ------
    FmuBuildError
        A version other than 2 and 3, no C compiler, or a compile error.
    """
    description = model_description(fmu, fmi_version)
    files: dict[str, bytes] = {
        "modelDescription.xml": description.encode(),
        f"sources/{VARIABLES_HEADER}": variables_header(fmu).encode(),
        "sources/buildDescription.xml": _build_description(fmu, fmi_version).encode(),
    }
    own = instance_sources_dir()
    for name in (*INSTANCE_FILES, API_SOURCES[fmi_version]):
        files[f"sources/{name}"] = (own / name).read_bytes()
    for name in COMMON_HEADERS[fmi_version]:
        files[f"sources/{name}"] = (fmi_common_dir() / name).read_bytes()
    for name, data in fmu.sources.items():
        files[f"sources/{name}"] = data
    for name in FMI_HEADERS[fmi_version]:
        files[f"sources/{name}"] = (fmi_headers_dir() / name).read_bytes()
    out = Path(out)
    with tempfile.TemporaryDirectory(prefix=".instance-fmu-", dir=out.parent) as tmp:
        stage = Path(tmp) / "fmu"
        for name, data in files.items():
            (stage / name).parent.mkdir(parents=True, exist_ok=True)
            (stage / name).write_bytes(data)
        library = stage / binary_path(fmi_version, fmu.model_identifier)
        library.parent.mkdir(parents=True)
        compile_library(stage / "sources", library, compiled_sources(fmu, fmi_version),
                        cflags=(*fmu.cflags, *_LIBRARY_FLAGS))
        partial = Path(tmp) / out.name
        write_fmu_archive(stage, partial)
        partial.replace(out)
    return out
