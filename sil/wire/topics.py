"""Topic names of a run, relative to ``sil/<run>/``: one place that makes and reads them.

``uav/<i>/<leaf>`` carries UAV ``i``'s messages (``state``, ``attitude_target``, ``diag``,
``timing``, ``heartbeat``, ``inputs``, ``motors``, ``tick``); ``clock``, ``event``, ``states``
and ``world`` are the world's.  Only the canonical form is a UAV topic: ``i`` a decimal without
leading zeros, from 1.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

__all__ = ["Publication", "parse_uav_topic", "uav_topic"]

_UAV_TOPIC = re.compile(r"uav/([1-9][0-9]{0,8})/([a-z_]+)")


@dataclass(frozen=True)
class Publication:
    """One message to publish: ``topic`` relative to ``sil/<run>/``."""

    topic: str
    payload: bytes


def uav_topic(uav: int, leaf: str) -> str:
    """``uav/<uav>/<leaf>``."""
    return f"uav/{uav}/{leaf}"


def parse_uav_topic(topic: str) -> tuple[int, str] | None:
    """``(uav, leaf)`` of a canonical ``uav/<i>/<leaf>`` topic (after any ``sil/<run>/`` or ``/``
    prefix is removed by the caller); ``None`` for any other topic."""
    match = _UAV_TOPIC.fullmatch(topic)
    return None if match is None else (int(match[1]), match[2])
