"""Package one UAV's formation controller, generated as C, as a co-simulation FMU (FMI 2.0 or 3.0).

The controller's C (:func:`controller.c_controller.controller_c`: every constant computed by
the library) is compiled with the plain-C core (:func:`controller.c_controller.core_sources`;
both are handed over in a :class:`ControllerFmu`, as this package does not import
``controller``) and the FMU's own files in ``fmu/formation_controller``: one version-free instance
(``instance.c``) under two thin API layers (``fmi2Functions.c``, ``fmi3Functions.c``), as the
plant's (:mod:`fmu.build`, whose compiler and archive helpers this module uses).  The variables
are one table (:func:`controller_variables`) from which the ``modelDescription.xml`` of either
version (:func:`model_description`) and the C header ``controller_variables.h``
(:func:`variables_header`) are written, so the two never disagree.

The step (decided for the project, docs/fmi.md "The controller FMU"): the communication step
is the attitude-loop period ``T_R``; the TS ticks at the start of every ``T_T / T_R``-th step
(the first included) on the inputs given then, the RS at every step; outputs hold between
ticks; a step of another size is refused.
"""

from __future__ import annotations

import hashlib
import math
import tempfile
import uuid
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

from fmu.build import (
    FMI_HEADERS,
    FmuBuildError,
    binary_path,
    compile_library,
    fmi_headers_dir,
    write_fmu_archive,
)

__all__ = [
    "STATE_NAMES",
    "ControllerFmu",
    "Variable",
    "build_controller_fmu",
    "controller_variables",
    "model_description",
    "variables_header",
]

#: The own state's inputs: the plant's outputs, with their units.
STATE_NAMES: tuple[tuple[str, str, str], ...] = (
    ("x", "m", "Position x (east)"), ("y", "m", "Position y (north)"),
    ("z", "m", "Position z (up)"), ("vx", "m/s", "Velocity x"), ("vy", "m/s", "Velocity y"),
    ("vz", "m/s", "Velocity z"), ("phi", "rad", "Roll angle"), ("theta", "rad", "Pitch angle"),
    ("psi", "rad", "Yaw angle"), ("phi_dot", "rad/s", "Roll rate"),
    ("theta_dot", "rad/s", "Pitch rate"), ("psi_dot", "rad/s", "Yaw rate"),
)
_NEIGHBOUR = (("x", "m"), ("y", "m"), ("z", "m"), ("vx", "m/s"), ("vy", "m/s"), ("vz", "m/s"))
_REFERENCE = (("x_r", "m", "Reference position x"), ("y_r", "m", "Reference position y"),
              ("z_r", "m", "Reference position z"), ("vx_r", "m/s", "Reference velocity x"),
              ("vy_r", "m/s", "Reference velocity y"), ("vz_r", "m/s", "Reference velocity z"),
              ("psi_r", "rad", "Reference yaw"))
_TARGET = (("target_roll", "rad"), ("target_pitch", "rad"), ("target_yaw", "rad"),
           ("target_roll_rate", "rad/s"), ("target_pitch_rate", "rad/s"),
           ("target_yaw_rate", "rad/s"), ("target_thrust", "N"))
#: The plant's control inputs (names and units), so that an importer wires them straight.
_COMMANDS = (("thrust", "N", "Collective thrust U1 (the target's)"),
             ("torque_roll", "N", "Roll input U2 (the RS's)"),
             ("torque_pitch", "N", "Pitch input U3 (the RS's)"),
             ("torque_yaw", "N.m", "Yaw torque U4 (the RS's)"))
_UNITS = {"m": {"m": 1}, "m/s": {"m": 1, "s": -1}, "rad": {"rad": 1},
          "rad/s": {"rad": 1, "s": -1}, "N": {"kg": 1, "m": 1, "s": -2},
          "N.m": {"kg": 1, "m": 2, "s": -2}, "s": {"s": 1}}
_SOURCES = ("instance.c", "controller.c", "c_controller_core.c", "dense_qp_core.c")
_API = {2: "fmi2Functions.c", 3: "fmi3Functions.c"}
_HEADERS = ("instance.h",)
_VARIABLES_H = "controller_variables.h"
#: Added to the controller's flags: a shared library, only the FMI functions exported.
_LIBRARY_FLAGS = ("-fPIC", "-shared", "-fvisibility=hidden", "-Wall", "-Wextra", "-Werror")
#: The FMI 3.0 name of the independent variable (after the table's last value reference).
TIME_NAME = "time"


