"""Thin, low-overhead Python wrapper around the Quadrotor FMU (FMI 2.0 or 3.0 Co-Simulation).

The plant opens either build of the FMU (its ``fmiVersion`` says which, :mod:`fmu.fmi_api`)
with the same Python API. The per-tick path (``InputPort.set``, ``QuadrotorPlant.step``,
``QuadrotorPlant.read_outputs``) calls the FMU's ctypes functions directly with preallocated
buffers: one ``fmi2SetReal``, one ``fmi2DoStep`` and one ``fmi2GetReal`` (FMI 3.0:
``fmi3SetFloat64``, ``fmi3DoStep``, ``fmi3GetFloat64``).
"""

from __future__ import annotations

import atexit
import contextlib
import ctypes
import shutil
import tempfile
import zipfile
from collections import deque
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from types import TracebackType
from typing import Self

import fmpy
import numpy as np
from fmpy.model_description import ModelDescription

from fmu.build import ensure_fmu
from fmu.fmi_api import FMI_APIS, FmiApi

__all__ = [
    "INPUT_NAMES",
    "OUTPUT_NAMES",
    "PARAMETER_NAMES",
    "InputPort",
    "PlantError",
    "QuadrotorPlant",
    "open_fleet",
]

INPUT_NAMES: tuple[str, ...] = (
    "thrust",
    "torque_roll",
    "torque_pitch",
    "torque_yaw",
    "rotor_speed_residual",
    "dist_roll",
    "dist_pitch",
    "dist_yaw",
    "dist_x",
    "dist_y",
    "dist_z",
)
OUTPUT_NAMES: tuple[str, ...] = (
    "x",
    "y",
    "z",
    "vx",
    "vy",
    "vz",
    "phi",
    "theta",
    "psi",
    "phi_dot",
    "theta_dot",
    "psi_dot",
)
PARAMETER_NAMES: tuple[str, ...] = (
    "mass",
    "arm_length",
    "Ixx",
    "Iyy",
    "Izz",
    "Jr",
    "g",
    "x0",
    "y0",
    "z0",
    "h_internal",
)

_STATUS = ("OK", "WARNING", "DISCARD", "ERROR", "FATAL", "PENDING")
_WARNING = 1
_LOG_LINES = 32


class PlantError(RuntimeError):
    """An FMU call failed; the message includes the FMU's log lines."""


# --------------------------------------------------------------------------------------
# Unzipping (once per process and FMU file)
# --------------------------------------------------------------------------------------


@dataclass(frozen=True)
class _Unpacked:
    directory: Path
    model_description: ModelDescription
    value_refs: dict[str, int]


_UNPACKED: dict[tuple[Path, Path | None, int, int], _Unpacked] = {}
_TEMP_DIRS: list[Path] = []


def _cleanup_temp_dirs() -> None:
    while _TEMP_DIRS:
        shutil.rmtree(_TEMP_DIRS.pop(), ignore_errors=True)


atexit.register(_cleanup_temp_dirs)


def _unpack(fmu_path: Path, unzip_dir: Path | None) -> _Unpacked:
    """Extract ``fmu_path`` once per process (per target directory) and parse it."""
    fmu_path = Path(fmu_path).resolve()
    try:
        st = fmu_path.stat()
    except OSError as exc:
        raise PlantError(f"FMU not found: {fmu_path}") from exc
    key = (
        fmu_path,
        None if unzip_dir is None else Path(unzip_dir).resolve(),
        st.st_mtime_ns,
        st.st_size,
    )
    cached = _UNPACKED.get(key)
    if cached is not None:
        return cached
    if unzip_dir is None:
        directory = Path(tempfile.mkdtemp(prefix="formation-sil-fmu-"))
        _TEMP_DIRS.append(directory)
    else:
        directory = Path(unzip_dir)
        directory.mkdir(parents=True, exist_ok=True)
    try:
        with zipfile.ZipFile(fmu_path) as zf:
            zf.extractall(directory)
        md = fmpy.read_model_description(str(directory), validate=False)
    except (OSError, zipfile.BadZipFile, ValueError) as exc:
        raise PlantError(f"Cannot unpack FMU {fmu_path}: {exc}") from exc
    if md.fmiVersion not in FMI_APIS:
        raise PlantError(f"FMU {fmu_path} is FMI {md.fmiVersion}: only FMI "
                         f"{' and '.join(FMI_APIS)} are opened")
    if md.coSimulation is None:
        raise PlantError(f"FMU {fmu_path} does not support Co-Simulation")
    refs = {v.name: v.valueReference for v in md.modelVariables}
    missing = [n for n in (*INPUT_NAMES, *OUTPUT_NAMES, *PARAMETER_NAMES) if n not in refs]
    if missing:
        raise PlantError(f"FMU {fmu_path} lacks the variables {missing}")
    unpacked = _Unpacked(directory, md, refs)
    _UNPACKED[key] = unpacked
    return unpacked


