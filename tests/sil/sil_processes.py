"""Starting ``sil`` processes from tests, and making sure none outlives its test."""

from __future__ import annotations

import atexit
import contextlib
import os
import secrets
import shutil
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SIL = (sys.executable, "-m", "sil.cli")
#: Where the tests' ``sil`` processes run: whatever they write by default (``logs/``) lands here,
#: never in the checkout.
WORK_DIR = Path(tempfile.mkdtemp(prefix="sil-tests-"))
atexit.register(shutil.rmtree, WORK_DIR, ignore_errors=True)


def unique_run_id(tag: str) -> str:
    """A run id no other process on this machine uses (it is also how we find leftovers)."""
    return f"t-{tag}-{os.getpid()}-{secrets.token_hex(4)}"


def pids_with(text: str) -> list[int]:
    """PIDs of the processes (other than this one) whose command line contains ``text``.

    The command line's arguments are joined by single spaces (and end with one), so that
    ``text`` may span several arguments: ``"pilot --uav 2 "``.
    """
    found = []
    needle = text.encode()
    for entry in os.listdir("/proc"):
        if not entry.isdigit() or int(entry) == os.getpid():
            continue
        try:
            with open(f"/proc/{entry}/cmdline", "rb") as handle:
                cmdline = handle.read().replace(b"\0", b" ")
        except OSError:
            continue
        if needle in cmdline:
            found.append(int(entry))
    return found


def wait_until(predicate: Callable[[], bool], timeout_s: float, step_s: float = 0.05) -> bool:
    """Poll ``predicate`` until it holds (True) or ``timeout_s`` passes (False)."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(step_s)
    return bool(predicate())


@dataclass
class Proc:
    """One started process, its output files."""

    name: str
    popen: subprocess.Popen[bytes]
    stdout_path: Path
    stderr_path: Path

    @property
    def pid(self) -> int:
        return self.popen.pid

    def stdout(self) -> str:
        return self.stdout_path.read_text(errors="replace")

    def stderr(self) -> str:
        return self.stderr_path.read_text(errors="replace")

    def stderr_lines(self) -> list[str]:
        """The non-empty lines of stderr."""
        return [line for line in self.stderr().splitlines() if line.strip()]

    def wait(self, timeout_s: float) -> int:
        """Exit status (fails the test if it is still running after ``timeout_s``)."""
        try:
            return self.popen.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            pytest.fail(f"{self.name} still running after {timeout_s:g} s; stderr:\n"
                        f"{self.stderr()[-2000:]}")

    def signal(self, signum: int) -> None:
        with contextlib.suppress(ProcessLookupError):
            os.kill(self.pid, signum)


@dataclass
class Processes:
    """Start ``sil`` sub-commands; teardown kills whatever is left."""

    directory: Path
    procs: list[Proc] = field(default_factory=list)
    run_ids: list[str] = field(default_factory=list)

    def start(self, name: str, *args: str, cwd: Path | None = None) -> Proc:
        """Start ``python -m sil.cli ARGS`` in the working directory (or ``cwd``)."""
        return self.start_python(name, *SIL[1:], *args, cwd=cwd)

    def start_python(self, name: str, *args: str, cwd: Path | None = None) -> Proc:
        """Start ``python ARGS`` (a script of the tests, ``-m`` a module) in the working
        directory (or ``cwd``)."""
        slug = f"{len(self.procs):02d}-{name.replace(' ', '-')}"
        out, err = self.directory / f"{slug}.out", self.directory / f"{slug}.err"
        env = {**os.environ, "PYTHONUNBUFFERED": "1"}
        with open(out, "wb") as stdout, open(err, "wb") as stderr:
            popen = subprocess.Popen(
                [sys.executable, *args], cwd=cwd or WORK_DIR, stdin=subprocess.DEVNULL,
                stdout=stdout, stderr=stderr, env=env,
            )
        proc = Proc(name, popen, out, err)
        self.procs.append(proc)
        return proc

    def run(self, name: str, *args: str, timeout_s: float = 120.0) -> Proc:
        """Start and wait for the end."""
        proc = self.start(name, *args)
        proc.wait(timeout_s)
        return proc

    def cleanup(self) -> None:
        for proc in self.procs:
            if proc.popen.poll() is None:
                proc.signal(signal.SIGCONT)
                proc.signal(signal.SIGKILL)
            with contextlib.suppress(subprocess.TimeoutExpired):
                proc.popen.wait(timeout=10)
        for run_id in self.run_ids:
            for pid in pids_with(run_id):
                with contextlib.suppress(ProcessLookupError):
                    os.kill(pid, signal.SIGCONT)
                    os.kill(pid, signal.SIGKILL)


def outcome_on_a_fifo(read: Callable[[Path], object], fifo: Path, what: str,
                      timeout_s: float = 5.0) -> BaseException | None:
    """What ``read(fifo)`` raised (None if nothing), failing the test if it blocked on the
    FIFO for ``timeout_s`` (then a writer is opened to end the blocked read)."""
    import threading

    outcome: list[BaseException | None] = []

    def target() -> None:
        try:
            read(fifo)
            outcome.append(None)
        except BaseException as exc:  # the caller checks which
            outcome.append(exc)

    thread = threading.Thread(target=target, daemon=True)
    thread.start()
    thread.join(timeout_s)
    if thread.is_alive():
        os.close(os.open(fifo, os.O_WRONLY | os.O_NONBLOCK))  # end the blocked read
        thread.join(timeout_s)
        pytest.fail(f"{what} blocked on a FIFO for {timeout_s:g} s")
    return outcome[0]
