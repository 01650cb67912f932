"""A System Structure and Parameterization (SSP 1.0) archive: write one, read one back.

An ``.ssp`` is a zip holding ``SystemStructure.ssd`` (the system: its components, each an FMU
under ``resources/``, their connectors and the connections between them, and the default
experiment), and here one parameter set ``.ssv`` per component that has parameters, bound to
it by the component's ``ParameterBindings``.  The writer keeps to what OSP libcosim's SSP
parser reads (``cosim::ssp_parser``: the ``ssd``, ``ssc``, ``ssv`` and ``osp`` prefixes
literally, a connector declared for every connected variable, the fixed step as the
``osp:FixedStepAlgorithm`` annotation of the default experiment); the reader
(:func:`read_ssp`) is what our own master (:mod:`sil.simulation.system_run`) runs.
"""

from __future__ import annotations

import math
import os
import xml.etree.ElementTree as ET
import zipfile
from dataclasses import dataclass, field
from pathlib import Path

__all__ = [
    "SSD_NAME",
    "Component",
    "Connection",
    "Connector",
    "SspError",
    "SystemStructure",
    "read_ssp",
    "system_structure_xml",
    "write_ssp",
]

SSD_NAME = "SystemStructure.ssd"
_NS = {
    "ssd": "http://ssp-standard.org/SSP1/SystemStructureDescription",
    "ssc": "http://ssp-standard.org/SSP1/SystemStructureCommon",
    "ssv": "http://ssp-standard.org/SSP1/SystemStructureParameterValues",
    "osp": "http://opensimulationplatform.com/SSP/OSPAnnotations",
}
_TYPES = ("Real", "Integer")
_KINDS = ("input", "output", "parameter")
#: The most a read archive may hold, unpacked (a zip bomb is refused) [bytes].
MAX_UNPACKED_BYTES = 512 * 1024 * 1024


class SspError(ValueError):
    """An SSP archive that cannot be written or read; the message is one line."""


@dataclass(frozen=True)
class Connector:
    """A variable of a component the system connects or sets.

    Attributes
    ----------
    name : str
        The FMU variable's name.
    kind : {"input", "output", "parameter"}
    type : {"Real", "Integer"}
    """

    name: str
    kind: str
    type: str = "Real"


@dataclass(frozen=True)
class Component:
    """One FMU instance of the system.

    Attributes
    ----------
    name : str
        Its instance name (unique in the system).
    source : str
        The FMU inside the archive (``resources/<file>.fmu``).
    connectors : tuple of Connector
    parameters : dict of str to float
        Values to set before initialisation: written as the component's parameter set
        ``parameters/<name>.ssv`` (none: no set).
    """

    name: str
    source: str
    connectors: tuple[Connector, ...]
    parameters: dict[str, float] = field(default_factory=dict)

    @property
    def parameter_file(self) -> str:
        """Where its parameter set is in the archive."""
        return f"parameters/{self.name}.ssv"


@dataclass(frozen=True)
class Connection:
    """An output of one component feeding an input of another."""

    start_element: str
    start_connector: str
    end_element: str
    end_connector: str


@dataclass(frozen=True)
class SystemStructure:
    """A co-simulation system and its default experiment.

    Attributes
    ----------
    name, description : str
    components : tuple of Component
    connections : tuple of Connection
    step_size_s : float
        The fixed communication step.
    stop_time_s : float
        The default experiment's end (it starts at 0).
    """

    name: str
    description: str
    components: tuple[Component, ...]
    connections: tuple[Connection, ...]
    step_size_s: float
    stop_time_s: float

    def component(self, name: str) -> Component:
        """The component named ``name``.

        Raises
        ------
        SspError
            No component has that name.
        """
        for component in self.components:
            if component.name == name:
                return component
        raise SspError(f"the system has no component {name!r}")

    def check(self) -> None:
        """Raise :class:`SspError` unless names are unique, every connection joins declared
        connectors (an output to an input), no input is fed twice, and the step and stop time
        are positive and finite."""
        names = [c.name for c in self.components]
        if len(set(names)) != len(names):
            raise SspError("two components have the same name")
        if not (math.isfinite(self.step_size_s) and self.step_size_s > 0
                and math.isfinite(self.stop_time_s) and self.stop_time_s > 0):
            raise SspError(f"the step {self.step_size_s!r} s and stop time "
                           f"{self.stop_time_s!r} s must be positive and finite")
        fed: set[tuple[str, str]] = set()
        for c in self.connections:
            start = _connector(self.component(c.start_element), c.start_connector)
            end = _connector(self.component(c.end_element), c.end_connector)
            if (start.kind, end.kind) != ("output", "input") or start.type != end.type:
                raise SspError(f"{c.start_element}.{c.start_connector} -> {c.end_element}."
                               f"{c.end_connector} is not an output feeding an input of its "
                               "type")
            if (c.end_element, c.end_connector) in fed:
                raise SspError(f"{c.end_element}.{c.end_connector} is fed twice")
            fed.add((c.end_element, c.end_connector))


