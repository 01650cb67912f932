"""The study's engine on Dask distributed: one task per missing (sample, controller), rows
stored by the client as each flight finishes.

Without a scheduler address a :class:`distributed.LocalCluster` is started, one worker process
per core (or ``workers``), one thread each (a flight is one process's work: the GIL would
serialise threads).  With ``tcp://HOST:8786`` the study is a client of that cluster (``dask
scheduler`` and ``dask worker`` processes on any hosts, the Kubernetes operator, dask-jobqueue);
its workers need this package, the same version, importable.

- **Resume**: what the directory's rows hold is not flown again (:class:`~.store.StudyStore`).
- **A killed worker**: the scheduler re-runs its task on another worker while the task has
  been on fewer than ``distributed.scheduler.allowed-failures`` + 1 dying workers (set to
  :data:`ALLOWED_FAILURES` for the local cluster; a remote scheduler has its own setting,
  3 by default).  Beyond it the task ends in ``KilledWorker`` and the client submits it again,
  up to :data:`MAX_SUBMISSIONS` times in all; a flight that still kills every worker it is
  given is a row (``error: KilledWorker ...``), as any flight's error is, and the study goes on.
- **Ctrl-C** (or SIGTERM through ``sil``): the study stops, what is stored stays, one line says
  how to resume.
- **The plant FMU** is built by the client before anything is submitted; a worker on this
  host uses it, a worker on another host (where the path does not exist) builds its own in its
  own cache (:func:`fmu.build.build_fmu`: workers of one host building at once each compile
  in a temporary directory and rename the same FMU into place atomically, so none sees a
  partial one; the cost is one compilation per worker, once per source revision).
- **Deterministic**: a row depends on nothing but the study, its sample and its controller,
  whatever worker flies it and in whatever order.
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
import os
import signal
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TextIO

from sil.study.robustness_spec import StudyError, StudySpec
from sil.study.sample_flight import error_row, fly_sample
from sil.study.store import StudyStore

__all__ = ["ALLOWED_FAILURES", "MAX_SUBMISSIONS", "StudyRun", "fly_task", "run_study"]

#: The local cluster's ``distributed.scheduler.allowed-failures``: a task is re-run after this
#: many of its workers died under it (Dask's default is 3; a study on a machine whose workers
#: are killed now and then, by the out-of-memory killer or a user, should outlive more).
ALLOWED_FAILURES = 10
#: The local cluster's Dask configuration (its workers get it from their nanny):
#: ``allowed-failures`` as :data:`ALLOWED_FAILURES`, and the workers' statistical profiler off.
#: That profiler samples the flying thread every 10 ms and keeps a call tree per second for an
#: hour (``profile.cycle`` x 3600 in ``Worker.profile_history``); a flight's many distinct
#: stacks made a worker grow 5 MiB per 100 three-second flights and 14 MiB per 100 study
#: flights, and the sampling took CPU from the flight.  A remote cluster's workers are
#: started with ``DASK_DISTRIBUTED__WORKER__PROFILE__ENABLED=False`` for the same
#: (``docs/robustness.md``).
LOCAL_CLUSTER_CONFIG: dict[str, Any] = {
    "distributed.scheduler.allowed-failures": ALLOWED_FAILURES,
    "distributed.worker.profile.enabled": False,
}
#: The most times the client submits a task whose workers kept dying (``KilledWorker``).
MAX_SUBMISSIONS = 3
#: Seconds to wait for a remote scheduler to answer.
CONNECT_TIMEOUT_S = 20.0


@dataclass
class StudyRun:
    """What one run of the engine did.

    Attributes
    ----------
    total : int
        Rows of the whole study (samples x controllers).
    stored_before : int
        Rows already stored when it started (not flown again).
    flown : int
        Rows stored by this run.
    errors, crashes : int
        Of those, flights that raised (``error:`` rows) and flights that lost a vehicle.
    flying_s : float
        Wall seconds from the first submission to the last row stored.
    first_row_s : float
        Wall seconds from the first submission to the first row stored (the workers' start:
        their first flight imports the flight's modules).
    interrupted : bool
        Stopped by Ctrl-C before the end.
    workers : int
        Workers of the cluster when the flights were submitted.
    """

    total: int
    stored_before: int
    flown: int = 0
    errors: int = 0
    crashes: int = 0
    flying_s: float = 0.0
    first_row_s: float = 0.0
    interrupted: bool = False
    workers: int = 0

    @property
    def stored(self) -> int:
        """Rows stored now."""
        return self.stored_before + self.flown


def _rss_mib() -> float:
    """This process's resident memory [MiB] (``/proc``; NaN where there is none)."""
    try:
        for line in Path("/proc/self/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    except OSError:
        pass
    return math.nan


def fly_task(study: StudySpec, sample: int, controller: str,
             fmu_path: str) -> tuple[dict[str, Any], float, str, float]:
    """The task a worker runs: ``(row, wall seconds of the flight, worker, RSS MiB after)``."""
    from distributed import get_worker

    path = Path(fmu_path)
    if not path.is_file():  # a worker on another host: its own build, once per source revision
        from fmu.build import ensure_fmu

        path = ensure_fmu()
    started = time.perf_counter()
    row = fly_sample(study, sample, controller, path)
    wall = time.perf_counter() - started
    try:
        worker = get_worker().address
    except ValueError:  # not on a worker (called directly)
        worker = f"pid {os.getpid()}"
    return row, wall, worker, _rss_mib()


def _start_client(scheduler: str | None, workers: int | None) -> tuple[Any, Any]:
    """``(client, cluster or None)``: a client of ``scheduler``, or of a new local cluster."""
    import dask
    from distributed import Client, LocalCluster

    if scheduler is not None:
        try:
            return Client(scheduler, timeout=CONNECT_TIMEOUT_S), None
        except (OSError, TimeoutError, ValueError) as exc:
            raise StudyError(f"--scheduler {scheduler}: cannot reach it ({exc})") from None
    # The workers start with SIGINT ignored (inherited): a terminal's Ctrl-C reaches the whole
    # process group, and the study, not each worker, stops them (and says so, once).
    main = threading.current_thread() is threading.main_thread()
    previous = signal.signal(signal.SIGINT, signal.SIG_IGN) if main else None
    try:
        with dask.config.set(LOCAL_CLUSTER_CONFIG):
            cluster = LocalCluster(n_workers=workers or os.cpu_count() or 1,
                                   threads_per_worker=1, processes=True,
                                   dashboard_address=None, silence_logs=logging.ERROR)
    finally:
        if main:
            signal.signal(signal.SIGINT, previous)
    return Client(cluster), cluster


class _Progress:
    """A bar with an ETA on a terminal; otherwise one line per finished batch."""

    def __init__(self, run: StudyRun, missing: int, out: TextIO, terminal: bool | None) -> None:
        from rich.console import Console

        self.run, self.missing, self.out = run, missing, out
        console = Console(file=out)
        self.terminal = console.is_terminal if terminal is None else terminal
        self.started = time.perf_counter()
        self._bar: Any = None
        if self.terminal:
            from rich.progress import (
                BarColumn,
                MofNCompleteColumn,
                Progress,
                TextColumn,
                TimeElapsedColumn,
                TimeRemainingColumn,
            )

            self._bar = Progress(TextColumn("sil study"), BarColumn(), MofNCompleteColumn(),
                                 TextColumn("{task.fields[note]}"), TimeElapsedColumn(),
                                 TextColumn("ETA"), TimeRemainingColumn(), console=console,
                                 transient=False)
            self._task = self._bar.add_task("flights", total=missing, note="")
            self._bar.start()

    def flight(self) -> None:
        if self._bar is not None:
            note = f"{self.run.crashes} crashed, {self.run.errors} errors"
            self._bar.update(self._task, completed=self.run.flown, note=note)

    def batch(self) -> None:
        if self._bar is not None:
            return
        run = self.run
        elapsed = time.perf_counter() - self.started
        rate = run.flown / elapsed if elapsed > 0 else 0.0
        left = self.missing - run.flown
        eta = _duration(left / rate) if rate > 0 else "?"
        print(f"sil study: {run.stored}/{run.total} rows ({100 * run.stored / run.total:.1f} %), "
              f"{run.crashes} with a crash, {run.errors} errors; {rate:.2f} flights/s; "
              f"ETA {eta}", file=self.out, flush=True)

    def close(self) -> None:
        if self._bar is not None:
            self._bar.stop()


def _duration(seconds: float) -> str:
    whole = round(seconds)
    hours, rest = divmod(whole, 3600)
    return f"{hours}h{rest // 60:02d}m" if hours else f"{rest // 60}m{rest % 60:02d}s"


def run_study(study: StudySpec, directory: Path, *, scheduler: str | None = None,
              workers: int | None = None, row_format: str = "csv", out: TextIO = sys.stderr,
              terminal: bool | None = None, batch_size: int | None = None,
              on_start: Callable[[Any], None] | None = None) -> StudyRun:
    """Fly what the study ``directory`` is missing; store each row as its flight finishes.

    Parameters
    ----------
    study : StudySpec
        Checked (:meth:`StudySpec.check`).
    directory : Path
        New, empty, or the same study's (to resume it).
    scheduler : str, optional
        ``tcp://HOST:PORT`` of a Dask scheduler (default: a local cluster).
    workers : int, optional
        The local cluster's worker processes (default: one per core).
    row_format : {"csv", "parquet"}
    out : text stream
        Where progress goes.
    terminal : bool, optional
        Force the progress bar on or off (default: on when ``out`` is a terminal).
    batch_size : int, optional
        Rows per batch (a summary line, a Parquet part); default: about a twentieth of what is
        missing, 1 to 100.
    on_start : callable, optional
        Called with the client once the flights are submitted (benchmarks sample the workers).

    Returns
    -------
    StudyRun
        With ``interrupted`` set when Ctrl-C stopped it.

    Raises
    ------
    StudyError
        A directory that is not this study's, a scheduler that does not answer, or a task that
        failed on a worker for a reason other than a flight's (e.g. the package missing there).
    """
    store = StudyStore.open(directory, study, row_format)
    try:
        return _fly_missing(study, store, scheduler, workers, out, terminal, batch_size,
                            on_start)
    finally:
        store.close()


def _fly_missing(study: StudySpec, store: StudyStore, scheduler: str | None,
                 workers: int | None, out: TextIO, terminal: bool | None,
                 batch_size: int | None, on_start: Callable[[Any], None] | None) -> StudyRun:
    from fmu.build import ensure_fmu

    wanted = [(s, c) for s in range(study.samples) for c in study.controllers]
    missing = [key for key in wanted if key not in store.done]
    run = StudyRun(total=len(wanted), stored_before=len(wanted) - len(missing))
    if not missing:
        return run
    batch = batch_size or max(1, min(100, math.ceil(len(missing) / 20)))
    fmu_path = str(ensure_fmu())
    digest = hashlib.sha256(json.dumps(study.to_mapping(), sort_keys=True).encode()).hexdigest()
    client, cluster = _start_client(scheduler, workers)
    progress: _Progress | None = None
    try:
        from distributed import as_completed

        def submit(index: int, attempt: int) -> Any:
            sample, controller = missing[index]
            return client.submit(fly_task, study, sample, controller, fmu_path,
                                 key=f"sil-study-{digest[:16]}-{sample}-{controller}-{attempt}",
                                 priority=-index)

        attempts = dict.fromkeys(range(len(missing)), 1)
        started = time.perf_counter()
        futures = {submit(i, 1): i for i in range(len(missing))}
        run.workers = len(client.scheduler_info(n_workers=-1).get("workers", {}))
        if on_start is not None:
            on_start(client)
        progress = _Progress(run, len(missing), out, terminal)
        pending = as_completed(list(futures))
        for future in pending:
            index = futures.pop(future)
            row = _row_of(future, study, missing[index], attempts[index])
            if row is None:  # its workers died: again, a new key
                attempts[index] += 1
                again = submit(index, attempts[index])
                futures[again] = index
                pending.add(again)
                continue
            store.add(*row)
            run.flown += 1
            run.errors += row[0]["stop_reason"].startswith("error:")
            run.crashes += row[0]["crashed"] > 0
            run.flying_s = time.perf_counter() - started
            run.first_row_s = run.first_row_s or run.flying_s
            progress.flight()
            if run.flown % batch == 0 or not futures:
                store.end_batch()
                progress.batch()
    except KeyboardInterrupt:
        run.interrupted = True
    finally:
        if progress is not None:
            progress.close()
        _close(client, cluster)
    return run


def _row_of(future: Any, study: StudySpec, key: tuple[int, str],
            attempt: int) -> tuple[dict[str, Any], float, str, float] | None:
    """A finished task's ``(row, wall_s, worker, rss_mib)``; ``None`` to submit it again.

    Raises
    ------
    StudyError
        The task failed for a reason that is not a flight's (nor a dying worker).
    """
    from distributed import KilledWorker

    if future.status == "finished":
        return future.result()
    sample, controller = key
    if future.status == "cancelled":  # the scheduler went away, or cancelled it
        raise StudyError(f"sample {sample} {controller}: the cluster cancelled the flight (its "
                         "scheduler stopped?); what is stored stays, the same command resumes "
                         "the study")
    error = future.exception()
    if isinstance(error, KilledWorker):
        if attempt < MAX_SUBMISSIONS:
            return None
        note = RuntimeError(f"the workers flying it died {attempt} times over "
                            f"({type(error).__name__}: {error})")
        return error_row(study, sample, controller, note), math.nan, "", math.nan
    raise StudyError(f"sample {sample} {controller}: the task failed on its worker "
                     f"({type(error).__name__}: {' '.join(str(error).split())[:200]}); is "
                     "this package, the same version, installed on every worker?")


def _close(client: Any, cluster: Any) -> None:
    """Cancel what is left and stop the local cluster (a remote one keeps running)."""
    import contextlib

    with contextlib.suppress(Exception):
        client.close(timeout=10)
    if cluster is not None:
        with contextlib.suppress(Exception):
            cluster.close(timeout=10)
