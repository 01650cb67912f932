"""The receiver's rules (:mod:`sil.wire.admission`) on real bundles and tags, without a network:
who may say what, how fresh, what is missing."""

from __future__ import annotations

import pytest

from sil.wire.admission import (
    REPLAYED,
    UNAUTHENTICATED,
    UNAUTHORIZED,
    Admitted,
    Receiver,
    TickCoverage,
    incompleteness,
    may_publish,
    sender_of,
)
from sil.wire.authentication import new_key, tag
from sil.wire.protocol import NESTED_BUNDLE, bundle_payload

RUN = "run-1"
WORLD_KEY, UAV_KEYS = new_key(), {1: new_key(), 2: new_key()}


@pytest.mark.parametrize(("sender", "topic", "allowed"), [
    (0, "clock", True), (0, "states", True), (0, "event", True), (0, NESTED_BUNDLE, True),
    (0, "uav/2/state", True), (0, "uav/2/inputs", True), (0, "uav/2/motors", True),
    (0, "uav/3/state", False), (0, "uav/2/attitude_target", False),
    (1, "uav/1/attitude_target", True), (1, "uav/1/diag", True), (1, "uav/1/timing", True),
    (1, "uav/1/heartbeat", True), (1, "uav/2/attitude_target", False),
    (1, "uav/2/state", False), (1, "uav/1/state", False), (1, "event", False),
    (1, "clock", False), (1, "states", False), (1, "uav/01/diag", False),
    (1, "uav/9/state", False), (1, NESTED_BUNDLE, False),
])
def test_who_may_publish_what(sender: int, topic: str, allowed: bool) -> None:
    assert may_publish(sender, topic, 2) is allowed


@pytest.mark.parametrize(("key", "sender"), [
    ("world", 0), ("uav/1/tick", 1), ("uav/2/tick", 2), ("uav/01/tick", None),
    ("uav/3/tick", None), ("uav/0/tick", None), ("uav/1/state", None), ("clock", None),
])
def test_only_canonical_keys_are_senders(key: str, sender: int | None) -> None:
    assert sender_of(key, 2) == sender


def controller_bundle(uav: int, tick: int, sequence: int, parts: list[tuple[str, int, bytes]],
                      key: bytes | None = None) -> tuple[str, int, int, bytes, bytes]:
    payload = bundle_payload(parts)
    tags = bytes(16) + tag(key or UAV_KEYS[uav], "report", RUN, uav, tick, sequence, payload)
    return f"uav/{uav}/tick", tick, sequence, tags, payload


def world_bundle(tick: int, sequence: int, parts: list[tuple[str, int, bytes]]
                 ) -> tuple[str, int, int, bytes, bytes]:
    payload = bundle_payload(parts)
    return "world", tick, sequence, tag(WORLD_KEY, "state", RUN, 0, tick, sequence,
                                        payload), payload


def receiver() -> Receiver:
    return Receiver(RUN, 2, WORLD_KEY, UAV_KEYS.get)


def test_authentic_fresh_and_authorized_bundles_are_admitted() -> None:
    r = receiver()
    found = r.admit(*controller_bundle(1, 5, 1, [("uav/1/diag", 5, b"d"),
                                                 ("uav/1/attitude_target", 5, b"t")]))
    assert isinstance(found, Admitted) and found.sender == 1 and found.tick == 5
    assert [topic for topic, _, _ in found.parts] == ["uav/1/diag", "uav/1/attitude_target"]
    world = r.admit(*world_bundle(6, 1, [("clock", 6, b"c"), ("event", 5, b"e")]))
    assert isinstance(world, Admitted) and world.sender == 0
    assert not r.dropped and not r.missing


def test_one_foreign_part_drops_the_bundle_whole() -> None:
    r = receiver()
    for sequence, parts in enumerate((
                  [("uav/1/attitude_target", 5, b"t"), ("uav/2/state", 5, b"s")],
                  [("uav/1/attitude_target", 5, b"t"), ("event", 5, b"end")],
                  [("uav/1/attitude_target", 6, b"t")],  # its own topic, another tick
                  [("uav/1/attitude_target", 5, b"t"), ("uav/9/state", 5, b"s")]), start=1):
        assert r.admit(*controller_bundle(1, 5, sequence, parts)) == UNAUTHORIZED
    assert r.admit(*world_bundle(5, 1, [("clock", 6, b"c")])) == UNAUTHORIZED  # a future tick
    assert r.dropped == {(1, UNAUTHORIZED): 4, (0, UNAUTHORIZED): 1}
    assert r.dropped_text() == "world unauthorized 1, UAV 1 unauthorized 4"


def test_a_bundle_seen_before_is_dropped_and_a_gap_is_counted() -> None:
    r = receiver()
    first = controller_bundle(1, 5, 1, [("uav/1/diag", 5, b"d")])
    assert isinstance(r.admit(*first), Admitted)
    assert r.admit(*first) == REPLAYED
    assert isinstance(r.admit(*controller_bundle(1, 6, 4, [("uav/1/diag", 6, b"d")])), Admitted)
    assert r.admit(*controller_bundle(1, 5, 3, [("uav/1/diag", 5, b"d")])) == REPLAYED  # older
    assert r.missing == {1: 2} and r.missing_text() == "UAV 1 2"
    assert r.dropped == {(1, REPLAYED): 2}


def test_forgeries_and_garbage_are_unauthenticated() -> None:
    r = receiver()
    key, tick, sequence, tags, payload = controller_bundle(2, 5, 1, [("uav/2/diag", 5, b"d")],
                                                           key=new_key())
    assert r.admit(key, tick, sequence, tags, payload) == UNAUTHENTICATED
    _, tick, sequence, tags, payload = controller_bundle(2, 5, 1, [("uav/2/diag", 5, b"d")])
    assert r.admit("uav/02/tick", tick, sequence, tags, payload) == UNAUTHENTICATED
    assert r.admit("uav/2/tick", tick, sequence + 1, tags, payload) == UNAUTHENTICATED
    assert r.admit("world", -1, 0, b"", b"garbage") == UNAUTHENTICATED
    assert r.dropped[(None, UNAUTHENTICATED)] == 1 and r.dropped[(2, UNAUTHENTICATED)] == 2
    assert isinstance(r.admit("uav/2/tick", tick, sequence, tags, payload), Admitted)


def test_what_is_missing_is_said_once_in_one_form() -> None:
    coverage = TickCoverage()
    for tick in (0, 1, 2, 5, 6, 9):
        coverage.saw(tick)
    assert coverage.missing() == [3, 4, 7, 8]
    assert incompleteness(coverage.missing()) == (
        "incomplete: 4 ticks missing (2 gaps, the first at tick 3)")
    assert incompleteness([], "world 3") == "incomplete: bundles that never arrived: world 3"
    assert incompleteness([]) == ""
