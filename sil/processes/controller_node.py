"""A controller process (``sil controller``): one UAV's companion computer on Zenoh.

It connects to the world (or a router), claims its UAV (refused if another controller holds it),
receives the run's configuration with the claim, then answers the ticks: once it holds tick
``k`` of its own state and its neighbours', it publishes one bundle: its SET_ATTITUDE_TARGET,
its diagnostics and timing (and a HEARTBEAT at 1 Hz).  It exits when the run ends, and by itself
when the world disappears.

A controller answers the newest state it holds.  In lockstep that is every tick (the world sends
``k + 1`` only after every answer to ``k``).  In a realtime run a controller that fell behind
(paused, starved of CPU) finds several states waiting: it answers the newest and skips the older
ones, whose commands could only be flown late.  A skipped state still joins the controller's
history (the increment of eq. 9 spans one period); the count is in every ``timing`` message
(``states_skipped``) and said when the controller exits.
"""

from __future__ import annotations

import queue
import sys
import threading
import time
from collections import deque
from collections.abc import Callable
from pathlib import Path

import zenoh

from sil.simulation.controller_core import ControllerCore
from sil.wire.admission import Receiver
from sil.wire.authentication import (
    ControllerGrant,
    GrantError,
    no_answer,
    parse_reply,
    tag,
    take_grant,
)
from sil.wire.messages import RunEvent, StateBatch
from sil.wire.protocol import bundle_payload, decode_state_batch
from sil.wire.runspec import RunSpec
from sil.wire.transport import Keys, TransportError, open_session, pack_header, unpack_header

__all__ = ["ControllerError", "ControllerNode", "discover_run"]


class ControllerError(RuntimeError):
    """The controller cannot join the run (refused claim, no run found)."""


def discover_run(session: zenoh.Session, timeout_s: float = 5.0) -> str:
    """The run id of the only run reachable through ``session``."""
    runs = set()
    for reply in session.get("sil/*/info", timeout=timeout_s):
        if reply.ok is not None:
            runs.add(str(reply.ok.key_expr).split("/")[1])
    if not runs:
        raise ControllerError("no run found: is the world reachable at that endpoint?")
    if len(runs) > 1:
        raise ControllerError(f"several runs reachable ({', '.join(sorted(runs))}): pass --run")
    return runs.pop()