def _connector(component: Component, name: str) -> Connector:
    for connector in component.connectors:
        if connector.name == name:
            return connector
    raise SspError(f"component {component.name!r} declares no connector {name!r}")


def _q(prefix: str, tag: str) -> str:
    return f"{{{_NS[prefix]}}}{tag}"


for _prefix, _uri in _NS.items():
    ET.register_namespace(_prefix, _uri)


def _tostring(root: ET.Element) -> bytes:
    ET.indent(root, space="  ")
    return b'<?xml version="1.0" encoding="UTF-8"?>\n' + ET.tostring(root, "utf-8",
                                                                     xml_declaration=False)


def system_structure_xml(system: SystemStructure) -> bytes:
    """``SystemStructure.ssd`` of ``system`` (SSP 1.0, with the OSP fixed-step annotation).

    Parameters
    ----------
    system : SystemStructure

    Returns
    -------
    bytes
        The XML document.
    """
    root = ET.Element(_q("ssd", "SystemStructureDescription"), name=system.name, version="1.0")
    structure = ET.SubElement(root, _q("ssd", "System"), name=system.name,
                              description=system.description)
    elements = ET.SubElement(structure, _q("ssd", "Elements"))
    for component in system.components:
        element = ET.SubElement(elements, _q("ssd", "Component"), name=component.name,
                                source=component.source, type="application/x-fmu-sharedlibrary")
        connectors = ET.SubElement(element, _q("ssd", "Connectors"))
        for connector in component.connectors:
            node = ET.SubElement(connectors, _q("ssd", "Connector"), name=connector.name,
                                 kind=connector.kind)
            ET.SubElement(node, _q("ssc", connector.type))
        if component.parameters:
            bindings = ET.SubElement(element, _q("ssd", "ParameterBindings"))
            ET.SubElement(bindings, _q("ssd", "ParameterBinding"),
                          source=component.parameter_file, type="application/x-ssp-parameter-set")
    connections = ET.SubElement(structure, _q("ssd", "Connections"))
    for c in system.connections:
        ET.SubElement(connections, _q("ssd", "Connection"), startElement=c.start_element,
                      startConnector=c.start_connector, endElement=c.end_element,
                      endConnector=c.end_connector)
    experiment = ET.SubElement(root, _q("ssd", "DefaultExperiment"), startTime="0",
                               stopTime=repr(float(system.stop_time_s)))
    annotation = ET.SubElement(ET.SubElement(experiment, _q("ssd", "Annotations")),
                               _q("ssc", "Annotation"), type="com.opensimulationplatform")
    ET.SubElement(ET.SubElement(annotation, _q("osp", "Algorithm")),
                  _q("osp", "FixedStepAlgorithm"), baseStepSize=repr(float(system.step_size_s)))
    return _tostring(root)


def _parameter_set_xml(component: Component) -> bytes:
    root = ET.Element(_q("ssv", "ParameterSet"), version="1.0", name=component.name)
    parameters = ET.SubElement(root, _q("ssv", "Parameters"))
    for name, value in component.parameters.items():
        node = ET.SubElement(parameters, _q("ssv", "Parameter"), name=name)
        ET.SubElement(node, _q("ssv", "Real"), value=repr(float(value)))
    return _tostring(root)


def write_ssp(system: SystemStructure, resources: dict[str, Path], out: Path) -> Path:
    """Write the archive: the ``.ssd``, each component's ``.ssv``, the FMUs.

    Parameters
    ----------
    system : SystemStructure
    resources : dict of str to Path
        Each ``source`` of the components (``resources/<file>.fmu``) and the FMU file that
        goes there.
    out : Path
        The ``.ssp`` to write (replaced atomically).

    Returns
    -------
    Path
        ``out``.

    Raises
    ------
    SspError
        An inconsistent system, or a component whose FMU is not given.
    """
    system.check()
    missing = sorted({c.source for c in system.components} - set(resources))
    if missing:
        raise SspError(f"no FMU given for {missing[0]}")
    out = Path(out)
    partial = out.with_name(f".{out.name}.{os.getpid()}.partial")  # the umask's mode
    try:
        with zipfile.ZipFile(partial, "w", zipfile.ZIP_DEFLATED) as archive:
            archive.writestr(SSD_NAME, system_structure_xml(system))
            for component in system.components:
                if component.parameters:
                    archive.writestr(component.parameter_file, _parameter_set_xml(component))
            for name in sorted(resources):
                archive.write(resources[name], name)
        partial.replace(out)
    except BaseException:
        partial.unlink(missing_ok=True)
        raise
    return out


