"""Counting late, held and skipped commands and the world's overruns (sil.simulation.timeliness).

The world's realtime loop drives a :class:`CommandMailbox` exactly like this: ``deliver`` each
command as it arrives during tick k, ``take`` before the step, ``account`` after it.  The
distributed end-to-end check (a controller really paused) is in ``test_distributed.py``.
"""

from __future__ import annotations

from types import SimpleNamespace

import pytest

from sil.simulation.timeliness import (
    LATE,
    ON_TIME,
    OVERRUN,
    OVERRUN_END,
    OVERRUN_TOTALS,
    TOTALS,
    CommandCounts,
    CommandMailbox,
    OverrunCounter,
    OverrunTotals,
    run_timeliness,
)
from sil.wire.messages import RunEvent
from sil.wire.protocol import event_payload

PERIOD_S = 0.05  # 20 ticks close a burst (QUIET_S = 1 s)


def never(uav: int) -> bool:
    return False


class Flight:
    """Two UAVs flown tick by tick through a mailbox, as the world's loop does."""

    def __init__(self) -> None:
        self.box = CommandMailbox(2, PERIOD_S)
        self.tick = 0
        self.flown: list[dict[int, bytes]] = []
        self.notes: list = []
        self.failsafe: set[int] = set()

    def step(self, *arrivals: tuple[int, int]) -> dict[int, bytes]:
        """Deliver ``(uav, tick)`` commands (payload ``b"uav:tick"``) during this tick, step."""
        for uav, tick in arrivals:
            self.box.deliver(uav, tick, f"{uav}:{tick}".encode(), self.tick)
        commands = self.box.take(self.tick)
        self.notes += self.box.account(self.tick, never, lambda uav: uav in self.failsafe)
        self.flown.append(commands)
        self.tick += 1
        return commands

    def on_time(self, ticks: int) -> None:
        for _ in range(ticks):
            self.step((1, self.tick), (2, self.tick))


def test_on_time_commands_count_nothing_and_log_nothing() -> None:
    flight = Flight()
    flight.on_time(50)
    assert flight.notes == []
    assert flight.box.totals(1) == flight.box.totals(2) == CommandCounts()
    assert flight.flown[7] == {1: b"1:7", 2: b"2:7"}


def test_a_pause_is_held_then_late_then_skipped_and_one_burst() -> None:
    flight = Flight()
    flight.on_time(10)
    for tick in range(10, 15):  # UAV 2 paused: ticks 10..14 held
        assert flight.step((1, tick)) == {1: f"1:{tick}".encode()}
    # It resumes with its backlog: 10 and 11 arrive during tick 15; 10 is superseded.
    assert flight.step((1, 15), (2, 10), (2, 11))[2] == b"2:11"
    # 12, 13 and 14 arrive during tick 16 with 16's own command: the fresh one wins.
    assert flight.step((1, 16), (2, 12), (2, 13), (2, 14), (2, 16))[2] == b"2:16"
    counts = flight.box.totals(2)
    assert counts == CommandCounts(late=1, held=5, skipped=4, failsafe=0, most_late_ticks=4,
                                   longest_hold_ticks=5)
    assert flight.box.totals(1) == CommandCounts()
    assert [(n.kind, n.uav, n.text) for n in flight.notes] == [
        (LATE, 2, "tick 10: no command: the previous target held")]
    flight.on_time(18)  # 19 on-time steps (16..34): still open
    assert len(flight.notes) == 1
    flight.on_time(1)  # the 20th closes it, naming the first on-time tick
    closing = flight.notes[-1]
    assert (closing.kind, closing.uav) == (ON_TIME, 2)
    assert closing.text == f"on time again from tick 16: {counts.text()}"


def test_flickering_lateness_stays_one_burst() -> None:
    flight = Flight()
    flight.on_time(1)
    for _ in range(30):  # UAV 1's command of every odd tick is a tick late: it misses the odd
        odd = flight.tick % 2 == 1  # ticks, and at the even ones the even command wins
        flight.step(*([] if odd else [(1, flight.tick - 1), (1, flight.tick)]),
                    (2, flight.tick))
    assert [(n.kind, n.uav) for n in flight.notes] == [(LATE, 1)]
    assert flight.notes[0].text == "tick 1: no command: the previous target held"
    assert flight.box.totals(1) == CommandCounts(held=15, skipped=15, longest_hold_ticks=1)


