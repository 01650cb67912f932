"""Dropping retransmissions: a message that carries a ``tick`` is recorded once per topic.

Zenoh may deliver a publication twice (a retransmission, a republished bundle); the flight log
holds each ``(topic, tick)`` once.  The last :data:`WINDOW` ticks of each topic are remembered.
"""

from __future__ import annotations

from collections import deque

__all__ = ["WINDOW", "RepeatedTicks"]

#: Ticks remembered per topic.
WINDOW = 4096


class _TickFilter:
    """Remembers the last ``window`` ticks seen on one topic."""

    __slots__ = ("order", "seen", "window")

    def __init__(self, window: int) -> None:
        self.seen: set[int] = set()
        self.order: deque[int] = deque()
        self.window = window

    def is_new(self, tick: int) -> bool:
        if tick in self.seen:
            return False
        self.seen.add(tick)
        self.order.append(tick)
        if len(self.order) > self.window:
            self.seen.discard(self.order.popleft())
        return True


class RepeatedTicks:
    """The ticks seen per topic, and the repeats dropped.

    Parameters
    ----------
    window : int
        Ticks remembered per topic (a repeat older than that is not recognised).
    """

    def __init__(self, window: int = WINDOW) -> None:
        self.window = window
        self._filters: dict[str, _TickFilter] = {}
        self._dropped: dict[str, int] = {}

    def is_repeat(self, topic: str, tick: int) -> bool:
        """Whether ``(topic, tick)`` was seen before (then it is counted as dropped)."""
        filt = self._filters.get(topic)
        if filt is None:
            filt = self._filters[topic] = _TickFilter(self.window)
        if filt.is_new(tick):
            return False
        self._dropped[topic] = self._dropped.get(topic, 0) + 1
        return True

    def dropped(self) -> dict[str, int]:
        """Repeats dropped per topic (topics without one are absent)."""
        return dict(self._dropped)
