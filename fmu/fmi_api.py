"""The two FMI versions of the plant FMU seen from :class:`fmu.plant.QuadrotorPlant`.

Each class loads the FMU's library through FMPy's loader (``FMU2Slave`` or ``FMU3Slave``) and
gives the plant what differs between FMI 2.0 and FMI 3.0 Co-Simulation: instantiation,
entering initialization, the time after a restore, the byte type of a serialized state and the
names of the functions. The three per-tick calls are handed over with one calling convention,
FMI 2.0's: ``set_real(comp, vrs, n, values)``, ``get_real(comp, vrs, n, values)`` and
``do_step(comp, t, dt, no_set_prior)``; for FMI 2.0 they *are* the ctypes functions (nothing in
between on the hot path), for FMI 3.0 thin closures that add ``nValues`` and the out-arguments
of ``fmi3DoStep``.
"""

from __future__ import annotations

import ctypes
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import fmpy
from fmpy.fmi2 import (
    FMU2Slave,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
    fmi2LastSuccessfulTime,
    fmi2StepFinishedTYPE,
)
from fmpy.fmi3 import (
    FMU3Slave,
    fmi3Boolean,
    fmi3Float64,
    fmi3IntermediateUpdateCallback,
    fmi3LogMessageCallback,
)
from fmpy.model_description import ModelDescription

__all__ = ["FMI_APIS", "FmiApi", "FunctionNames", "Record"]

#: Receives each FMU log message: its status and its text.
Record = Callable[[int, bytes | None], None]
#: A status check: the function's name and the status it returned (raises above warning).
Check = Callable[[str, int], None]

# Allocation callbacks (FMI 2.0): direct pointers to libc calloc/free (no Python trampoline).
_CALLOC = ctypes.cast(fmpy.calloc, fmi2CallbackAllocateMemoryTYPE)
_FREE = ctypes.cast(fmpy.free, fmi2CallbackFreeMemoryTYPE)


@dataclass(frozen=True)
class FunctionNames:
    """The names of the functions the plant calls, in one FMI version."""

    instantiate: str
    exit_initialization: str
    terminate: str
    free_instance: str
    set: str
    get: str
    do_step: str
    get_state: str
    set_state: str
    free_state: str
    serialized_size: str
    serialize: str
    deserialize: str


class FmiApi:
    """One FMI version of a loaded plant FMU (see the module's docstring).

    Parameters
    ----------
    md
        The FMU's model description.
    directory
        Where the FMU is unzipped.
    name
        The instance name.
    record
        Receives the FMU's log messages.

    Raises
    ------
    Exception
        What FMPy raises when the library cannot be loaded.
    """

    fmi_version: ClassVar[int]
    names: ClassVar[FunctionNames]
    #: The element type of a serialized FMU state (fmi2Byte, fmi3Byte).
    byte_type: ClassVar[type[ctypes._SimpleCData[Any]]]

    def __init__(self, md: ModelDescription, directory: Path, name: str, record: Record) -> None:
        self.slave = self._load(md, directory, name)
        self.functions: dict[str, Any] = self.slave._functions
        self.set_real: Callable[..., int] = self.functions[self.names.set]
        self.get_real: Callable[..., int] = self.functions[self.names.get]
        self.do_step: Callable[..., int] = self.functions[self.names.do_step]
        self._record = record

    @staticmethod
    def _load(md: ModelDescription, directory: Path, name: str) -> Any:
        raise NotImplementedError

    def instantiate(self, name: str, guid: str, directory: Path) -> int | None:
        """Create the instance (None, with a log message, when the FMU refuses)."""
        raise NotImplementedError

    def enter_initialization(self, comp: int, start_time: float, check: Check) -> None:
        """Set the start time and enter initialization mode."""
        raise NotImplementedError

    def time(self, comp: int, check: Check) -> float:
        """The FMU's own time (after a restore)."""
        raise NotImplementedError

    def free_library(self) -> None:
        """Unload the FMU's library."""
        self.slave.freeLibrary()


