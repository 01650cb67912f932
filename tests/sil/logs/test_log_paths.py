"""Where a flight log is written (issue 22, finding 5): never through a symbolic link, never into
what is not a regular file, and a log that cannot start deletes only what this run created.

Real files throughout: symbolic links, a FIFO (``os.mkfifo``) and, where this process may make
one, a character device node (the ``/dev/null`` device, made in the test's own directory).
"""

from __future__ import annotations

import contextlib
import io
import os
import stat
import threading
from pathlib import Path

import pytest

from sil.logs import recording
from sil.logs.reader import read_log
from sil.logs.recording import FlightRecorder, RecordingError
from sil.wire.messages import Clock


def start(path: Path) -> FlightRecorder:
    return FlightRecorder(path, metadata={"run": {"command_line": "test"}}, n_uavs=1)


def write_log(path: Path, ticks: int) -> None:
    with start(path) as rec:
        for k in range(ticks):
            rec.write("clock", k * 50_000_000, Clock(tick=k, time_s=k * 0.05).SerializeToString())


def sil_run(*args: str) -> tuple[int, str]:
    """``sil run ARGS`` in this process: its exit status and stderr."""
    from sil.cli.commands import run_command

    err = io.StringIO()
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(err):
        status = run_command(["run", "--inprocess", "--case", "2", "--duration", "0.1",
                              *args])
    return status, err.getvalue()


def test_a_symlink_at_the_log_path_is_refused_never_followed(tmp_path: Path) -> None:
    """A dangling link would have created a file outside ``logs/``; a link to a file would have
    had its target overwritten (with ``--force``)."""
    outside = tmp_path / "outside"
    outside.mkdir()
    logs = tmp_path / "logs"
    logs.mkdir()
    dangling = logs / "dangling.mcap"
    dangling.symlink_to(outside / "created.mcap")
    precious = outside / "precious.txt"
    precious.write_bytes(b"not a log: keep me")
    to_file = logs / "to-file.mcap"
    to_file.symlink_to(precious)
    for link in (dangling, to_file):
        with pytest.raises(RecordingError, match="symbolic link") as info:
            start(link)
        assert str(link) in str(info.value) and "\n" not in str(info.value)
        assert link.is_symlink()
    assert sorted(p.name for p in outside.iterdir()) == ["precious.txt"]
    assert precious.read_bytes() == b"not a log: keep me"
    # The command line: one line, exit 2, nothing written through the link.
    for link, force in ((dangling, ()), (to_file, ("--force",))):
        status, err = sil_run("--log", str(link), *force)
        lines = [line for line in err.splitlines() if line.strip()]
        assert status == 2 and len(lines) == 1 and "symbolic link" in lines[0], err
    assert sorted(p.name for p in outside.iterdir()) == ["precious.txt"]
    assert precious.read_bytes() == b"not a log: keep me"


def _start_in_thread(path: Path, timeout_s: float = 5.0) -> BaseException | None:
    """What starting a log at ``path`` raised (None: it started), failing the test when it
    blocks (a FIFO without a reader); the FIFO is then opened so that the thread ends."""
    outcome: list[BaseException | None] = []

    def target() -> None:
        try:
            start(path).close()
            outcome.append(None)
        except BaseException as exc:
            outcome.append(exc)

    thread = threading.Thread(target=target, daemon=True)
    thread.start()
    thread.join(timeout_s)
    if thread.is_alive():
        if stat.S_ISFIFO(os.lstat(path).st_mode):
            reader = os.open(path, os.O_RDONLY | os.O_NONBLOCK)  # lets the writer go on
            thread.join(timeout_s)
            os.close(reader)
        pytest.fail(f"starting a log at the FIFO {path} blocked for {timeout_s} s")
    return outcome[0]


