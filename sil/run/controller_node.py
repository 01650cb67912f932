"""A controller process (``sil controller``): one UAV's companion computer on Zenoh.

It connects to the world (or a router), claims its UAV (refused if another controller holds it),
receives the run's configuration with the claim, then answers every tick: once it holds tick
``k`` of its own state and its neighbours', it publishes one bundle: its SET_ATTITUDE_TARGET,
its diagnostics and timing (and a HEARTBEAT at 1 Hz).  It exits when the run ends, and by itself
when the world disappears.
"""

from __future__ import annotations

import queue
import sys
import threading
from collections.abc import Callable
from pathlib import Path

import zenoh

from sil.run.authentication import ControllerGrant, GrantError, parse_reply, tag, verify
from sil.run.lockstep import ControllerCore
from sil.run.messages import RunEvent
from sil.run.protocol import bundle_payload, decode_state_batch, split_bundle
from sil.run.runspec import RunSpec
from sil.run.transport import Keys, TransportError, open_session, pack_tick, unpack_tick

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
    """

    def __init__(
        self,
        uav: int,
        connect: list[str],
        run_id: str | None = None,
        zenoh_config: Path | None = None,
        say: Callable[[str], None] | None = None,
    ) -> None:
        self.uav, self.connect, self.run_id = uav, connect, run_id
        self.zenoh_config = zenoh_config
        self._say = say or (lambda text: print(text, file=sys.stderr, flush=True))
        self._inbox: queue.SimpleQueue[tuple[str, object]] = queue.SimpleQueue()
        self._stop = threading.Event()
        #: Set once the UAV is claimed: a stop signal before that ends the process at once
        #: (:mod:`sil.run.stop_signals`).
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
        for reply in session.get(keys.claim(self.uav), timeout=10.0):
            if reply.ok is None:
                raise ControllerError(f"claim of UAV {self.uav} failed: {reply.err.payload}")
            answer = parse_reply(bytes(reply.ok.payload))
            if not answer.get("granted"):
                raise ControllerError(f"claim of UAV {self.uav} refused: {answer.get('reason')}")
            try:
                return ControllerGrant.from_reply(answer), RunSpec.from_json(answer["spec"])
            except (GrantError, KeyError, TypeError, ValueError) as exc:
                raise ControllerError(f"claim of UAV {self.uav}: a malformed grant "
                                      f"({exc})") from None
        raise ControllerError(f"no answer to the claim of UAV {self.uav}: is the world there?")

    def _run(self, session: zenoh.Session) -> int:
        run_id = self.run_id or discover_run(session)
        keys = Keys(run_id)
        grant, spec = self._claim(session, keys)
        self.started = True
        forged = [0]  # world bundles dropped: their state tag did not check under W
        core = ControllerCore(
            self.uav, spec.n_uavs, spec.scenario(), spec.tuning_object(),
            spec.controller, spec.solver,  # type: ignore[arg-type]
        )

        def on_world(bundle: zenoh.Sample) -> None:
            payload = bytes(bundle.payload)
            tick, tags = unpack_tick(bytes(bundle.attachment) if bundle.attachment else None)
            if not verify(tags, grant.world_key, "state", run_id, 0, tick, payload):
                forged[0] += 1
                return
            try:
                parts = split_bundle(payload, nested=False)
            except Exception:  # not a bundle (protobuf raises DecodeError): ignored
                return
            for topic, _, payload in parts:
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
        publisher = session.declare_publisher(keys.controller(self.uav))
        token = session.liveliness().declare_token(keys.alive(f"controller/{self.uav}"))
        next_tick = 0
        period = core.period_s
        last_tick = int((spec.duration_s or spec.scenario().duration_s) / period + 1e-9)
        try:
            while True:
                try:
                    kind, item = self._inbox.get(timeout=1.0)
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
                # Lockstep sends tick k + 1 only after our answer to k; in realtime a tick that
                # never arrived is skipped, not waited for.
                publications = core.on_state_batch(tick, states, crashed)
                payload = bundle_payload((pub.topic, tick, pub.payload) for pub in publications)
                tags = (tag(grant.command_key, "command", run_id, self.uav, tick, payload)
                        + tag(grant.report_key, "report", run_id, self.uav, tick, payload))
                publisher.put(payload, attachment=pack_tick(tick, tags))
                next_tick = tick + 1
        finally:
            if forged[0]:
                self._say(f"sil controller {self.uav}: dropped {forged[0]} world messages "
                          "failing authentication")
            token.undeclare()
            for handle in handles:
                handle.undeclare()


__all__ += ["TransportError"]
