"""The FMI 3.0 ``modelDescription.xml`` of the plant, generated from the FMI 2.0 one.

The FMI 2.0 description (``fmu/quadrotor/modelDescription.xml``) is the one table of the FMU's
variables; the FMI 3.0 build's description is written from it at build time, so that the two
never drift: every ``ScalarVariable`` with a ``Real`` becomes a ``Float64`` with the same name,
value reference, causality, variability, description, unit and start value; the GUID becomes
the ``instantiationToken``; the units, log categories and default experiment are copied; the
ModelStructure's indices become value references. FMI 3.0 wants one independent variable: the
description adds ``time``, with the value reference after the table's last (``VR_TIME`` of the
generated ``variables.h``, served by ``fmi3GetFloat64``).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET

__all__ = ["TIME_NAME", "fmi3_model_description"]

#: The name of the independent variable of the FMI 3.0 description.
TIME_NAME = "time"

_ROOT_ATTRIBUTES = ("modelName", "description", "author", "version", "copyright", "license",
                    "generationTool", "generationDateAndTime", "variableNamingConvention")
#: FMI 2.0 CoSimulation attributes and their FMI 3.0 names (the others have none in FMI 3.0:
#: canInterpolateInputs, canRunAsynchronuously, canNotUseMemoryManagementFunctions).
_CO_SIMULATION = {
    "modelIdentifier": "modelIdentifier",
    "needsExecutionTool": "needsExecutionTool",
    "canBeInstantiatedOnlyOncePerProcess": "canBeInstantiatedOnlyOncePerProcess",
    "canGetAndSetFMUstate": "canGetAndSetFMUState",
    "canSerializeFMUstate": "canSerializeFMUState",
    "providesDirectionalDerivative": "providesDirectionalDerivatives",
    "canHandleVariableCommunicationStepSize": "canHandleVariableCommunicationStepSize",
    "maxOutputDerivativeOrder": "maxOutputDerivativeOrder",
}
#: What FMI 3.0 says explicitly of this FMU (no Event Mode, no intermediate update).
_CO_SIMULATION_3 = {"hasEventMode": "false", "providesIntermediateUpdate": "false",
                    "mightReturnEarlyFromDoStep": "false"}
_VARIABLE_ATTRIBUTES = ("name", "valueReference", "causality", "variability", "initial",
                        "description")
_REAL_ATTRIBUTES = ("quantity", "unit", "displayUnit", "relativeQuantity", "unbounded", "min",
                    "max", "nominal", "start")
#: Elements copied as they are (the same in both versions).
_COPIED = ("UnitDefinitions", "LogCategories", "DefaultExperiment")
#: FMI 2.0 ModelStructure lists and the FMI 3.0 element of each of their unknowns.
_STRUCTURE = {"Outputs": "Output", "InitialUnknowns": "InitialUnknown"}


def _copy(source: ET.Element, target: ET.Element, names: tuple[str, ...]) -> None:
    for name in names:
        value = source.get(name)
        if value is not None:
            target.set(name, value)


def _unsupported(element: ET.Element, allowed: tuple[str, ...], what: str) -> list[str]:
    return [f"{what} has the attribute {name}, which the FMI 3.0 description does not carry"
            for name in element.attrib if name not in allowed]


def _variables(fmi2: ET.Element, target: ET.Element) -> list[str]:
    """The Float64 variables (time first); returns the value reference of each FMI 2 index."""
    table = fmi2.find("ModelVariables")
    if table is None:
        raise ValueError("the FMI 2.0 description has no ModelVariables")
    scalars = table.findall("ScalarVariable")
    variables = ET.SubElement(target, "ModelVariables")
    ET.SubElement(variables, "Float64", name=TIME_NAME, valueReference=str(len(scalars)),
                  causality="independent", variability="continuous",
                  description="Simulation time")
    problems: list[str] = []
    refs = []
    for scalar in scalars:
        name = scalar.get("name", "?")
        real = scalar.find("Real")
        if real is None or len(scalar) != 1:
            problems.append(f"{name} is not one Real (only Real variables become Float64)")
            continue
        problems += _unsupported(scalar, _VARIABLE_ATTRIBUTES, name)
        problems += _unsupported(real, _REAL_ATTRIBUTES, f"the Real of {name}")
        variable = ET.SubElement(variables, "Float64")
        _copy(scalar, variable, _VARIABLE_ATTRIBUTES)
        _copy(real, variable, _REAL_ATTRIBUTES)
        refs.append(scalar.get("valueReference", "?"))
    if problems:
        raise ValueError("; ".join(problems))
    return refs


def _structure(fmi2: ET.Element, target: ET.Element, refs: list[str]) -> None:
    """The ModelStructure by value reference (FMI 2.0 lists 1-based indices)."""
    source = fmi2.find("ModelStructure")
    structure = ET.SubElement(target, "ModelStructure")
    if source is None:
        return
    for group in source:
        if group.tag not in _STRUCTURE:
            raise ValueError(f"ModelStructure/{group.tag} has no FMI 3.0 counterpart here")
        for unknown in group.findall("Unknown"):
            element = ET.SubElement(structure, _STRUCTURE[group.tag])
            element.set("valueReference", refs[int(unknown.get("index", "0")) - 1])
            dependencies = unknown.get("dependencies")
            if dependencies is not None:
                element.set("dependencies",
                            " ".join(refs[int(i) - 1] for i in dependencies.split()))
            _copy(unknown, element, ("dependenciesKind",))


def fmi3_model_description(fmi2_xml: bytes) -> str:
    """Write the FMI 3.0 Co-Simulation ``modelDescription.xml`` of an FMI 2.0 one.

    Parameters
    ----------
    fmi2_xml
        The FMI 2.0 ``modelDescription.xml`` (its bytes).

    Returns
    -------
    str
        The FMI 3.0 description, deterministic for a given input.

    Raises
    ------
    ValueError
        If the input is not an FMI 2.0 Co-Simulation description this generator can carry
        over (a variable that is not a Real, an attribute without an FMI 3.0 place here, ...):
        every problem named.
    """
    try:
        fmi2 = ET.fromstring(fmi2_xml)
    except ET.ParseError as exc:
        raise ValueError(f"not XML: {exc}") from exc
    if fmi2.tag != "fmiModelDescription" or fmi2.get("fmiVersion") != "2.0":
        raise ValueError("not an FMI 2.0 modelDescription")
    co_simulation = fmi2.find("CoSimulation")
    if co_simulation is None:
        raise ValueError("the FMI 2.0 description declares no CoSimulation")
    root = ET.Element("fmiModelDescription", fmiVersion="3.0")
    _copy(fmi2, root, _ROOT_ATTRIBUTES)
    root.set("instantiationToken", fmi2.get("guid", ""))
    cs = ET.SubElement(root, "CoSimulation")
    for old, new in _CO_SIMULATION.items():
        value = co_simulation.get(old)
        if value is not None:
            cs.set(new, value)
    for name, value in _CO_SIMULATION_3.items():
        cs.set(name, value)
    for tag in _COPIED:
        element = fmi2.find(tag)
        if element is not None:
            root.append(element)
    if fmi2.find("TypeDefinitions") is not None:
        raise ValueError("TypeDefinitions are not carried over to FMI 3.0 (none are expected)")
    refs = _variables(fmi2, root)
    _structure(fmi2, root, refs)
    ET.indent(root, space="  ")
    body = ET.tostring(root, encoding="unicode")
    return f'<?xml version="1.0" encoding="UTF-8"?>\n{body}\n'