class Fmi2Api(FmiApi):
    """FMI 2.0 Co-Simulation."""

    fmi_version = 2
    names = FunctionNames(
        "fmi2Instantiate", "fmi2ExitInitializationMode", "fmi2Terminate", "fmi2FreeInstance",
        "fmi2SetReal", "fmi2GetReal", "fmi2DoStep", "fmi2GetFMUstate", "fmi2SetFMUstate",
        "fmi2FreeFMUstate", "fmi2SerializedFMUstateSize", "fmi2SerializeFMUstate",
        "fmi2DeSerializeFMUstate",
    )
    byte_type = ctypes.c_char

    @staticmethod
    def _load(md: ModelDescription, directory: Path, name: str) -> Any:
        return FMU2Slave(guid=md.guid, modelIdentifier=md.coSimulation.modelIdentifier,
                         unzipDirectory=str(directory), instanceName=name)

    def _callbacks(self) -> fmi2CallbackFunctions:
        record = self._record

        def logger(_env: object, _instance: bytes | None, status: int,
                   _category: bytes | None, message: bytes | None) -> None:
            record(status, message)

        callbacks = fmi2CallbackFunctions()
        callbacks.logger = fmi2CallbackLoggerTYPE(logger)
        callbacks.allocateMemory = _CALLOC
        callbacks.freeMemory = _FREE
        callbacks.stepFinished = fmi2StepFinishedTYPE()
        callbacks.componentEnvironment = None
        return callbacks

    def instantiate(self, name: str, guid: str, directory: Path) -> int | None:
        self._callback_functions = self._callbacks()  # kept alive as long as the instance
        return self.functions["fmi2Instantiate"](
            name.encode(),
            1,  # fmi2CoSimulation
            guid.encode(),
            (directory / "resources").as_uri().encode(),
            ctypes.byref(self._callback_functions),
            0,
            0,
        )

    def enter_initialization(self, comp: int, start_time: float, check: Check) -> None:
        fn = self.functions
        check("fmi2SetupExperiment", fn["fmi2SetupExperiment"](comp, 0, 0.0, start_time, 0, 0.0))
        check("fmi2EnterInitializationMode", fn["fmi2EnterInitializationMode"](comp))

    def time(self, comp: int, check: Check) -> float:
        t = ctypes.c_double()
        check("fmi2GetRealStatus",
              self.functions["fmi2GetRealStatus"](comp, fmi2LastSuccessfulTime, ctypes.byref(t)))
        return t.value


class Fmi3Api(FmiApi):
    """FMI 3.0 Co-Simulation (no Event Mode, no intermediate update)."""

    fmi_version = 3
    names = FunctionNames(
        "fmi3InstantiateCoSimulation", "fmi3ExitInitializationMode", "fmi3Terminate",
        "fmi3FreeInstance", "fmi3SetFloat64", "fmi3GetFloat64", "fmi3DoStep", "fmi3GetFMUState",
        "fmi3SetFMUState", "fmi3FreeFMUState", "fmi3SerializedFMUStateSize",
        "fmi3SerializeFMUState", "fmi3DeserializeFMUState",
    )
    byte_type = ctypes.c_uint8

    def __init__(self, md: ModelDescription, directory: Path, name: str, record: Record) -> None:
        super().__init__(md, directory, name, record)
        time = next(v for v in md.modelVariables if v.causality == "independent")
        self._time_vr = (ctypes.c_uint * 1)(time.valueReference)
        set_float64, get_float64, step = self.set_real, self.get_real, self.do_step
        # fmi3DoStep's out-arguments, written by every step and read by nobody.
        flags = (fmi3Boolean(), fmi3Boolean(), fmi3Boolean(), fmi3Float64())
        out = tuple(ctypes.byref(flag) for flag in flags)

        def set_real(comp: int, vrs: Any, n: int, values: Any) -> int:
            return set_float64(comp, vrs, n, values, n)

        def get_real(comp: int, vrs: Any, n: int, values: Any) -> int:
            return get_float64(comp, vrs, n, values, n)

        def do_step(comp: int, t: float, dt: float, no_set_prior: int) -> int:
            return step(comp, t, dt, no_set_prior, *out)

        self._flags = flags
        self.set_real, self.get_real, self.do_step = set_real, get_real, do_step

    @staticmethod
    def _load(md: ModelDescription, directory: Path, name: str) -> Any:
        return FMU3Slave(guid=md.guid, modelIdentifier=md.coSimulation.modelIdentifier,
                         unzipDirectory=str(directory), instanceName=name)

    def instantiate(self, name: str, guid: str, directory: Path) -> int | None:
        record = self._record

        def logger(_env: object, status: int, _category: bytes | None,
                   message: bytes | None) -> None:
            record(status, message)

        self._logger = fmi3LogMessageCallback(logger)  # kept alive as long as the instance
        self._intermediate_update = fmi3IntermediateUpdateCallback()
        return self.functions["fmi3InstantiateCoSimulation"](
            name.encode(),
            guid.encode(),
            str(directory / "resources").encode(),
            False,  # visible
            False,  # loggingOn
            False,  # eventModeUsed
            False,  # earlyReturnAllowed
            None,
            0,
            None,
            self._logger,
            self._intermediate_update,
        )

    def enter_initialization(self, comp: int, start_time: float, check: Check) -> None:
        check("fmi3EnterInitializationMode",
              self.functions["fmi3EnterInitializationMode"](comp, False, 0.0, start_time, False,
                                                            0.0))

    def time(self, comp: int, check: Check) -> float:
        t = (ctypes.c_double * 1)()
        check("fmi3GetFloat64", self.get_real(comp, self._time_vr, 1, t))
        return t[0]


#: The API of each ``fmiVersion`` of a model description.
FMI_APIS: dict[str, type[FmiApi]] = {"2.0": Fmi2Api, "3.0": Fmi3Api}
