"""Run a formation's SSP system in OSP libcosim (``libcosimpy``), no master of ours.

libcosim loads the archive itself (``CosimExecution.from_ssp_file``: its SSP parser, its FMU
loader, its fixed-step algorithm, which is Jacobi: every slave steps from ``t_n`` on the
values exchanged at ``t_n``).  :class:`LibcosimMaster` gives it the interface of
:class:`fmu.ssp_master.SystemMaster` (``get``, ``fed``, ``step``, ``variable_names``), read
through libcosim's observers, so that :func:`sil.simulation.system_run.fly_system` records and
logs a libcosim flight as it does its own (``sil fmu run-system --engine libcosim``).

What the observers give: the last-value observer holds every variable after each step (an
input: the value the step was taken on); nothing before the first step, so the values at
``t = 0`` are read from a time-series observer after it (:meth:`LibcosimMaster.get` takes
that first step ahead of time, once).  libcosim counts time in integer nanoseconds: the step
sizes it hands the FMUs are differences of such times converted to seconds, which differ from
``T_R / k`` in their last bits.  libcosim runs FMI 2.0 only: the system of ``sil fmu
export-system`` holds the FMI 2.0 builds.
"""

from __future__ import annotations

import ctypes
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from fmu.ssp import SystemStructure, read_ssp
from fmu.ssp_master import SystemRunError

__all__ = ["LibcosimMaster"]

_REAL, _INTEGER = 0, 1  # libcosim's variable types


def _first_sample(observer: Any, slave: int, ref: int, integer: bool) -> float:
    """The value a time-series observer recorded at step 0 (libcosimpy's own reader drops a
    sample whose step number is 0)."""
    from libcosimpy._internal import libcosimc, wrap_function

    c_type = ctypes.c_int if integer else ctypes.c_double
    value, step, time = c_type(), ctypes.c_int64(), ctypes.c_int64()
    read = wrap_function(
        lib=libcosimc(), restype=ctypes.c_int64,
        funcname=("cosim_observer_slave_get_integer_samples" if integer
                  else "cosim_observer_slave_get_real_samples"),
        argtypes=[ctypes.c_void_p, ctypes.c_int, ctypes.c_uint32, ctypes.c_int64,
                  ctypes.c_size_t, ctypes.POINTER(c_type), ctypes.POINTER(ctypes.c_int64),
                  ctypes.POINTER(ctypes.c_int64)])
    got = read(ctypes.cast(observer.ptr(), ctypes.c_void_p), slave, ref, 0, 1,
               ctypes.byref(value), ctypes.byref(step), ctypes.byref(time))
    if got != 1 or step.value != 0:
        raise SystemRunError(f"libcosim recorded no value at t = 0 of slave {slave}")
    return float(value.value)


class LibcosimMaster:
    """An SSP archive run by libcosim, read as :class:`fmu.ssp_master.SystemMaster` is.

    Parameters
    ----------
    path : Path
        The ``.ssp``.
    step_size_s : float, optional
        The communication step (default: the archive's), a whole number of nanoseconds.

    Raises
    ------
    ImportError
        ``libcosimpy`` is not installed.
    fmu.ssp.SspError
        The archive is not a readable system.
    SystemRunError
        libcosim refuses it.
    """

    order = "jacobi"

    def __init__(self, path: Path, step_size_s: float | None = None) -> None:
        from libcosimpy.CosimExecution import CosimExecution
        from libcosimpy.CosimLogging import CosimLogLevel, log_output_level
        from libcosimpy.CosimObserver import CosimObserver

        self.system: SystemStructure = read_ssp(path)
        self.step_size_s = self.system.step_size_s if step_size_s is None else step_size_s
        step_ns = round(self.step_size_s * 1e9)
        if step_ns < 1 or abs(step_ns * 1e-9 - self.step_size_s) > 1e-6 * self.step_size_s:
            raise ValueError(f"a step of {self.step_size_s!r} s is no whole number of ns")
        log_output_level(CosimLogLevel.ERROR)
        try:
            self._execution = CosimExecution.from_ssp_file(
                str(path), None if step_size_s is None else step_ns)
        except Exception as exc:  # libcosimpy raises bare exceptions with libcosim's message
            raise SystemRunError(f"libcosim cannot load {path}: {exc}") from None
        self._last = CosimObserver.create_last_value()
        self._series = CosimObserver.create_time_series()
        self._execution.add_observer(self._last)
        self._execution.add_observer(self._series)
        self._slaves: dict[str, tuple[int, dict[str, tuple[int, bool]]]] = {}
        for component in self.system.components:
            index = self._execution.slave_index_from_instance_name(component.name)
            if index is None:
                raise SystemRunError(f"libcosim has no slave {component.name}")
            variables = {v.name.decode(): (int(v.reference), v.type == _INTEGER)
                         for v in self._execution.slave_variables(index)
                         if v.type in (_REAL, _INTEGER)}
            self._slaves[component.name] = (index, variables)
            for ref, integer in variables.values():
                self._series.start_time_series(index, ref, _type(integer))
        self.steps = 0
        self._ahead = False  # the first step taken ahead, for the values at t = 0

    @property
    def time_s(self) -> float:
        """The communication point reached."""
        return self.steps * self.step_size_s

    def variable_names(self, component: str) -> list[str]:
        """Every Real and Integer variable of ``component``."""
        return list(self._slaves[component][1])

    def _advance(self) -> None:
        if not self._execution.step():
            raise SystemRunError(f"libcosim failed the step from t = {self.time_s:.6g} s")

    def get(self, component: str, names: Sequence[str]) -> list[float]:
        """The values of ``names`` of ``component`` at :attr:`time_s`."""
        index, variables = self._slaves[component]
        if self.steps == 0:
            if not self._ahead:
                self._advance()
                self._ahead = True
            return [_first_sample(self._series, index, *variables[n]) for n in names]
        reals = [variables[n][0] for n in names if not variables[n][1]]
        integers = [variables[n][0] for n in names if variables[n][1]]
        real_values = iter(self._last.last_real_values(index, reals) if reals else ())
        integer_values = iter(self._last.last_integer_values(index, integers)
                              if integers else ())
        return [float(next(integer_values) if variables[n][1] else next(real_values))
                for n in names]

    def fed(self, component: str, names: Sequence[str]) -> list[float]:
        """The inputs ``names`` of ``component`` the last step was taken on."""
        if self.steps == 0:
            raise SystemRunError("no step taken yet")
        return self.get(component, names)

    def step(self) -> None:
        """One communication step (libcosim's Jacobi algorithm)."""
        if self._ahead:
            self._ahead = False
        else:
            self._advance()
        if self.steps == 0:
            for index, variables in self._slaves.values():
                for ref, integer in variables.values():
                    self._series.stop_time_series(index, ref, _type(integer))
        self.steps += 1

    def close(self) -> None:
        """Free libcosim's execution (and its FMU instances)."""
        self._execution = None  # type: ignore[assignment]
        self._last = self._series = None  # type: ignore[assignment]

    def __enter__(self) -> LibcosimMaster:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _type(integer: bool) -> Any:
    from libcosimpy.CosimEnums import CosimVariableType

    return CosimVariableType.INTEGER if integer else CosimVariableType.REAL