def _vr_array(refs: Sequence[int]) -> ctypes.Array[ctypes.c_uint]:
    return (ctypes.c_uint * len(refs))(*refs)


# --------------------------------------------------------------------------------------
# Input port
# --------------------------------------------------------------------------------------


class InputPort:
    """A fixed set of FMU inputs written with a single ``fmi2SetReal`` (``fmi3SetFloat64``).

    Created by :meth:`QuadrotorPlant.bind_inputs`; value references are resolved once.
    """

    __slots__ = ("_buffer", "_n", "_plant", "_set_real", "_view", "_vrs", "names")

    def __init__(self, plant: QuadrotorPlant, names: Sequence[str], refs: Sequence[int]) -> None:
        self._plant = plant
        self._set_real = plant._set_real
        self.names: tuple[str, ...] = tuple(names)
        self._vrs = _vr_array(refs)
        self._n = len(refs)
        self._buffer = (ctypes.c_double * len(refs))()
        self._view = np.ctypeslib.as_array(self._buffer)

    def set(self, values: Sequence[float] | np.ndarray) -> None:
        """Write the bound inputs (in the order given to ``bind_inputs``).

        Parameters
        ----------
        values
            One value per bound input.

        Raises
        ------
        PlantError
            If the plant is closed or the FMU rejects the values.
        ValueError
            If the number of values does not match.
        """
        comp = self._plant._comp
        if comp is None:
            raise PlantError(f"plant '{self._plant.name}' is closed")
        self._view[:] = values
        status = self._set_real(comp, self._vrs, self._n, self._buffer)
        if status > _WARNING:
            raise self._plant._error(self._plant._api.names.set, status)


# --------------------------------------------------------------------------------------
# Plant
# --------------------------------------------------------------------------------------