@dataclass(frozen=True)
class Variable:
    """One scalar of the controller FMU.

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
class ControllerFmu:
    """What the FMU of one UAV's controller is made of.

    Attributes
    ----------
    uav : int
        The UAV (1-based).
    neighbours : tuple of int
        Its neighbours' UAV numbers, in the order of the generated C.
    source : str
        The generated translation unit (:func:`controller.c_controller.controller_c`).
    ts_period_s, rs_period_s : float
        ``T_T`` and ``T_R``; ``T_T`` a whole multiple of ``T_R``.
    hover_thrust_n : float
        ``m g``: the thrust output before the first step.
    description : str
        What it is (the case, controller and tuning), for ``modelDescription.xml``.
    core : dict of str to Path
        The hand-written C it is compiled with, by name
        (:func:`controller.c_controller.core_sources`).
    cflags : tuple of str
        How the controller's C must be compiled (:data:`controller.c_controller.CFLAGS`).
    """

    uav: int
    neighbours: tuple[int, ...]
    source: str
    ts_period_s: float
    rs_period_s: float
    hover_thrust_n: float
    description: str
    core: dict[str, Path]
    cflags: tuple[str, ...]

    @property
    def model_identifier(self) -> str:
        """``FormationController_uav<N>``: one per UAV, so importers never mix two up."""
        return f"FormationController_uav{self.uav}"

    @property
    def steps_per_tick(self) -> int:
        """``T_T / T_R``.

        Raises
        ------
        FmuBuildError
            ``T_T`` is not a whole multiple of ``T_R``.
        """
        ratio = self.ts_period_s / self.rs_period_s
        steps = round(ratio)
        if steps < 1 or not math.isclose(ratio, steps, rel_tol=1e-9):
            raise FmuBuildError(f"T_T = {self.ts_period_s} s is not a whole multiple of "
                                f"T_R = {self.rs_period_s} s")
        return steps

    @property
    def guid(self) -> str:
        """A GUID of the FMU's C (generated and core), flags and variables: the same export
        gives the same GUID."""
        digest = hashlib.sha256(self.source.encode())
        for v in controller_variables(self):
            digest.update(repr(v).encode())
        for name, path in sorted(self.core.items()):
            digest.update(name.encode() + b"\0" + path.read_bytes())
        digest.update(" ".join(self.cflags).encode())
        return "{" + str(uuid.UUID(bytes=digest.digest()[:16], version=4)) + "}"


def controller_variables(fmu: ControllerFmu) -> list[Variable]:
    """The FMU's variables in value-reference order (0, 1, 2, ...).

    Parameters
    ----------
    fmu : ControllerFmu

    Returns
    -------
    list of Variable
        The inputs: the own state (12, the plant's output names), each neighbour ``j``'s
        ``uav<j>_x`` .. ``uav<j>_vz``, its presence ``uav<j>_present`` (Integer, 1: present;
        0: left out of eq. 8), the reference ``x_r`` .. ``psi_r``; the outputs: the attitude
        target ``target_*``, U1..U4 (the plant's input names), ``u_c_x, u_c_y, u_c_z``, and
        ``ts_status`` and ``rs_status`` (Integer).
    """
    out = [Variable(n, "input", u, f"Own state: {d.lower()}", 0.0) for n, u, d in STATE_NAMES]
    for j in fmu.neighbours:
        out += [Variable(f"uav{j}_{n}", "input", u, f"Neighbour UAV {j}: {n}", 0.0)
                for n, u in _NEIGHBOUR]
    out += [Variable(f"uav{j}_present", "input", "", f"Neighbour UAV {j} in eq. (8): 1 "
                     "present, 0 left out (crashed, missing; its values are not read)", 1.0,
                     integer=True) for j in fmu.neighbours]
    out += [Variable(n, "input", u, d, 0.0) for n, u, d in _REFERENCE]
    hover = {"target_thrust": fmu.hover_thrust_n}
    out += [Variable(n, "output", u, f"Attitude target of the last TS tick: {n[7:]}",
                     hover.get(n, 0.0)) for n, u in _TARGET]
    out += [Variable(n, "output", u, d, fmu.hover_thrust_n if n == "thrust" else 0.0)
            for n, u, d in _COMMANDS]
    out += [Variable(f"u_c_{a}", "output", "N", f"Consensus force of eq. (8), {a}", 0.0)
            for a in "xyz"]
    status = ("QP status of the last {}: 0 unconstrained, 1 solved, 2 softened, 3 failed "
              "(held command), -1 bad input (held command)")
    out += [Variable("ts_status", "output", "", status.format("TS tick"), 0.0, integer=True),
            Variable("rs_status", "output", "", status.format("RS step"), 0.0, integer=True)]
    return out


def _first(variables: list[Variable], name: str) -> int:
    return next(i for i, v in enumerate(variables) if v.name == name)


def variables_header(fmu: ControllerFmu) -> str:
    """The C header ``controller_variables.h`` that ``instance.c`` includes.

    Parameters
    ----------
    fmu : ControllerFmu

    Returns
    -------
    str
        ``CI_GUID``, the first value reference of each group (``CI_VR_STATE0``,
        ``CI_VR_NEIGHBOUR0``, ``CI_VR_PRESENT0``, ``CI_VR_REFERENCE0``, ``CI_VR_TARGET0``,
        ``CI_VR_U0``, ``CI_VR_UC0``, ``CI_VR_TS_STATUS``, ``CI_VR_RS_STATUS``), ``CI_NVR``,
        ``CI_VR_TIME``, ``CI_N_NEIGHBOURS``, ``CI_STEPS_PER_TICK``, and the tables
        ``kCiNames``, ``kCiKind`` and ``kCiStart``.
    """
    variables = controller_variables(fmu)
    k = len(fmu.neighbours)
    firsts = {"STATE0": "x", "REFERENCE0": "x_r", "TARGET0": "target_roll", "U0": "thrust",
              "UC0": "u_c_x", "TS_STATUS": "ts_status", "RS_STATUS": "rs_status"}
    macros = {key: _first(variables, name) for key, name in firsts.items()}
    macros["NEIGHBOUR0"] = 12
    macros["PRESENT0"] = 12 + 6 * k
    lines = [
        f"/* {_VARIABLES_H}: the variables of UAV {fmu.uav}'s controller FMU, generated by",
        " * fmu/controller_fmu.py with its modelDescription.xml (their one table). */",
        "#ifndef CONTROLLER_VARIABLES_H",
        "#define CONTROLLER_VARIABLES_H",
        "",
        f'#define CI_GUID "{fmu.guid}"',
        f"#define CI_NVR {len(variables)}u",
        "#define CI_VR_TIME CI_NVR /* time, the independent variable of FMI 3.0 */",
        f"#define CI_N_NEIGHBOURS {k}",
        f"#define CI_STEPS_PER_TICK {fmu.steps_per_tick} /* T_T / T_R */",
        *(f"#define CI_VR_{key} {value}u" for key, value in sorted(macros.items())),
        "",
        "static const char *const kCiNames[CI_NVR] = {",
        *(f'    "{v.name}",' for v in variables),
        "};",
        "static const int kCiKind[CI_NVR] = {",
        *(f"    {int(v.integer)}, /* {v.name} */" for v in variables),
        "};",
        "static const double kCiStart[CI_NVR] = {",
        *(f"    {float(v.start)!r}, /* {v.name} */" for v in variables),
        "};",
        "",
        "#endif /* CONTROLLER_VARIABLES_H */",
        "",
    ]
    return "\n".join(lines)


def _number(value: float) -> str:
    return repr(float(value)) if not float(value).is_integer() else str(int(value))


def model_description(fmu: ControllerFmu, fmi_version: int = 2) -> str:
    """The ``modelDescription.xml`` of the FMU, FMI 2.0 or 3.0 Co-Simulation.

    Parameters
    ----------
    fmu : ControllerFmu
    fmi_version : {2, 3}

    Returns
    -------
    str
        The description: the inputs continuous (the presence flags discrete), the outputs
        discrete with ``initial="exact"`` (they hold between communication points), no
        direct feedthrough; the fixed communication step ``T_R`` as the default experiment's
        step size (``canHandleVariableCommunicationStepSize="false"``); state save/restore and
        serialization.
    """
    if fmi_version not in _API:
        raise FmuBuildError(f"FMI version {fmi_version!r} is not built: choose 2 or 3")
    variables = controller_variables(fmu)
    v3 = fmi_version == 3
    root = ET.Element("fmiModelDescription", fmiVersion="3.0" if v3 else "2.0",
                      modelName=fmu.model_identifier, description=fmu.description,
                      generationTool="formation-sil (fmu/controller_fmu.py)",
                      variableNamingConvention="flat")
    root.set("instantiationToken" if v3 else "guid", fmu.guid)
    if not v3:
        root.set("numberOfEventIndicators", "0")
    cs = ET.SubElement(root, "CoSimulation", modelIdentifier=fmu.model_identifier)
    flags = {"needsExecutionTool": "false", "canHandleVariableCommunicationStepSize": "false",
             "canBeInstantiatedOnlyOncePerProcess": "false"}
    if v3:
        flags.update(canGetAndSetFMUState="true", canSerializeFMUState="true",
                     providesDirectionalDerivatives="false", hasEventMode="false",
                     providesIntermediateUpdate="false", mightReturnEarlyFromDoStep="false",
                     fixedInternalStepSize=repr(fmu.rs_period_s))
    else:
        flags.update(canInterpolateInputs="false", maxOutputDerivativeOrder="0",
                     canRunAsynchronuously="false", canNotUseMemoryManagementFunctions="true",
                     canGetAndSetFMUstate="true", canSerializeFMUstate="true",
                     providesDirectionalDerivative="false")
    for name, value in flags.items():
        cs.set(name, value)
    if not v3:
        files = ET.SubElement(cs, "SourceFiles")
        for name in (*_SOURCES, _API[2]):
            ET.SubElement(files, "File", name=name)
    units = ET.SubElement(root, "UnitDefinitions")
    for unit in sorted({v.unit for v in variables if v.unit} | ({"s"} if v3 else set())):
        ET.SubElement(ET.SubElement(units, "Unit", name=unit), "BaseUnit",
                      {k: str(e) for k, e in _UNITS[unit].items()})
    categories = ET.SubElement(root, "LogCategories")
    for name, text in (("logEvents", "Informational messages (enabled by loggingOn)"),
                       ("logStatusWarning", "Warnings: a non-finite input, the command held"),
                       ("logStatusError", "Errors: a refused step size, a misuse")):
        ET.SubElement(categories, "Category", name=name, description=text)
    ET.SubElement(root, "DefaultExperiment", startTime="0", stepSize=repr(fmu.rs_period_s))
    table = ET.SubElement(root, "ModelVariables")
    if v3:
        ET.SubElement(table, "Float64", name=TIME_NAME, valueReference=str(len(variables)),
                      causality="independent", variability="continuous", unit="s",
                      description="Simulation time")
    for vr, v in enumerate(variables):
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
    for vr, v in enumerate(variables):
        if v.causality == "output":
            if v3:
                ET.SubElement(outputs, "Output", valueReference=str(vr), dependencies="")
            else:
                ET.SubElement(outputs, "Unknown", index=str(vr + 1), dependencies="")
    ET.indent(root, space="  ")
    return '<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, "unicode") + "\n"


def _build_description(fmu: ControllerFmu, fmi_version: int) -> str:
    files = "".join(f'      <SourceFile name="{name}"/>\n'
                    for name in (*_SOURCES, _API[fmi_version]))
    return (
        '<?xml version="1.0" encoding="UTF-8"?>\n'
        '<fmiBuildDescription fmiVersion="3.0">\n'
        f'  <BuildConfiguration modelIdentifier="{fmu.model_identifier}">\n'
        '    <SourceFileSet language="C99">\n'
        f"{files}"
        "    </SourceFileSet>\n"
        '    <Library name="m"/>\n'
        "  </BuildConfiguration>\n"
        "</fmiBuildDescription>\n"
    )


def _sources_dir() -> Path:
    return Path(__file__).resolve().parent / "formation_controller"


def build_controller_fmu(fmu: ControllerFmu, out: Path, fmi_version: int = 2) -> Path:
    """Compile and zip the controller FMU.

    The archive holds ``modelDescription.xml``, the library under ``binaries/``
    (:func:`fmu.build.binary_path`) and ``sources/`` (the generated constants and variables,
    the core, the instance, the version's layer, the FMI headers and
    ``buildDescription.xml``): no Python is needed to import it, or to rebuild it.

    Parameters
    ----------
    fmu : ControllerFmu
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
        A version other than 2 and 3, ``T_T`` not a multiple of ``T_R``, no C compiler, or a
        compile error.
    """
    description = model_description(fmu, fmi_version)
    files: dict[str, bytes] = {
        "modelDescription.xml": description.encode(),
        f"sources/{_VARIABLES_H}": variables_header(fmu).encode(),
        "sources/controller.c": fmu.source.encode(),
        "sources/buildDescription.xml": _build_description(fmu, fmi_version).encode(),
    }
    own = _sources_dir()
    for name in (*_HEADERS, "instance.c", _API[fmi_version]):
        files[f"sources/{name}"] = (own / name).read_bytes()
    for name, path in fmu.core.items():
        files[f"sources/{name}"] = path.read_bytes()
    for name in FMI_HEADERS[fmi_version]:
        files[f"sources/{name}"] = (fmi_headers_dir() / name).read_bytes()
    out = Path(out)
    with tempfile.TemporaryDirectory(prefix=".controller-fmu-", dir=out.parent) as tmp:
        stage = Path(tmp) / "fmu"
        for name, data in files.items():
            (stage / name).parent.mkdir(parents=True, exist_ok=True)
            (stage / name).write_bytes(data)
        library = stage / binary_path(fmi_version, fmu.model_identifier)
        library.parent.mkdir(parents=True)
        compile_library(stage / "sources", library, (*_SOURCES, _API[fmi_version]),
                        cflags=(*fmu.cflags, *_LIBRARY_FLAGS))
        partial = Path(tmp) / out.name
        write_fmu_archive(stage, partial)
        partial.replace(out)
    return out
