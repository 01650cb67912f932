"""Writing a run's publications to its flight log in a deterministic order.

Within a tick the order in which messages reach a subscriber depends on which process answered
first; the log should not.  Messages are held per tick and written, sorted by topic, once the
next tick's clock shows that the tick is complete (or at the end).  The in-process run writes
through the same class, so both runs give the same sequence of records.
"""

from __future__ import annotations

from collections import defaultdict

from sil.logs.recording import FlightRecorder

__all__ = ["TickOrderedLog"]

_TOPIC_ORDER = {"clock": 0, "event": 2}


def _sort_key(topic: str) -> tuple[int, str]:
    return (_TOPIC_ORDER.get(topic, 1), topic)


class TickOrderedLog:
    """Buffer publications per tick and write them to a :class:`FlightRecorder` in order.

    Parameters
    ----------
    recorder : FlightRecorder
    period_s : float
        The TS period: tick ``k`` is logged at simulation time ``k * period_s``.
    """

    def __init__(self, recorder: FlightRecorder, period_s: float) -> None:
        self.recorder = recorder
        self.period_s = period_s
        self._pending: dict[int, list[tuple[str, bytes]]] = defaultdict(list)
        self._flushed_below = 0

    def add(self, tick: int, topic: str, payload: bytes) -> None:
        """Queue a message of ``tick`` (a late one of an already written tick goes out now)."""
        if self.recorder.closed:
            return  # ended early (the disk full): nothing more is written
        if tick < self._flushed_below:
            self.recorder.write(topic, self._time_ns(tick), payload)
            return
        self._pending[tick].append((topic, payload))

    def flush_before(self, tick: int) -> None:
        """Write every queued tick older than ``tick``."""
        for k in sorted(t for t in self._pending if t < tick):
            time_ns = self._time_ns(k)
            for topic, payload in sorted(self._pending.pop(k), key=lambda m: _sort_key(m[0])):
                self.recorder.write(topic, time_ns, payload)
        self._flushed_below = max(self._flushed_below, tick)

    def close(self) -> None:
        """Write everything and finish the file (nothing, if it was ended early)."""
        if self.recorder.closed:
            self._pending.clear()
            return
        if self._pending:
            self.flush_before(max(self._pending) + 1)
        self.recorder.close()

    def _time_ns(self, tick: int) -> int:
        return round(tick * self.period_s * 1e9)
