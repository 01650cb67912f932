"""SIGINT and SIGTERM for a run's processes (world, controller, recorder) and commands.

Before a process holds anything worth saving (it is still connecting, or finding its run), a
stop signal ends it at once; afterwards it asks the process to stop at its next safe point (the
recorder finalises its log, the world publishes the run's end).  Either way the command line
reports it in one line (:mod:`sil.cli.entry`).

A command that stops between two steps of its own (a flight between two ticks, a replay between
two bundles) holds a :class:`StopRequest` instead: the signals set it, the command looks at it at
its safe points; :func:`catching_stop_signals` (or :func:`restore_handlers`) gives the previous
handlers back afterwards.
"""

from __future__ import annotations

import contextlib
import signal
import threading
from collections.abc import Callable, Iterator
from typing import Any, Protocol

__all__ = [
    "STOP_SIGNALS",
    "StopRequest",
    "Stoppable",
    "catching_stop_signals",
    "install_stop_handlers",
    "request_stop_on",
    "restore_handlers",
]

#: The signals that ask a process to stop: Ctrl-C and ``kill``.
STOP_SIGNALS: tuple[signal.Signals, ...] = (signal.SIGINT, signal.SIGTERM)

#: What ``signal.signal`` returns: a handler, ``SIG_DFL``, ``SIG_IGN`` or ``None``.
_Handler = Callable[[int, Any], Any] | int | None


class Stoppable(Protocol):
    """A process that can be asked to stop."""

    #: Whether it now holds something a stop must save (a log being written, a run served).
    started: bool

    def request_stop(self) -> None:
        """Stop at the next safe point."""


def install_stop_handlers(node: Stoppable) -> None:
    """SIGINT and SIGTERM: ``KeyboardInterrupt`` before ``node.started``, then a stop request."""

    def handler(signum: int, frame: object) -> None:
        if not node.started:
            raise KeyboardInterrupt
        node.request_stop()

    for sig in STOP_SIGNALS:
        signal.signal(sig, handler)


class StopRequest(threading.Event):
    """An event set by the first stop signal; :attr:`count` says how many came.

    Nothing is raised in the handler: an exception in the middle of a log write would leave the
    MCAP writer half-way through a record (the file unreadable), and one raised while a child
    is forked is dropped by Python.  The command sees the event at its next safe point.
    """

    def __init__(self) -> None:
        super().__init__()
        #: Stop signals received so far (a second Ctrl-C may mean "stop waiting, too").
        self.count = 0

    def on_signal(self, signum: int, frame: object) -> None:
        """The signal handler: count the signal, set the event."""
        self.count += 1
        self.set()


def request_stop_on(request: StopRequest,
                    signals: tuple[signal.Signals, ...] = STOP_SIGNALS) -> dict[int, _Handler]:
    """From now on each of ``signals`` sets ``request`` (for the rest of the process's life,
    unless the returned handlers are put back).

    Returns
    -------
    dict
        Signal -> the handler it had before.
    """
    return {sig: signal.signal(sig, request.on_signal) for sig in signals}


def restore_handlers(previous: dict[int, _Handler]) -> None:
    """Give each signal back the handler it had (what :func:`request_stop_on` returned)."""
    for sig, handler in previous.items():
        signal.signal(sig, handler)


@contextlib.contextmanager
def catching_stop_signals(
    request: StopRequest | None = None,
    signals: tuple[signal.Signals, ...] = STOP_SIGNALS,
) -> Iterator[StopRequest]:
    """While held, each of ``signals`` sets ``request`` (a new one by default) instead of
    stopping the process; on leaving, the previous handlers are restored.

    Yields
    ------
    StopRequest
        The request the signals set.
    """
    request = StopRequest() if request is None else request
    previous = request_stop_on(request, signals)
    try:
        yield request
    finally:
        restore_handlers(previous)