def _attribute(node: ET.Element, name: str, where: str) -> str:
    value = node.get(name)
    if value is None:
        raise SspError(f"{where}: no {name!r} attribute")
    return value


def _number(text: str, where: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise SspError(f"{where}: {text!r} is not a number") from None
    return value


def _read_parameters(archive: zipfile.ZipFile, source: str) -> dict[str, float]:
    try:
        root = ET.fromstring(archive.read(source))
    except (KeyError, ET.ParseError) as exc:
        raise SspError(f"{source}: not a readable parameter set ({exc})") from None
    out: dict[str, float] = {}
    for node in root.iter(_q("ssv", "Parameter")):
        name = _attribute(node, "name", source)
        real = node.find(_q("ssv", "Real"))
        if real is None:
            raise SspError(f"{source}: parameter {name!r} is not a Real")
        out[name] = _number(_attribute(real, "value", source), f"{source}: {name}")
    return out


def read_ssp(path: Path) -> SystemStructure:
    """Read an archive written by :func:`write_ssp` (or any SSP 1.0 archive of that subset).

    Parameters
    ----------
    path : Path

    Returns
    -------
    SystemStructure
        Checked (:meth:`SystemStructure.check`); each component's ``source`` is in the archive.

    Raises
    ------
    SspError
        Not a zip, no ``SystemStructure.ssd``, a malformed description, a component whose
        FMU is not in the archive, or an archive that unpacks to more than
        :data:`MAX_UNPACKED_BYTES`.
    """
    try:
        archive = zipfile.ZipFile(path)
    except (OSError, zipfile.BadZipFile) as exc:
        raise SspError(f"{path}: not an SSP archive ({exc})") from None
    with archive:
        if sum(info.file_size for info in archive.infolist()) > MAX_UNPACKED_BYTES:
            raise SspError(f"{path}: unpacks to more than {MAX_UNPACKED_BYTES} bytes")
        try:
            root = ET.fromstring(archive.read(SSD_NAME))
        except KeyError:
            raise SspError(f"{path}: no {SSD_NAME}") from None
        except ET.ParseError as exc:
            raise SspError(f"{path}: {SSD_NAME} is not XML ({exc})") from None
        system = root.find(_q("ssd", "System"))
        experiment = root.find(_q("ssd", "DefaultExperiment"))
        fixed = root.find(f".//{_q('osp', 'FixedStepAlgorithm')}")
        if system is None or experiment is None or fixed is None:
            raise SspError(f"{path}: {SSD_NAME} has no System, DefaultExperiment or "
                           "fixed step")
        names = set(archive.namelist())
        components = []
        for node in system.iter(_q("ssd", "Component")):
            name = _attribute(node, "name", SSD_NAME)
            source = _attribute(node, "source", f"{SSD_NAME}: {name}")
            if source not in names:
                raise SspError(f"{path}: component {name!r}'s FMU {source} is not in the archive")
            connectors = []
            for c in node.iter(_q("ssd", "Connector")):
                kind = _attribute(c, "kind", f"{SSD_NAME}: {name}")
                types = [t for t in _TYPES if c.find(_q("ssc", t)) is not None]
                if kind not in _KINDS or len(types) != 1:
                    raise SspError(f"{SSD_NAME}: {name}.{c.get('name')} is neither a Real nor "
                                   "an Integer input, output or parameter")
                connectors.append(Connector(_attribute(c, "name", name), kind, types[0]))
            parameters: dict[str, float] = {}
            for binding in node.iter(_q("ssd", "ParameterBinding")):
                parameters.update(_read_parameters(
                    archive, _attribute(binding, "source", f"{SSD_NAME}: {name}")))
            components.append(Component(name, source, tuple(connectors), parameters))
        connections = tuple(
            Connection(*(_attribute(c, key, SSD_NAME) for key in (
                "startElement", "startConnector", "endElement", "endConnector")))
            for c in system.iter(_q("ssd", "Connection")))
        out = SystemStructure(
            _attribute(system, "name", SSD_NAME), system.get("description", ""),
            tuple(components), connections,
            _number(_attribute(fixed, "baseStepSize", SSD_NAME), "baseStepSize"),
            _number(_attribute(experiment, "stopTime", SSD_NAME), "stopTime"),
        )
    out.check()
    return out
