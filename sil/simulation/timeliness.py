"""How timely each vehicle's commands were in a realtime run, and whether the world kept time.

In a realtime run (``--realtime F``) the world steps tick ``k`` at its *deadline*, the wall-clock
moment ``start + (k + 1) T / F`` (``T`` the control period), whether or not every command for
``k`` is in.  What each vehicle flew at each step is then one of:

on time
    the command its controller computed from the states of tick ``k``.
late
    a command for an earlier tick ``j < k``: it arrived after the world had to step ``j``, and is
    applied ``k - j`` steps after the states it was computed from.  A vehicle flies the newest
    such command.
held
    nothing: no command for ``k`` and none late, so the vehicle flew its previous target again
    (zero-order hold).  A vehicle in failsafe (no command for ``command_timeout_s``) flies the
    failsafe target, not its previous one: such steps are counted as ``failsafe``, not held.

A command is *skipped* when it is never flown: a newer one for the same UAV came before the next
step (a newer late one, or the one for tick ``k``), it was not newer than the command the vehicle
had already flown (it came out of order, or again), or it was older than the world's command
timeout (its states are too old to fly it).  A command is flown at most once.  A bundle the
receiver has seen before never reaches the mailbox (:mod:`sil.wire.admission`), so a replay
is not counted here.  So every command that arrives after its tick's
deadline is counted once, as late (flown) or as skipped (superseded); late counts steps, and the
steps of a vehicle that is not on time are late, held or failsafe.

An *overrun* is a tick whose states the world sent after that tick's deadline: it had fallen
behind the wall clock by a whole period (its own step, or the machine, was too slow), so no
command of that tick could be on time.  Overruns are counted per run.

Each is counted per UAV in O(1) per command and per step.  Events come one per burst, not one
per tick: an onset event at the first step that is not on time, a closing event with the burst's
counts once the UAV has been on time for :data:`QUIET_S` of simulated time (a UAV that flickers
between late and on time stays in one burst), and the totals of every UAV at the end of the run
(also when zero: in a realtime run a zero says "counted, none").  Lockstep runs wait for every
command, so none of this applies to them and their logs carry none of it.
"""

from __future__ import annotations

import math
import re
from collections.abc import Callable, Iterable
from dataclasses import asdict, dataclass, field
from typing import Any

__all__ = [
    "LATE",
    "ON_TIME",
    "OVERRUN",
    "OVERRUN_END",
    "OVERRUN_TOTALS",
    "QUIET_S",
    "TOTALS",
    "CommandCounts",
    "CommandMailbox",
    "Note",
    "OverrunCounter",
    "OverrunTotals",
    "RunTimeliness",
    "run_timeliness",
]

#: Simulated seconds of on-time steps that close a burst.
QUIET_S = 1.0

#: Event kinds: a UAV's burst begins / ends, its totals; the world's overruns, likewise.
LATE, ON_TIME, TOTALS = "commands_late", "commands_on_time", "command_totals"
OVERRUN, OVERRUN_END, OVERRUN_TOTALS = "world_overrun", "world_on_time", "world_overruns"