def test_older_command_after_a_newer_one_is_skipped_never_flown() -> None:
    flight = Flight()
    flight.on_time(3)
    flight.step((1, 3))  # UAV 2 misses tick 3
    # Out of order: 3 arrives, then the older 1 (already flown at tick 1 anyway), then 2.
    flown = flight.step((1, 4), (2, 3), (2, 1), (2, 2))
    assert flown[2] == b"2:3"
    flight.step((1, 5), (2, 2))  # older than what it flew: skipped, UAV 2 held
    assert flight.flown[-1] == {1: b"1:5"}
    counts = flight.box.totals(2)
    assert (counts.late, counts.held, counts.skipped) == (1, 2, 3)


def test_a_future_command_is_ignored_and_failsafe_steps_are_not_held() -> None:
    flight = Flight()
    flight.on_time(2)
    assert 2 not in flight.step((1, 2), (2, 9))
    flight.failsafe.add(2)
    flight.step((1, 3))
    flight.step((1, 4))
    counts = flight.box.totals(2)
    assert (counts.held, counts.failsafe, counts.skipped) == (1, 2, 0)


def test_a_lost_uav_is_not_counted_and_an_open_burst_is_closed_at_the_end() -> None:
    box = CommandMailbox(2, PERIOD_S)
    box.take(0)
    notes = box.account(0, lambda uav: uav == 1, never)
    assert [(n.kind, n.uav) for n in notes] == [(LATE, 2)]
    final = box.finish()
    assert [(n.kind, n.uav) for n in final] == [(ON_TIME, 2), (TOTALS, 1), (TOTALS, 2)]
    assert final[0].text.startswith("still not on time at the end of the run (since tick 0): ")
    assert CommandCounts.from_text(final[1].text) == CommandCounts()
    assert CommandCounts.from_text(final[2].text).held == 1


def test_overruns_one_event_per_burst_and_totals() -> None:
    counter = OverrunCounter(PERIOD_S)
    notes = []
    for tick in range(60):
        behind_s = 0.012 if 5 <= tick < 8 or tick == 10 else -0.01
        notes += counter.tick_sent(tick, behind_s)
    assert [n.kind for n in notes] == [OVERRUN, OVERRUN_END]
    assert notes[0].text.startswith("tick 5: its states went out 12.0 ms after its deadline")
    assert notes[1].text == "on time again from tick 11: overruns 4"
    assert counter.totals == OverrunTotals(overruns=4, ticks=60, worst_behind_ms=12.0)
    assert [n.kind for n in counter.finish()] == [OVERRUN_TOTALS]


@pytest.mark.parametrize("counts", [CommandCounts(), CommandCounts(3, 20, 36, 1, 21, 20)])
def test_totals_read_back_from_the_logged_events(counts: CommandCounts) -> None:
    logged = [RunEvent.FromString(event_payload(6.0, kind, text, uav)) for kind, uav, text in (
        ("failsafe", 2, "no command for 3.00 s: level, hover thrust"),
        (TOTALS, 1, CommandCounts().text()),
        (TOTALS, 2, counts.text()),
        (OVERRUN_TOTALS, 0, OverrunTotals(2, 120, 7.25).text()),
    )]
    timeliness = run_timeliness(logged)
    assert timeliness is not None
    assert timeliness.uavs == {1: CommandCounts(), 2: counts}
    assert timeliness.world == OverrunTotals(2, 120, 7.2)  # logged to 0.1 ms
    assert timeliness.as_dict()["uavs"]["2"]["held"] == counts.held


def test_a_lockstep_log_has_no_timeliness() -> None:
    assert run_timeliness([SimpleNamespace(kind="end", uav=0, text="completed")]) is None


def test_each_closing_event_counts_its_own_burst_only() -> None:
    flight = Flight()
    flight.on_time(2)
    for _ in range(3):  # burst 1: UAV 1 holds 3 ticks, then its backlog comes
        flight.step((2, flight.tick))
    flight.step((1, 2), (1, 3), (1, 4), (2, 5))  # 4 flown 1 tick late, 2 and 3 skipped
    flight.on_time(20)
    flight.step((2, flight.tick))  # burst 2: one tick held
    flight.on_time(20)
    closings = [n.text for n in flight.notes if n.kind == ON_TIME]
    assert closings == [
        "on time again from tick 6: " + CommandCounts(1, 3, 2, 0, 1, 3).text(),
        "on time again from tick 27: " + CommandCounts(0, 1, 0, 0, 0, 1).text(),
    ]
    assert flight.box.totals(1) == CommandCounts(1, 4, 2, 0, 1, 3)
