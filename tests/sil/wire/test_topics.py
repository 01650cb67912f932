"""One parser for ``uav/<i>/<leaf>`` topics (sil.wire.topics): canonical keys only."""

from __future__ import annotations

import pytest

from sil.wire.topics import parse_uav_topic, uav_topic


@pytest.mark.parametrize("uav", [1, 2, 9, 10, 255, 123456789])
def test_a_topic_made_is_read_back(uav: int) -> None:
    for leaf in ("state", "attitude_target", "diag", "timing", "heartbeat", "tick", "motors"):
        assert parse_uav_topic(uav_topic(uav, leaf)) == (uav, leaf)


@pytest.mark.parametrize("topic", [
    "uav/01/tick", "uav/0/state", "uav/+1/state", "uav/1/", "uav//state", "uav/1/state/x",
    "/uav/1/state", "uav/1/State", "uav/1234567890/state", "uav/1.0/state", "uav/١/state",
    "clock", "event", "states", "world", "uav1/pose",
])
def test_anything_else_is_not_a_uav_topic(topic: str) -> None:
    assert parse_uav_topic(topic) is None