@dataclass
class CommandCounts:
    """One UAV's commands that were not flown on time (see the module's definitions).

    Attributes
    ----------
    late : int
        Steps that flew a late command.
    held : int
        Steps with no command that flew the previous target again.
    skipped : int
        Commands never flown.
    failsafe : int
        Steps with no command that flew the failsafe target.
    most_late_ticks : int
        The most steps a flown command was behind the states it came from.
    longest_hold_ticks : int
        The longest run of consecutive held steps.
    """

    late: int = 0
    held: int = 0
    skipped: int = 0
    failsafe: int = 0
    most_late_ticks: int = 0
    longest_hold_ticks: int = 0

    def text(self) -> str:
        """``"late 3, held 20, skipped 36, failsafe 0, most late 21 ticks, longest hold 20
        ticks"``; :meth:`from_text` reads it back."""
        return (f"late {self.late}, held {self.held}, skipped {self.skipped}, failsafe "
                f"{self.failsafe}, most late {self.most_late_ticks} ticks, longest hold "
                f"{self.longest_hold_ticks} ticks")

    @classmethod
    def from_text(cls, text: str) -> CommandCounts:
        """The counts of a :meth:`text` (which may follow other words).

        Raises
        ------
        ValueError
            ``text`` holds no counts.
        """
        match = _COUNTS.search(text)
        if match is None:
            raise ValueError(f"no command counts in {text!r}")
        return cls(*(int(value) for value in match.groups()))

    def count(self, outcome: str, late_by: int, hold: int) -> None:
        """One step that was not on time: ``"late"`` (by ``late_by`` steps), ``"failsafe"``, or
        ``"held"`` (the ``hold``-th in a row)."""
        if outcome == "late":
            self.late += 1
            self.most_late_ticks = max(self.most_late_ticks, late_by)
        elif outcome == "failsafe":
            self.failsafe += 1
        else:
            self.held += 1
            self.longest_hold_ticks = max(self.longest_hold_ticks, hold)

    def as_dict(self) -> dict[str, int]:
        """The counts by name."""
        return asdict(self)


_COUNTS = re.compile(r"late (\d+), held (\d+), skipped (\d+), failsafe (\d+), most late (\d+) "
                     r"ticks, longest hold (\d+) ticks")


@dataclass(frozen=True)
class Note:
    """A run event to log: ``kind``, the UAV it is about (0: the world), its text."""

    kind: str
    uav: int
    text: str


class _Burst:
    """Hysteresis of one source: open at a bad step, closed after ``quiet`` good steps."""

    def __init__(self, quiet: int) -> None:
        self.quiet = quiet
        self.open_since = -1  # tick of the onset; -1: no burst
        self._good = 0

    def bad(self, tick: int) -> bool:
        """A bad step at ``tick``; True when it opens a burst."""
        self._good = 0
        if self.open_since >= 0:
            return False
        self.open_since = tick
        return True

    def good(self) -> bool:
        """A good step; True when it closes the open burst."""
        if self.open_since < 0:
            return False
        self._good += 1
        if self._good < self.quiet:
            return False
        self.open_since = -1
        return True

    def recovered_at(self, tick: int) -> int:
        """The first of the good steps that closed the burst at ``tick``."""
        return tick - self.quiet + 1


@dataclass
class _Uav:
    counts: CommandCounts
    burst: _Burst
    in_burst: CommandCounts = field(default_factory=CommandCounts)  # since the burst's onset
    last_flown: int = -1  # tick of the newest command flown
    hold: int = 0  # consecutive held steps so far
    fresh: bytes | None = None  # the command for the current tick
    late: tuple[int, bytes] | None = None  # the newest late command: (its tick, payload)
    flown: str = ""  # what the last take() gave it: "on time", "late" or "" (nothing)
    late_by: int = 0

    def tallies(self) -> tuple[CommandCounts, ...]:
        """The counts a command or step adds to: the totals, and the open burst's."""
        return (self.counts, self.in_burst) if self.burst.open_since >= 0 else (self.counts,)