class ControllerNode:
    """Join a run as the controller of UAV ``uav``.

    Parameters
    ----------
    uav : int
        1-based UAV id.
    connect : list of str
        Zenoh endpoints of the world or a router.
    run_id : str, optional
        The run to join (discovered when there is exactly one).
    zenoh_config : Path, optional
        Zenoh configuration (TLS, authentication) for the session.
    say : callable
        One-line status output (default: stderr).
    grant_file : Path, optional
        The grant written for this controller by its world (``sil run``'s own controllers:
        :func:`sil.wire.authentication.take_grant`), instead of a claim on the network.
    """

    def __init__(
        self,
        uav: int,
        connect: list[str],
        run_id: str | None = None,
        zenoh_config: Path | None = None,
        say: Callable[[str], None] | None = None,
        grant_file: Path | None = None,
    ) -> None:
        self.uav, self.connect, self.run_id = uav, connect, run_id
        self.zenoh_config, self.grant_file = zenoh_config, grant_file
        self._say = say or (lambda text: print(text, file=sys.stderr, flush=True))
        self._inbox: queue.SimpleQueue[tuple[str, object]] = queue.SimpleQueue()
        self._stop = threading.Event()
        #: Set once the UAV is claimed: a stop signal before that ends the process at once
        #: (:mod:`sil.processes.stop_signals`).
        self.started = False

    def request_stop(self) -> None:
        """End after the current tick."""
        self._stop.set()
        self._inbox.put(("stop", None))

    def run(self) -> int:
        """Serve until the run ends: 0 at its end, 3 if the world was lost, 130 on a signal."""
        session = open_session("client", connect=self.connect, config_file=self.zenoh_config)
        try:
            return self._run(session)
        finally:
            session.close()

    def _claim(self, session: zenoh.Session, keys: Keys) -> tuple[ControllerGrant, RunSpec]:
        if self.grant_file is not None:
            try:
                return self._granted(take_grant(self.grant_file))
            except GrantError as exc:
                raise ControllerError(f"UAV {self.uav}: {exc}") from None
        for reply in session.get(keys.claim(self.uav), timeout=10.0):
            if reply.ok is None:
                raise ControllerError(f"claim of UAV {self.uav} failed: {reply.err.payload}")
            answer = parse_reply(bytes(reply.ok.payload))
            if not answer.get("granted"):
                raise ControllerError(f"claim of UAV {self.uav} refused: {answer.get('reason')}")
            return self._granted(answer)
        raise ControllerError(f"no answer to the claim of UAV {self.uav}: "
                              f"{no_answer(session, keys)}")

    def _granted(self, answer: dict) -> tuple[ControllerGrant, RunSpec]:
        try:
            return ControllerGrant.from_reply(answer), RunSpec.from_json(answer["spec"])
        except (GrantError, KeyError, TypeError, ValueError) as exc:
            raise ControllerError(f"claim of UAV {self.uav}: a malformed grant "
                                  f"({exc})") from None

    def _run(self, session: zenoh.Session) -> int:
        run_id = self.run_id or discover_run(session)
        keys = Keys(run_id)
        grant, spec = self._claim(session, keys)
        self.started = True
        receiver = Receiver(run_id, spec.n_uavs, grant.world_key, nested=False)
        core = ControllerCore(
            self.uav, spec.n_uavs, spec.scenario(), spec.tuning_object(),
            spec.controller, spec.solver,  # type: ignore[arg-type]
        )

        def on_world(bundle: zenoh.Sample) -> None:
            tick, sequence, tags = unpack_header(bytes(bundle.attachment) if bundle.attachment
                                                 else None)
            found = receiver.admit("world", tick, sequence, tags, bytes(bundle.payload))
            if isinstance(found, str):  # counted by the receiver
                return
            for topic, _, payload in found.parts:
                if topic in ("states", "event"):
                    self._inbox.put((topic, payload))

        def on_world_alive(sample: zenoh.Sample) -> None:
            if sample.kind == zenoh.SampleKind.DELETE:
                self._inbox.put(("world_lost", None))

        handles = [
            session.declare_subscriber(keys.world, on_world),
            session.liveliness().declare_subscriber(
                keys.alive("world"), on_world_alive, history=True
            ),
        ]
        # Back-pressure, not loss (as the world's): the recorder logs every bundle.
        publisher = session.declare_publisher(
            keys.controller(self.uav), congestion_control=zenoh.CongestionControl.BLOCK)
        sequence = 0
        token = session.liveliness().declare_token(keys.alive(f"controller/{self.uav}"))
        next_tick = 0
        period = core.period_s
        last_tick = int((spec.duration_s or spec.scenario().duration_s) / period + 1e-9)
        pending: deque[tuple[str, object]] = deque()  # taken from the inbox, not yet handled
        # Realtime: a state that comes more than a few periods after the last answer may be the
        # head of a backlog (this process was paused); the rest of it is let in before choosing.
        wall_period_s = period / spec.realtime_factor if spec.realtime_factor else None
        answered_at: float | None = None  # no gap before the first answer: nothing to catch up
        settled = False
        try:
            while True:
                try:
                    kind, item = pending.popleft() if pending else self._inbox.get(timeout=1.0)
                except queue.Empty:
                    continue
                if kind == "stop":
                    return 130
                if kind == "world_lost":
                    if next_tick >= last_tick:  # the run was over: its end event raced this
                        return 0
                    self._say(f"sil controller {self.uav}: the world is gone; exiting")
                    return 3
                if kind == "event":
                    if RunEvent.FromString(item).kind == "end":  # type: ignore[arg-type]
                        return 0
                    continue
                tick, _, states, _, crashed = decode_state_batch(item)  # type: ignore[arg-type]
                if tick < next_tick or states.shape[0] != spec.n_uavs:
                    continue  # a tick already answered, or not a batch of this run
                quiet_s = cap_s = 0.0
                if (wall_period_s is not None and answered_at is not None and not settled
                        and time.monotonic() - answered_at > _BACKLOG_GAP_PERIODS * wall_period_s):
                    # once per gap; a backlog comes in a burst, the world's states one per period
                    quiet_s = min(_SETTLE_S, wall_period_s / 4)
                    cap_s, settled = wall_period_s, True
                if _newer_states_waiting(self._inbox, pending, tick, quiet_s, cap_s):
                    # Behind the world (a realtime run; lockstep never sends ahead): the
                    # newest state is answered, this one only joins the history (counted).
                    core.skip_state_batch(tick, states)
                    next_tick = tick + 1
                    continue
                # Lockstep sends tick k + 1 only after our answer to k; in realtime a tick that
                # never arrived is skipped, not waited for.
                publications = core.on_state_batch(tick, states, crashed)
                payload = bundle_payload((pub.topic, tick, pub.payload) for pub in publications)
                sequence += 1
                tags = (tag(grant.command_key, "command", run_id, self.uav, tick, sequence,
                            payload)
                        + tag(grant.report_key, "report", run_id, self.uav, tick, sequence,
                              payload))
                publisher.put(payload, attachment=pack_header(tick, sequence, tags))
                answered_at, settled = time.monotonic(), False
                next_tick = tick + 1
        finally:
            if core.states_skipped:
                self._say(f"sil controller {self.uav}: fell behind the world and skipped "
                          f"{core.states_skipped} older states to answer the newest")
            if receiver.dropped:
                self._say(f"sil controller {self.uav}: dropped world bundles: "
                          f"{receiver.dropped_text()}")
            token.undeclare()
            for handle in handles:
                handle.undeclare()


#: A state this many wall periods after the last answer may head a backlog ...
_BACKLOG_GAP_PERIODS = 3.0
#: ... whose rest is let in until the inbox has been quiet this long (at most a quarter of a
#: wall period, so that the world's next state, a period later, is not taken for the burst),
#: for at most a wall period in all.
_SETTLE_S = 0.01


def _newer_states_waiting(inbox: queue.SimpleQueue[tuple[str, object]],
                          pending: deque[tuple[str, object]], tick: int,
                          quiet_s: float = 0.0, cap_s: float = 0.0) -> bool:
    """Whether a state batch newer than ``tick`` is waiting behind the one in hand.

    What has arrived moves from ``inbox`` to the end of ``pending`` (kept in order), which is
    searched.  With ``quiet_s > 0`` the inbox is read until it has been quiet for ``quiet_s``,
    and for at most ``cap_s`` in all (a backlog arriving after a pause).
    """
    deadline = time.monotonic() + cap_s
    while True:
        try:
            if quiet_s > 0:
                wait_s = min(quiet_s, deadline - time.monotonic())
                pending.append(inbox.get(timeout=wait_s) if wait_s > 0 else inbox.get_nowait())
            else:
                pending.append(inbox.get_nowait())
        except queue.Empty:
            break
    return any(kind == "states" and StateBatch.FromString(item).tick > tick  # type: ignore[arg-type]
               for kind, item in pending)


__all__ += ["TransportError"]