class QuadrotorPlant:
    """One instance of the Quadrotor FMU, FMI 2.0 or FMI 3.0.

    Parameters
    ----------
    fmu_path
        Path of the ``.fmu`` (either version: its ``fmiVersion`` says which); None builds (or
        reuses) the FMI 2.0 one via :func:`fmu.build.ensure_fmu`.
    name
        FMU instance name (appears in log messages).
    parameters
        Parameter values by name (see ``PARAMETER_NAMES``); unspecified ones keep their
        defaults.
    start_time
        Simulation start time [s].
    unzip_dir
        Directory to extract the FMU into; by default a per-process temporary directory
        (removed at exit) is used. Either way the FMU is extracted only once per process.

    Raises
    ------
    PlantError
        If the FMU cannot be instantiated or rejects the parameters; the message carries
        the FMU's log (e.g. the name of the offending parameter). The instance is freed.
    """

    def __init__(
        self,
        fmu_path: Path | None = None,
        *,
        name: str = "uav1",
        parameters: Mapping[str, float] | None = None,
        start_time: float = 0.0,
        unzip_dir: Path | None = None,
    ) -> None:
        self.name = name
        self._comp: int | None = None
        self._slave: object | None = None
        self._log: deque[str] = deque(maxlen=_LOG_LINES)
        self._time = float(start_time)

        unpacked = _unpack(ensure_fmu() if fmu_path is None else Path(fmu_path), unzip_dir)
        self._refs = unpacked.value_refs
        md = unpacked.model_description

        params = dict(parameters or {})
        unknown = sorted(set(params) - set(PARAMETER_NAMES))
        if unknown:
            raise PlantError(f"unknown parameter(s) {unknown}; valid: {list(PARAMETER_NAMES)}")

        try:
            api = FMI_APIS[md.fmiVersion](md, unpacked.directory, name, self._record)
        except Exception as exc:  # fmpy raises plain Exception for load failures
            raise PlantError(f"cannot load the FMU binary: {exc}") from exc
        self._api: FmiApi = api
        self._slave = slave = api.slave
        self._set_real = api.set_real
        self._get_real = api.get_real
        self._do_step = api.do_step
        fn, names = api.functions, api.names

        comp = api.instantiate(name, md.guid, unpacked.directory)
        if not comp:
            self._release_library()
            raise self._error(names.instantiate, None)
        slave.component = comp
        self._comp = comp

        try:
            api.enter_initialization(comp, self._time, self._check)
            if params:
                keys = list(params)
                values = (ctypes.c_double * len(keys))(*(float(params[n]) for n in keys))
                vrs = _vr_array([self._refs[n] for n in keys])
                self._check(names.set, self._set_real(comp, vrs, len(keys), values))
            self._check(names.exit_initialization, fn[names.exit_initialization](comp))
        except BaseException:
            self._free()
            raise

        self._out_vrs = _vr_array([self._refs[n] for n in OUTPUT_NAMES])
        self._out_buffer = (ctypes.c_double * len(OUTPUT_NAMES))()
        self._out_view = np.ctypeslib.as_array(self._out_buffer)

    # ---------------------------------------------------------------- internals

    def _record(self, status: int, message: bytes | None) -> None:
        """Keep one FMU log message (the FMU's logger callback)."""
        label = _STATUS[status] if 0 <= status < len(_STATUS) else str(status)
        text = (message or b"").decode("utf-8", "replace")
        self._log.append(f"[{label}] {text}")

    def _error(self, function: str, status: int | None) -> PlantError:
        label = (
            ""
            if status is None
            else f" with status {_STATUS[status] if 0 <= status < 6 else status}"
        )
        lines = list(self._log)
        self._log.clear()
        detail = ("\n  " + "\n  ".join(lines)) if lines else " (no FMU log message)"
        return PlantError(f"{function} failed for instance '{self.name}'{label}:{detail}")

    def _check(self, function: str, status: int) -> None:
        if status > _WARNING:
            raise self._error(function, status)

    def _release_library(self) -> None:
        slave, self._slave = self._slave, None
        if slave is not None:
            self._api.free_library()

    def _free(self) -> None:
        comp, self._comp = self._comp, None
        if comp is not None and self._slave is not None:
            self._api.functions[self._api.names.free_instance](comp)
        self._release_library()

    def _require_open(self) -> int:
        comp = self._comp
        if comp is None:
            raise PlantError(f"plant '{self.name}' is closed")
        return comp

    # ---------------------------------------------------------------- public API

    @property
    def fmi_version(self) -> int:
        """The FMI version of the FMU this plant runs (2 or 3)."""
        return self._api.fmi_version

    @property
    def time(self) -> float:
        """Current simulation time [s] (the last communication point)."""
        return self._time

    @property
    def log_lines(self) -> list[str]:
        """FMU log messages not yet reported in an exception (most recent last)."""
        return list(self._log)

    def value_reference(self, name: str) -> int:
        """Return the value reference of variable ``name``.

        Parameters
        ----------
        name
            FMI variable name.

        Returns
        -------
        int
            Its value reference.
        """
        try:
            return self._refs[name]
        except KeyError:
            raise KeyError(f"no FMU variable named {name!r}") from None

    def bind_inputs(self, names: Sequence[str]) -> InputPort:
        """Bind a set of inputs to be written together on the hot path.

        Parameters
        ----------
        names
            Input names, a subset of ``INPUT_NAMES`` in any order.

        Returns
        -------
        InputPort
            Port whose ``set(values)`` does one ``fmi2SetReal`` (``fmi3SetFloat64``).

        Raises
        ------
        ValueError
            If a name is not an input or is repeated.
        """
        names = list(names)
        bad = [n for n in names if n not in INPUT_NAMES]
        if bad:
            raise ValueError(f"not FMU inputs: {bad}; valid: {list(INPUT_NAMES)}")
        if len(set(names)) != len(names):
            raise ValueError(f"duplicate input names in {names}")
        return InputPort(self, names, [self._refs[n] for n in names])

    def step(self, dt: float) -> None:
        """Advance the plant by one communication step.

        Parameters
        ----------
        dt
            Communication step size [s] (>= h_internal).

        Raises
        ------
        PlantError
            If the FMU rejects the step (non-finite input, h_internal > dt, ...); the
            state and time are then unchanged.
        """
        comp = self._comp
        if comp is None:
            raise PlantError(f"plant '{self.name}' is closed")
        status = self._do_step(comp, self._time, dt, 1)
        if status > _WARNING:
            raise self._error(self._api.names.do_step, status)
        self._time += dt

    def read_outputs(self, out: np.ndarray | None = None) -> np.ndarray:
        """Read the 12 outputs (``OUTPUT_NAMES`` order) with one ``fmi2GetReal`` (FMI 3.0: one
        ``fmi3GetFloat64``).

        Parameters
        ----------
        out
            Optional float64 array of shape (12,) to write into.

        Returns
        -------
        numpy.ndarray
            ``out`` if given, else a new array.
        """
        comp = self._comp
        if comp is None:
            raise PlantError(f"plant '{self.name}' is closed")
        status = self._get_real(comp, self._out_vrs, 12, self._out_buffer)
        if status > _WARNING:
            raise self._error(self._api.names.get, status)
        if out is None:
            return self._out_view.copy()
        out[:] = self._out_view
        return out

    def get(self, names: Sequence[str]) -> np.ndarray:
        """Read arbitrary variables by name (not meant for the hot path).

        Parameters
        ----------
        names
            Variable names (inputs, outputs or parameters).

        Returns
        -------
        numpy.ndarray
            Their current values.
        """
        comp = self._require_open()
        vrs = _vr_array([self.value_reference(n) for n in names])
        values = (ctypes.c_double * len(vrs))()
        self._check(self._api.names.get, self._get_real(comp, vrs, len(vrs), values))
        return np.array(values[:], dtype=np.float64)

    def snapshot(self) -> bytes:
        """Serialize the complete FMU state (state, inputs, parameters, time).

        Returns
        -------
        bytes
            Opaque blob for :meth:`restore` (same FMU binary only).
        """
        comp = self._require_open()
        fn, names = self._api.functions, self._api.names
        state = ctypes.c_void_p()
        self._check(names.get_state, fn[names.get_state](comp, ctypes.byref(state)))
        try:
            size = ctypes.c_size_t()
            self._check(
                names.serialized_size,
                fn[names.serialized_size](comp, state, ctypes.byref(size)),
            )
            buffer = (self._api.byte_type * size.value)()
            self._check(names.serialize, fn[names.serialize](comp, state, buffer, size))
            return bytes(buffer)
        finally:
            fn[names.free_state](comp, ctypes.byref(state))

    def restore(self, blob: bytes) -> None:
        """Restore a state produced by :meth:`snapshot` (of this or another instance).

        Parameters
        ----------
        blob
            Serialized FMU state.

        Raises
        ------
        PlantError
            If the blob is not a valid state of this FMU.
        """
        comp = self._require_open()
        fn, names = self._api.functions, self._api.names
        blob = bytes(blob)
        buffer = (self._api.byte_type * len(blob)).from_buffer_copy(blob)
        state = ctypes.c_void_p()
        self._check(
            names.deserialize,
            fn[names.deserialize](comp, buffer, len(blob), ctypes.byref(state)),
        )
        try:
            self._check(names.set_state, fn[names.set_state](comp, state))
        finally:
            fn[names.free_state](comp, ctypes.byref(state))
        self._time = self._api.time(comp, self._check)

    def close(self) -> None:
        """Terminate and free the FMU instance (idempotent)."""
        comp = self._comp
        if comp is None:
            return
        if self._slave is not None:
            self._api.functions[self._api.names.terminate](comp)
        self._free()

    @property
    def closed(self) -> bool:
        """True once :meth:`close` has been called."""
        return self._comp is None

    def __enter__(self) -> Self:
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()

    def __del__(self) -> None:
        with contextlib.suppress(Exception):  # never raise from a finalizer
            self.close()

    def __repr__(self) -> str:
        state = "closed" if self._comp is None else f"t={self._time:g}"
        return f"QuadrotorPlant(name={self.name!r}, {state})"