class CommandMailbox:
    """The commands of a realtime run between two steps: which one each vehicle flies, and how
    timely it was.

    :meth:`deliver` each command as it arrives (O(1)), :meth:`take` the ones to fly at step
    ``k``, fly them, then :meth:`account` for the step (it returns the burst events to log).

    Parameters
    ----------
    n_uavs : int
        Formation size (UAVs are 1-based).
    period_s : float
        The control period (one tick) [s of simulated time].
    max_age_s : float
        A command computed from states older than this is never flown (the world's
        ``--command-timeout``: past it the vehicle is in failsafe anyway).
    """

    def __init__(self, n_uavs: int, period_s: float, max_age_s: float = math.inf) -> None:
        quiet = max(1, round(QUIET_S / period_s))
        self._uavs = [_Uav(CommandCounts(), _Burst(quiet)) for _ in range(n_uavs)]
        self._max_age = math.inf if math.isinf(max_age_s) else round(max_age_s / period_s)

    def deliver(self, uav: int, tick: int, payload: bytes, current: int) -> None:
        """A command of UAV ``uav`` for ``tick`` arrived while the world is at tick ``current``.

        A command for a future tick is ignored (the world's rules reject it).  A command is
        flown at most once and never when it is older than the one flown before or than
        ``max_age_s`` (it is then skipped).  Of two commands for the same tick the later one
        is kept (a MAVLink vehicle stamps commands with their arrival tick, and its pilot's
        newest one counts).
        """
        slot = self._uavs[uav - 1]
        if tick > current:
            return
        if tick <= slot.last_flown or current - tick > self._max_age:
            skipped = True  # flown already, older than what it flew, or too old to fly
        elif tick == current:
            skipped = slot.fresh is not None or slot.late is not None  # superseded by this one
            slot.fresh, slot.late = payload, None
        elif slot.fresh is not None or (slot.late is not None and slot.late[0] > tick):
            skipped = True  # a newer one is already here
        else:
            skipped = slot.late is not None  # superseded by this one
            slot.late = (tick, payload)
        if skipped:
            for counts in slot.tallies():
                counts.skipped += 1

    def take(self, current: int) -> dict[int, bytes]:
        """The command each UAV flies at step ``current`` (1-based UAV -> payload): the one for
        ``current``, else its newest late one; the mailbox is emptied."""
        commands: dict[int, bytes] = {}
        for uav, slot in enumerate(self._uavs, start=1):
            if slot.fresh is not None:
                commands[uav], slot.last_flown, slot.flown = slot.fresh, current, "on time"
            elif slot.late is not None:
                tick, commands[uav] = slot.late
                slot.last_flown, slot.flown, slot.late_by = tick, "late", current - tick
            else:
                slot.flown = ""
            slot.fresh = slot.late = None
        return commands

    def account(self, current: int, is_lost: Callable[[int], bool],
                is_failsafe: Callable[[int], bool]) -> list[Note]:
        """Count step ``current`` (flown with :meth:`take`'s commands) and return the events of
        the bursts it opened or closed.  A UAV whose controller is lost is not counted."""
        notes: list[Note] = []
        for uav, slot in enumerate(self._uavs, start=1):
            if is_lost(uav):
                continue
            if slot.flown == "on time":
                slot.hold = 0
                if slot.burst.good():
                    notes.append(self._closing(uav, slot, current))
                continue
            outcome = slot.flown or ("failsafe" if is_failsafe(uav) else "held")
            if slot.burst.bad(current):
                slot.in_burst = CommandCounts()
                notes.append(Note(LATE, uav, f"tick {current}: {self._what(outcome, slot)}"))
            slot.hold = slot.hold + 1 if outcome == "held" else 0
            for counts in slot.tallies():
                counts.count(outcome, slot.late_by, slot.hold)
        return notes

    @staticmethod
    def _what(outcome: str, slot: _Uav) -> str:
        if outcome == "late":
            return (f"the command of tick {slot.last_flown} flown {slot.late_by} "
                    f"tick{'s' if slot.late_by > 1 else ''} late")
        if outcome == "failsafe":
            return "no command (failsafe)"
        return "no command: the previous target held"

    @staticmethod
    def _closing(uav: int, slot: _Uav, current: int) -> Note:
        return Note(ON_TIME, uav, f"on time again from tick {slot.burst.recovered_at(current)}: "
                                  f"{slot.in_burst.text()}")

    def finish(self) -> list[Note]:
        """At the end of the run: the closing event of every burst still open, then every UAV's
        totals."""
        notes = []
        for uav, slot in enumerate(self._uavs, start=1):
            if slot.burst.open_since >= 0:
                notes.append(Note(ON_TIME, uav, f"still not on time at the end of the run "
                                                f"(since tick {slot.burst.open_since}): "
                                                f"{slot.in_burst.text()}"))
        notes += [Note(TOTALS, uav, slot.counts.text())
                  for uav, slot in enumerate(self._uavs, start=1)]
        return notes

    def totals(self, uav: int) -> CommandCounts:
        """UAV ``uav``'s counts so far."""
        return self._uavs[uav - 1].counts