def test_a_failed_start_deletes_only_what_this_run_created(tmp_path: Path,
                                                           monkeypatch: pytest.MonkeyPatch) -> None:
    """A FIFO or a device node at the log path (``--force``) is refused, not written, and left
    where it was (the start used to fail on it and ``unlink()`` it: as root, ``/dev/full``
    went); an old log that ``--force`` replaces stays whole when the new one cannot start; a
    new log that cannot start is removed."""
    specials = []
    node = tmp_path / "null.mcap"
    with contextlib.suppress(OSError):  # not permitted here: the FIFO stands for it
        os.mknod(node, stat.S_IFCHR | 0o666, os.makedev(1, 3))  # the null device
        specials.append(node)
    fifo = tmp_path / "fifo.mcap"
    os.mkfifo(fifo)
    specials.append(fifo)
    for special in specials:
        mode = os.lstat(special).st_mode
        error = _start_in_thread(special)
        assert os.path.lexists(special), f"{special} was deleted ({error})"
        assert stat.S_IFMT(os.lstat(special).st_mode) == stat.S_IFMT(mode)
        assert isinstance(error, RecordingError), error
        assert "not a regular file" in str(error) and "\n" not in str(error)

    old = tmp_path / "old.mcap"
    write_log(old, 20)
    before = old.read_bytes()
    monkeypatch.setattr(recording.DiskReserve, "hold", lambda self, end, size: False)
    with pytest.raises(RecordingError, match="No space left"):
        start(old)  # the disk full at the start: the new log cannot start
    assert old.read_bytes() == before
    assert len(list(read_log(old).messages(["/clock"]))) == 20
    new = tmp_path / "new.mcap"
    with pytest.raises(RecordingError, match="No space left"):
        start(new)
    assert not os.path.lexists(new)
    left = sorted(p.name for p in tmp_path.iterdir())
    assert left == sorted(["old.mcap", *(p.name for p in specials)]), left


def test_force_replaces_a_regular_file(tmp_path: Path) -> None:
    """What ``--force`` is for still works: an existing log is replaced by the new one."""
    path = tmp_path / "run.mcap"
    write_log(path, 30)
    write_log(path, 5)
    assert len(list(read_log(path).messages(["/clock"]))) == 5
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run.mcap"]


def test_a_figure_is_written_only_to_a_regular_file_in_a_format_matplotlib_writes(
        tmp_path: Path) -> None:
    """``sil analyze --plot scenario.toml`` raised matplotlib's ValueError (a traceback) after
    drawing; a figure path is checked like a log's: a format matplotlib writes, never through a
    symbolic link, never into a FIFO (it would block)."""
    from controller.analysis import analyze
    from controller.tunings import get_tuning
    from sil.cli.commands import run_command
    from sil.logs.plots import plot_poles

    err = io.StringIO()
    with contextlib.redirect_stdout(io.StringIO()), contextlib.redirect_stderr(err):
        status = run_command(["analyze", "--plot", str(tmp_path / "scenario.toml")])
    lines = [line for line in err.getvalue().splitlines() if line.strip()]
    assert status == 2 and len(lines) == 1, err.getvalue()
    assert "a figure is written as one of" in lines[0] and "not .toml" in lines[0], lines

    report = analyze(get_tuning("default"))
    precious = tmp_path / "precious.png"
    precious.write_bytes(b"keep me")
    link = tmp_path / "link.png"
    link.symlink_to(precious)
    with pytest.raises(OSError, match="symbolic link"):
        plot_poles(report, link)
    assert precious.read_bytes() == b"keep me" and link.is_symlink()
    fifo = tmp_path / "fifo.png"
    os.mkfifo(fifo)
    outcome: list[BaseException | None] = []

    def target() -> None:
        try:
            plot_poles(report, fifo)
            outcome.append(None)
        except BaseException as exc:  # handed to the test
            outcome.append(exc)

    thread = threading.Thread(target=target, daemon=True)
    thread.start()
    thread.join(10.0)
    if thread.is_alive():
        reader = os.open(fifo, os.O_RDONLY | os.O_NONBLOCK)  # lets the writer go on
        thread.join(10.0)
        os.close(reader)
        pytest.fail("writing a figure to a FIFO blocked")
    assert isinstance(outcome[0], OSError) and "not a regular file" in str(outcome[0])
    written = plot_poles(report, tmp_path / "poles.png")
    assert written.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "fifo.png", "link.png", "poles.png", "precious.png"]
