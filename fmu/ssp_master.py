"""A fixed-step co-simulation master of ours for an SSP system (:mod:`fmu.ssp`), over FMPy.

FMPy simulates one FMU; a system of them needs a master.  :class:`SystemMaster` instantiates
every component of a :class:`~fmu.ssp.SystemStructure` (FMI 2.0 or 3.0 co-simulation, each
FMU unpacked once however many components it has), sets each one's parameters, initialises
them at ``t = 0`` and then steps the system by its fixed step in one of two orders:

``jacobi``
    Every connection is transferred (each input takes its source's output at ``t_n``), then
    every component steps from ``t_n``: what OSP libcosim's fixed-step algorithm does.  A
    controller's command computed at ``t_n`` reaches its plant at ``t_n+1``: one step late.
``gauss-seidel``
    The components step one after the other in the system's element order, each taking its
    inputs just before it steps from its sources' outputs then (a source already stepped
    gives its output at ``t_n+1``).  With the controllers before the plants and the scenario
    last, a plant flies at ``[t_n, t_n+1]`` the command computed from its state at ``t_n``:
    the library's own loop (:mod:`sil.simulation.closed_loop`).

Every FMI call that does not return OK or Warning raises :class:`SystemRunError` naming the
component, the call and the time.
"""

from __future__ import annotations

import contextlib
import math
import shutil
import tempfile
import zipfile
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
from fmpy.fmi3 import FMU3Slave

from fmu.ssp import Component, SystemStructure, read_ssp

__all__ = ["ORDERS", "SystemMaster", "SystemRunError"]

ORDERS = ("gauss-seidel", "jacobi")


class SystemRunError(RuntimeError):
    """A component that could not be loaded, or an FMI call that failed (one line)."""


@dataclass
class _Slave:
    component: Component
    fmu: Any
    refs: dict[str, int]
    integer: frozenset[str]
    fed: dict[str, float]  # each connected input's last value, as the master set it


def _call(slave: _Slave, what: str, t: float, function: Any, *args: Any) -> Any:
    try:
        return function(*args)
    except Exception as exc:  # FMPy raises FMICallException (and OSError from ctypes)
        raise SystemRunError(f"{slave.component.name}: {what} failed at t = {t:.6g} s "
                             f"({exc})") from None


