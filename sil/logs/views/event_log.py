"""The event log view: each run event as a Foxglove log line, with a severity.

=========  ============  ==========================================================
channel    schema        from
=========  ============  ==========================================================
``/log``   foxglove.Log  ``event``: ``<kind>: <text>``, named ``uav<i>`` or ``sil``
=========  ============  ==========================================================

The severity follows the event's kind: an error or a crash is ERROR; a late or overrun tick
(:mod:`sil.simulation.timeliness`), a fault, failsafe, refusal, warning or timeout is WARNING;
anything else is INFO.
"""

from __future__ import annotations

from typing import Any, ClassVar

from foxglove_schemas_protobuf.Log_pb2 import Log

from sil.logs.views.base import DerivedMessage, protobuf_schema, stamp
from sil.simulation.timeliness import LATE, OVERRUN

__all__ = ["EventLogView", "severity"]

_LOG = protobuf_schema(Log)
_ERRORS = ("error", "crash")
_WARNINGS = ("fault", "failsafe", "refus", "warn", "timeout")


def severity(kind: str) -> int:
    """The ``foxglove.Log`` level of a :class:`~sil.wire.messages.RunEvent` of ``kind``."""
    lowered = kind.lower()
    if any(word in lowered for word in _ERRORS):
        return Log.ERROR
    if kind in (LATE, OVERRUN) or any(word in lowered for word in _WARNINGS):
        return Log.WARNING
    return Log.INFO


class EventLogView:
    """``/log`` of every run event."""

    kinds: ClassVar[tuple[str, ...]] = ("event",)

    def __init__(self) -> None:
        self._log = Log()

    def derive(self, kind: str, uav: int, log_time_ns: int, event: Any) -> list[DerivedMessage]:
        """The log line of one :class:`~sil.wire.messages.RunEvent` (see :class:`.ViewBuilder`)."""
        log = self._log
        stamp(log.timestamp, log_time_ns)
        log.level = severity(event.kind)
        log.name = f"uav{event.uav}" if event.uav else "sil"
        log.message = f"{event.kind}: {event.text}" if event.text else event.kind
        return [("/log", _LOG, log.SerializeToString())]