def open_fleet(
    n: int,
    fmu_path: Path | None = None,
    parameters: Sequence[Mapping[str, float]] | Mapping[str, float] | None = None,
) -> list[QuadrotorPlant]:
    """Create ``n`` independent plants from one FMU (unzipped once).

    Parameters
    ----------
    n
        Number of instances (named ``uav1`` ... ``uavN``).
    fmu_path
        FMU path (FMI 2.0 or 3.0); None builds/reuses the FMI 2.0 one via
        :func:`fmu.build.ensure_fmu`.
    parameters
        Either one mapping applied to all instances, or a sequence of ``n`` mappings.

    Returns
    -------
    list of QuadrotorPlant
        The instances; on failure the ones already created are closed.
    """
    if n < 0:
        raise ValueError("n must be >= 0")
    if parameters is None or isinstance(parameters, Mapping):
        per_uav: list[Mapping[str, float] | None] = [parameters] * n
    else:
        per_uav = list(parameters)
        if len(per_uav) != n:
            raise ValueError(f"got {len(per_uav)} parameter sets for {n} UAVs")
    path = ensure_fmu() if fmu_path is None else Path(fmu_path)
    fleet: list[QuadrotorPlant] = []
    try:
        for i, params in enumerate(per_uav):
            fleet.append(QuadrotorPlant(path, name=f"uav{i + 1}", parameters=params))
    except BaseException:
        for plant in fleet:
            plant.close()
        raise
    return fleet
