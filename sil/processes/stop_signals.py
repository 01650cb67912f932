"""SIGINT and SIGTERM for a run's processes (world, controller, recorder).

Before a process holds anything worth saving (it is still connecting, or finding its run), a
stop signal ends it at once; afterwards it asks the process to stop at its next safe point (the
recorder finalises its log, the world publishes the run's end).  Either way the command line
reports it in one line (:mod:`sil.cli.entry`).
"""

from __future__ import annotations

import signal
from typing import Protocol

__all__ = ["Stoppable", "install_stop_handlers"]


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

    signal.signal(signal.SIGINT, handler)
    signal.signal(signal.SIGTERM, handler)
