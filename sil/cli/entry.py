"""The ``sil`` command's entry point: the signals first, then everything else.

A Ctrl-C or a SIGTERM can come at any moment of a command's life, and each moment has one
documented outcome (README, "Exit status"):

- before this module runs (the interpreter starting, the first ~0.1 s): the signal's default
  action; nothing has been written yet;
- while the command's modules load or it starts up: one line, ``sil run: interrupted``, exit 130,
  no traceback;
- while it runs: the command's own handlers (a run finalises its log), else the same line;
- once its result is known (the summary printed): the process exits at once with that result
  (its exit functions run, the interpreter's teardown is skipped).
"""

from __future__ import annotations

import atexit
import contextlib
import os
import signal
import sys
from collections.abc import Sequence

__all__ = ["EXIT_INTERRUPTED", "main"]

#: Exit status of a command ended by Ctrl-C or SIGTERM (128 + SIGINT, as shells report it).
EXIT_INTERRUPTED = 130
_STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


def _interrupt(signum: int, frame: object) -> None:
    raise KeyboardInterrupt


def _flush() -> None:
    for stream in (sys.stdout, sys.stderr):
        with contextlib.suppress(OSError, ValueError, RuntimeError):  # closed, or reentrant
            stream.flush()


def _exit_now(status: int) -> None:
    """From now on a stop signal ends the process at once with ``status``."""

    def handler(signum: int, frame: object) -> None:
        _flush()
        os._exit(status)

    for sig in _STOP_SIGNALS:
        signal.signal(sig, handler)


def _name(argv: Sequence[str]) -> str:
    """``sil run``, ``sil fmu build`` ...: from the words before the first option."""
    words = []
    for word in argv[:2]:
        if word.startswith("-") or (words and words[0] != "fmu"):
            break
        words.append(word)
    return " ".join(["sil", *words])


def main(argv: Sequence[str] | None = None) -> int:
    """Entry point of ``sil``; returns the exit status.

    Called as the program (``argv`` is ``None``) it owns the process's stop signals, as above;
    called with ``argv`` (from Python) it leaves them alone.
    """
    if argv is not None:
        from sil.cli.commands import run_command

        return run_command(argv)
    argv = sys.argv[1:]
    for sig in _STOP_SIGNALS:
        signal.signal(sig, _interrupt)
    status: int | None = None
    try:
        from sil.cli.commands import run_command

        status = run_command(argv)
        _exit_now(status)
    except KeyboardInterrupt:
        if status is None:
            print(f"{_name(argv)}: interrupted", file=sys.stderr)
        # A thread may still be inside Zenoh (a session being opened): the interpreter's normal
        # teardown would abort on it.  Every ``finally`` has run; nothing is left to save.
        _flush()
        os._exit(EXIT_INTERRUPTED if status is None else status)
    # The result is known: end here rather than in the interpreter's teardown (0.17 s of freeing
    # modules, late in which Python restores the default signal actions, so that a SIGTERM
    # there killed the process with -15 instead of its result).  The exit functions still run
    # (they remove the FMU's extraction directory).
    atexit._run_exitfuncs()
    _flush()
    os._exit(status)
