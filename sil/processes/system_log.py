"""``sil fmu run-system``: fly an exported SSP system with our master and log it as a run.

The log is a run's (:func:`sil.processes.recorder_node.open_run_log`: the configuration the
archive carries, the scenario attached, the Foxglove views), written by its own process
(:class:`~sil.logs.log_process.LogProcess`) from the publications of
:func:`sil.simulation.system_run.fly_system`, so that ``sil info``, ``sil replay`` and the
plots read it as they read any run.  The run's metadata says who flew it (``flown_by``: ``sil
fmu run-system``), the archive and the master's order.  An FMU that fails mid-flight ends the
log with a ``stopped`` event naming it (exit 1, as a run that did not complete); Ctrl-C stops
it between two ticks and leaves a complete log.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

__all__ = ["log_system_run"]

_EXIT_INTERRUPTED = 130


def log_system_run(path: Path, log_path: Path, order: str, substeps: int | None, engine: str,
                   duration_s: float | None, metadata: dict[str, Any], as_json: bool) -> int:
    """Fly the system at ``path`` (``order``, ``substeps``, ``engine``, ``duration_s``: as
    :func:`~sil.simulation.system_run.fly_system`), log it to ``log_path`` and print its
    summary.

    Returns
    -------
    int
        The summary's status (0: completed), 130 when interrupted.

    Raises
    ------
    ValueError
        Not a system of ``sil fmu export-system``, or its log cannot start (one line).
    fmu.ssp.SspError, fmu.ssp_master.SystemRunError
        An archive or an FMU that cannot be loaded (before the log starts).
    """
    from fmu.ssp import read_ssp
    from fmu.ssp_master import SystemRunError
    from sil.logs.log_process import LogProcess
    from sil.logs.recording import RecordingError
    from sil.logs.run_summary import print_summary
    from sil.processes.recorder_node import open_run_log
    from sil.processes.stop_signals import StopRequest, catching_stop_signals
    from sil.simulation.system_run import flown_ticks, fly_system, read_system_spec
    from sil.wire.protocol import event_payload

    spec, system = read_system_spec(path), read_ssp(path)
    tuning = spec.tuning_object()
    flown_ticks(system, tuning.translational_period_s, duration_s)  # before the log starts
    if duration_s is not None:  # the log says what was flown
        spec = dataclasses.replace(spec, duration_s=duration_s)
    step_s = system.step_size_s if substeps is None else tuning.attitude_period_s / substeps
    metadata["run"].update(
        flown_by=f"sil fmu run-system: {engine}, {order}, {1e3 * step_s:g} ms steps",
        system=str(path), order=order, engine=engine)
    try:
        log = LogProcess(open_run_log(log_path, spec, metadata))
    except RecordingError as exc:
        raise ValueError(str(exc)) from None
    stop = StopRequest()
    flown = [0]  # the ticks logged so far
    period = tuning.translational_period_s

    def sink(tick: int, publications: list) -> None:
        if stop.is_set():
            raise KeyboardInterrupt
        log.add_tick(tick, publications)
        flown[0] = tick + 1

    interrupted = False
    try:
        with catching_stop_signals(stop):
            fly_system(path, order, sink, duration_s, substeps, engine)
    except SystemRunError as exc:
        t = flown[0] * period
        log.add(flown[0], "event", event_payload(t, "stopped", str(exc)))
        log.add(flown[0], "event", event_payload(t, "end", "stopped"))
    except KeyboardInterrupt:
        interrupted = True
    finally:
        log.close()
    code = print_summary(log_path, as_json)
    return _EXIT_INTERRUPTED if interrupted else code