class SystemMaster:
    """The components of an SSP archive, instantiated and initialised, and their stepping.

    Parameters
    ----------
    path : Path
        The ``.ssp`` (:func:`fmu.ssp.read_ssp`).
    order : {"gauss-seidel", "jacobi"}
    step_size_s : float, optional
        The communication step (default: the system's; the FMUs must take it).

    Raises
    ------
    fmu.ssp.SspError
        The archive is not a readable system.
    SystemRunError
        A component's FMU is not a co-simulation FMU or fails to instantiate or initialise.
    ValueError
        An unknown ``order``.
    """

    def __init__(self, path: Path, order: str = "gauss-seidel",
                 step_size_s: float | None = None) -> None:
        if order not in ORDERS:
            raise ValueError(f"order {order!r}: choose {' or '.join(ORDERS)}")
        self.system: SystemStructure = read_ssp(path)
        self.order = order
        self.step_size_s = self.system.step_size_s if step_size_s is None else step_size_s
        if not (math.isfinite(self.step_size_s) and self.step_size_s > 0):
            raise ValueError(f"a communication step of {self.step_size_s!r} s")
        self.steps = 0
        self._dir = Path(tempfile.mkdtemp(prefix="sil-system-"))
        self._slaves: dict[str, _Slave] = {}
        try:
            self._load(Path(path))
            self._incoming = {name: [c for c in self.system.connections if c.end_element == name]
                              for name in self._slaves}
        except BaseException:
            self.close()
            raise

    @property
    def time_s(self) -> float:
        """The communication point reached: ``steps * h``."""
        return self.steps * self.step_size_s

    def _load(self, path: Path) -> None:
        with zipfile.ZipFile(path) as archive:
            unpacked: dict[str, tuple[Any, str]] = {}
            for component in self.system.components:
                if component.source not in unpacked:
                    fmu_file = self._dir / f"fmu{len(unpacked)}.fmu"
                    fmu_file.write_bytes(archive.read(component.source))
                    md = read_model_description(str(fmu_file))
                    if md.coSimulation is None:
                        raise SystemRunError(f"{component.name}: {component.source} is no "
                                             "co-simulation FMU")
                    unpacked[component.source] = (md, extract(str(fmu_file),
                                                              str(self._dir / f"u{len(unpacked)}")))
                md, directory = unpacked[component.source]
                self._slaves[component.name] = self._instantiate(component, md, directory)

    def _instantiate(self, component: Component, md: Any, directory: str) -> _Slave:
        v3 = md.fmiVersion.startswith("3")
        cls = FMU3Slave if v3 else FMU2Slave
        fmu = cls(guid=md.guid, unzipDirectory=directory,
                  modelIdentifier=md.coSimulation.modelIdentifier, instanceName=component.name)
        variables = {v.name: v for v in md.modelVariables}
        slave = _Slave(component, fmu, {n: v.valueReference for n, v in variables.items()},
                       frozenset(n for n, v in variables.items()
                                 if v.type in ("Integer", "Int32")), {})
        for connector in component.connectors:
            if connector.name not in variables:
                raise SystemRunError(f"{component.name}: its FMU has no variable "
                                     f"{connector.name!r}")
        unknown = sorted(set(component.parameters) - set(variables))
        if unknown:
            raise SystemRunError(f"{component.name}: its FMU has no parameter {unknown[0]!r}")
        _call(slave, "instantiation", 0.0, fmu.instantiate)
        self._slaves[component.name] = slave  # freed by close() from here on
        refs = [slave.refs[n] for n in component.parameters]
        values = [float(v) for v in component.parameters.values()]
        if v3:
            _call(slave, "enterInitializationMode", 0.0, fmu.enterInitializationMode, None,
                  None, 0.0)
            if refs:
                _call(slave, "setting its parameters", 0.0, fmu.setFloat64, refs, values)
        else:
            _call(slave, "setupExperiment", 0.0, fmu.setupExperiment, None, 0.0)
            if refs:
                _call(slave, "setting its parameters", 0.0, fmu.setReal, refs, values)
            _call(slave, "enterInitializationMode", 0.0, fmu.enterInitializationMode)
        _call(slave, "exitInitializationMode", 0.0, fmu.exitInitializationMode)
        return slave

    def get(self, component: str, names: Sequence[str]) -> list[float]:
        """The current values of ``names`` (Real or Integer variables) of ``component``.

        Raises
        ------
        KeyError
            No such component or variable.
        SystemRunError
            The FMU refuses the call.
        """
        slave = self._slaves[component]
        fmu, t = slave.fmu, self.time_s
        v3 = isinstance(fmu, FMU3Slave)
        reals = [slave.refs[n] for n in names if n not in slave.integer]
        integers = [slave.refs[n] for n in names if n in slave.integer]
        real_values = iter(_call(slave, "reading its outputs", t,
                                 fmu.getFloat64 if v3 else fmu.getReal, reals) if reals else ())
        integer_values = iter(_call(slave, "reading its outputs", t,
                                    fmu.getInt32 if v3 else fmu.getInteger, integers)
                              if integers else ())
        return [float(next(integer_values) if n in slave.integer else next(real_values))
                for n in names]

    def variable_names(self, component: str) -> list[str]:
        """Every variable of ``component``'s FMU, by name."""
        return list(self._slaves[component].refs)

    def fed(self, component: str, names: Sequence[str]) -> list[float]:
        """The values the master last set on the connected inputs ``names`` of
        ``component`` (what it stepped on)."""
        fed = self._slaves[component].fed
        return [fed[name] for name in names]

    def _transfer(self, name: str) -> None:
        slave = self._slaves[name]
        connections = self._incoming[name]
        if not connections:
            return
        by_source: dict[str, list[Any]] = {}
        for c in connections:
            by_source.setdefault(c.start_element, []).append(c)
        reals: tuple[list[int], list[float]] = ([], [])
        integers: tuple[list[int], list[int]] = ([], [])
        for source, group in by_source.items():
            values = self.get(source, [c.start_connector for c in group])
            for c, value in zip(group, values, strict=True):
                slave.fed[c.end_connector] = value
                target = integers if c.end_connector in slave.integer else reals
                target[0].append(slave.refs[c.end_connector])
                target[1].append(int(value) if target is integers else value)  # type: ignore[arg-type]
        fmu, t = slave.fmu, self.time_s
        v3 = isinstance(fmu, FMU3Slave)
        if reals[0]:
            _call(slave, "setting its inputs", t, fmu.setFloat64 if v3 else fmu.setReal, *reals)
        if integers[0]:
            _call(slave, "setting its inputs", t, fmu.setInt32 if v3 else fmu.setInteger,
                  *integers)

    def _step(self, name: str) -> None:
        slave = self._slaves[name]
        t, h = self.time_s, self.step_size_s
        _call(slave, "doStep", t, slave.fmu.doStep, t, h, True)  # the same in FMI 2 and 3

    def step(self) -> None:
        """One communication step of the system from :attr:`time_s`, in :attr:`order`.

        Raises
        ------
        SystemRunError
            A component's call failed (the system is then unusable: :meth:`close` it).
        """
        names = [c.name for c in self.system.components]
        if self.order == "jacobi":
            for name in names:
                self._transfer(name)
            for name in names:
                self._step(name)
        else:
            for name in names:
                self._transfer(name)
                self._step(name)
        self.steps += 1

    def close(self) -> None:
        """Terminate and free every component; remove the unpacked FMUs."""
        for slave in self._slaves.values():
            for call in (slave.fmu.terminate, slave.fmu.freeInstance):
                with contextlib.suppress(Exception):  # a failed component may refuse
                    call()
        self._slaves.clear()
        shutil.rmtree(self._dir, ignore_errors=True)

    def __enter__(self) -> SystemMaster:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
