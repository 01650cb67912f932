"""``sil run``: the world, one controller process per UAV and the recorder, started together.

Every child runs ``python -P -u -m sil.cli <world|controller|record>`` (:func:`python_module`:
the working directory stays off its path) in a session of its own and is told to terminate if
this process dies (``PR_SET_PDEATHSIG``).  Ctrl-C or SIGTERM here stops the world first (which
ends the run and lets the recorder finalise the log), then whatever is left.
"""

from __future__ import annotations

import contextlib
import ctypes
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

__all__ = ["ChildProcess", "LaunchError", "Launcher", "python_module"]

_PR_SET_PDEATHSIG = 1


class LaunchError(RuntimeError):
    """A process of the run could not start (its own one-line message is included)."""


def python_module(module: str, *args: str) -> list[str]:
    """The command line that runs ``python -m MODULE ARGS`` as a child of ours.

    Every Python process we start is started through this one function, isolated from the
    directory it is started in: ``-P`` keeps the working directory off the child's
    ``sys.path`` (plain ``-m`` puts it first, so a ``secrets.py`` or ``numpy.py`` lying where
    ``sil run`` is typed would run inside the world, the recorder and every controller; issue
    22, 6).  ``-u``: its output is unbuffered (lines reach the supervisor as they are written).

    ``-I`` is not used: it also drops ``PYTHONPATH`` and the user's site-packages, where the
    package may be installed or deliberately taken from (a benchmark of another checkout, a
    ``pip install --user``); those are the user's choice, the working directory is an accident.

    Parameters
    ----------
    module : str
        The module to run, e.g. ``sil.cli``.
    *args : str
        Its arguments.

    Returns
    -------
    list of str
        The command line, for :class:`subprocess.Popen`.
    """
    return [sys.executable, "-P", "-u", "-m", module, *args]


def _die_with_parent() -> None:  # pragma: no cover - runs in the child
    with contextlib.suppress(OSError):
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGTERM)


@dataclass
class ChildProcess:
    """One started process and what it printed on stderr."""

    name: str
    process: subprocess.Popen[str]
    stderr_lines: list[str]
    relaying: bool = True
    relay_thread: threading.Thread | None = None

    @property
    def alive(self) -> bool:
        """Whether it is still running."""
        return self.process.poll() is None

    def last_error(self) -> str:
        """Its last non-empty stderr line."""
        lines = [line for line in self.stderr_lines if line.strip()]
        return lines[-1] if lines else f"exited with status {self.process.returncode}"


class Launcher:
    """Start, watch and stop the processes of one run.

    Parameters
    ----------
    say : callable
        Where the children's stderr lines are relayed (default: this process's stderr).
    stop : threading.Event, optional
        Set by a signal handler to stop the run: :meth:`wait_for_line` and
        :meth:`wait_or_stop` then raise ``KeyboardInterrupt`` (a handler that raises itself
        may raise inside a fork's callbacks, where Python drops the exception).
    """

    def __init__(self, say: Callable[[str], None] | None = None,
                 stop: threading.Event | None = None) -> None:
        self.children: list[ChildProcess] = []
        self._say = say or (lambda text: print(text, file=sys.stderr, flush=True))
        self._stop = stop or threading.Event()

    def _check_stop(self) -> None:
        if self._stop.is_set():
            raise KeyboardInterrupt

    def start(
        self, name: str, args: Sequence[str], capture_stdout: bool = False, relay: bool = True
    ) -> ChildProcess:
        """Start ``python -m sil.cli ARGS`` as child ``name`` (isolated: :func:`python_module`).

        With ``relay=False`` its stderr is held back until :meth:`relay` (so that a child that
        fails to start is reported once, by the caller).
        """
        env = dict(os.environ)
        # The matrices are tiny: BLAS worker threads only spin and steal the 2 cores the run's
        # processes share (measured: 13.6x -> 15.5x real time for Case 2 with 3 UAVs).
        env.setdefault("OPENBLAS_NUM_THREADS", "1")
        env.setdefault("OMP_NUM_THREADS", "1")
        process = subprocess.Popen(
            python_module("sil.cli", *args),
            stdin=subprocess.DEVNULL,
            stdout=subprocess.PIPE if capture_stdout else subprocess.DEVNULL,
            stderr=subprocess.PIPE,
            text=True,
            start_new_session=True,
            preexec_fn=_die_with_parent,
            env=env,
        )
        child = ChildProcess(name, process, [], relaying=relay)
        child.relay_thread = threading.Thread(target=self._relay, args=(child,), daemon=True)
        child.relay_thread.start()
        self.children.append(child)
        return child

    def _relay(self, child: ChildProcess) -> None:
        assert child.process.stderr is not None
        for line in child.process.stderr:
            line = line.rstrip("\n")
            child.stderr_lines.append(line)
            if line.strip() and child.relaying:
                self._say(line)

    def relay(self, child: ChildProcess) -> None:
        """Start relaying ``child``'s stderr, with what it printed so far."""
        if not child.relaying:
            for line in list(child.stderr_lines):
                if line.strip():
                    self._say(line)
            child.relaying = True

    def wait_for_line(self, child: ChildProcess, prefix: str, timeout_s: float) -> str:
        """The first stdout line of ``child`` starting with ``prefix``."""
        assert child.process.stdout is not None
        box: list[str] = []

        def read() -> None:
            assert child.process.stdout is not None
            for line in child.process.stdout:
                if line.startswith(prefix):
                    box.append(line.strip())
                    return

        reader = threading.Thread(target=read, daemon=True)
        reader.start()
        deadline = time.monotonic() + timeout_s
        while reader.is_alive() and time.monotonic() < deadline:
            self._check_stop()
            reader.join(min(0.05, max(0.0, deadline - time.monotonic())))
        self._check_stop()
        if box:
            return box[0]
        if not reader.is_alive():  # its stdout closed: it is exiting
            with contextlib.suppress(subprocess.TimeoutExpired):
                child.process.wait(timeout=10.0)
        if not child.alive:
            if child.relay_thread is not None:
                child.relay_thread.join(timeout=5.0)
            raise LaunchError(child.last_error())
        raise LaunchError(f"{child.name} did not start within {timeout_s:g} s")

    def wait(self, child: ChildProcess, timeout_s: float | None = None) -> int | None:
        """Exit status of ``child`` (``None`` if it is still running after ``timeout_s``)."""
        try:
            return child.process.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            return None

    def wait_or_stop(self, child: ChildProcess, also: ChildProcess | None = None) -> int | None:
        """Exit status of ``child``, waited for until it ends or the stop event is set
        (``KeyboardInterrupt``); ``None`` if ``also`` ended first."""
        while True:
            self._check_stop()
            status = self.wait(child, 0.05)
            if status is not None:
                return status
            if also is not None and not also.alive:
                return None

    def signal_all(self, signum: int, names: Sequence[str] | None = None) -> None:
        """Send ``signum`` to the live children (or to those named)."""
        for child in self.children:
            if child.alive and (names is None or child.name in names):
                with contextlib.suppress(ProcessLookupError):
                    child.process.send_signal(signum)

    def stop_all(self, grace_s: float = 10.0) -> None:
        """SIGTERM every live child, then SIGKILL what is left after ``grace_s``."""
        self.signal_all(signal.SIGTERM)
        deadline = time.monotonic() + grace_s
        for child in self.children:
            remaining = max(0.0, deadline - time.monotonic())
            if self.wait(child, remaining) is None:
                child.process.kill()
                child.process.wait()