@dataclass
class OverrunTotals:
    """The world's overruns over a run: how many of its ticks, and the worst lag."""

    overruns: int = 0
    ticks: int = 0
    worst_behind_ms: float = 0.0

    def text(self) -> str:
        """``"overruns 3 of 120 ticks, worst 12.5 ms behind"``; :meth:`from_text` reads it."""
        return (f"overruns {self.overruns} of {self.ticks} ticks, worst "
                f"{self.worst_behind_ms:.1f} ms behind")

    @classmethod
    def from_text(cls, text: str) -> OverrunTotals:
        """The totals of a :meth:`text`.

        Raises
        ------
        ValueError
            ``text`` holds no overrun totals.
        """
        match = _OVERRUNS.search(text)
        if match is None:
            raise ValueError(f"no overrun totals in {text!r}")
        return cls(int(match[1]), int(match[2]), float(match[3]))

    def as_dict(self) -> dict[str, float]:
        """The totals by name."""
        return asdict(self)


_OVERRUNS = re.compile(r"overruns (\d+) of (\d+) ticks, worst ([0-9.]+) ms behind")


class OverrunCounter:
    """The world's overruns (see the module's definition), one event per burst.

    Parameters
    ----------
    period_s : float
        The control period (one tick) [s of simulated time].
    """

    def __init__(self, period_s: float) -> None:
        self._burst = _Burst(max(1, round(QUIET_S / period_s)))
        self.totals = OverrunTotals()
        self._at_onset = 0

    def tick_sent(self, tick: int, behind_s: float) -> list[Note]:
        """Tick ``tick``'s states went out ``behind_s`` [s of wall time] after its deadline
        (negative: before it, as they should); the events of a burst opened or closed."""
        totals = self.totals
        totals.ticks += 1
        if behind_s < 0.0:
            if not self._burst.good():
                return []
            return [Note(OVERRUN_END, 0, f"on time again from tick "
                                         f"{self._burst.recovered_at(tick)}: overruns "
                                         f"{totals.overruns - self._at_onset}")]
        totals.overruns += 1
        totals.worst_behind_ms = max(totals.worst_behind_ms, 1e3 * behind_s)
        if not self._burst.bad(tick):
            return []
        self._at_onset = totals.overruns - 1
        return [Note(OVERRUN, 0, f"tick {tick}: its states went out {1e3 * behind_s:.1f} ms "
                                 "after its deadline (the world is behind the wall clock)")]

    def finish(self) -> list[Note]:
        """At the end of the run: the closing event of a burst still open, then the totals."""
        notes = []
        if self._burst.open_since >= 0:
            notes.append(Note(OVERRUN_END, 0, f"still behind at the end of the run (since tick "
                                              f"{self._burst.open_since}): overruns "
                                              f"{self.totals.overruns - self._at_onset}"))
        return [*notes, Note(OVERRUN_TOTALS, 0, self.totals.text())]


@dataclass(frozen=True)
class RunTimeliness:
    """What a realtime run's log says of its timeliness: every UAV's totals, the world's."""

    uavs: dict[int, CommandCounts]
    world: OverrunTotals | None

    def as_dict(self) -> dict[str, Any]:
        """For ``--json``: ``{"uavs": {"1": counts...}, "world": totals or None}``."""
        return {"uavs": {str(uav): counts.as_dict() for uav, counts in sorted(self.uavs.items())},
                "world": None if self.world is None else self.world.as_dict()}


def run_timeliness(events: Iterable[Any]) -> RunTimeliness | None:
    """The totals in a log's events (``RunEvent``: ``kind``, ``uav``, ``text``); ``None`` when
    there are none (a lockstep run, or a log older than these counts)."""
    uavs: dict[int, CommandCounts] = {}
    world = None
    for event in events:
        try:
            if event.kind == TOTALS and event.uav:
                uavs[int(event.uav)] = CommandCounts.from_text(event.text)
            elif event.kind == OVERRUN_TOTALS:
                world = OverrunTotals.from_text(event.text)
        except ValueError:  # not one of ours: left out
            continue
    if not uavs and world is None:
        return None
    return RunTimeliness(uavs, world)
