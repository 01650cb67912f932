"""The world process: N vehicles, the simulation clock, the Zenoh hub (``sil world``).

Lockstep (default): at tick ``k`` the world publishes every UAV's state stamped with ``k``, waits
for every live controller's SET_ATTITUDE_TARGET for ``k``, then steps.  A controller that does
not answer within ``tick_timeout_s`` of wall time, or whose liveliness token disappears, is
declared lost: its vehicle flies the failsafe target from then on, the others fly on (or the run
stops with ``fail_fast``).  A vehicle that crashes (left its envelope, hit the ground) is
disarmed and out of the flight, the others fly on (or the run stops with ``fail_fast``); the
world then exits 1 at the end.  ``realtime_factor`` paces the same loop to the wall clock: tick
``k`` is stepped at its deadline with what has arrived; a late command is flown at the next step,
a vehicle without one keeps its last target, and past ``command_timeout_s`` of simulated time it
enters failsafe.  Late, held and skipped commands and the world's overruns are counted and logged
(:mod:`sil.simulation.timeliness`).
"""

from __future__ import annotations

import json
import queue
import sys
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import zenoh

from sil.simulation.timeliness import CommandMailbox, Note, OverrunCounter
from sil.simulation.world_core import WorldCore
from sil.wire.admission import (
    UNAUTHENTICATED,
    WHY_DROPPED,
    Receiver,
    sender_label,
    sender_of,
)
from sil.wire.authentication import (
    ControllerGrant,
    ObserverRoles,
    RejectionCounter,
    new_key,
    report_key,
    tag,
    write_grant,
)
from sil.wire.protocol import NESTED_BUNDLE, bundle_payload, event_payload
from sil.wire.runspec import RunSpec
from sil.wire.topics import Publication
from sil.wire.transport import Keys, open_session, pack_header, unpack_header

__all__ = ["CONTESTED", "WorldOptions", "WorldServer"]

#: The run event of a run during which a UAV's claim was refused while claims were open.
CONTESTED = "contested"


@dataclass(frozen=True)
class WorldOptions:
    """How the world runs (everything that is not the run's configuration)."""

    listen: tuple[str, ...]
    zenoh_config: Path | None = None
    command_timeout_s: float = 3.0
    tick_timeout_s: float = 10.0
    startup_timeout_s: float = 60.0
    fail_fast: bool = False
    wait_for_recorder: bool = True
    fmu_path: Path | None = None
    #: Further liveliness roles (e.g. ``gcs``) that must be present before the first tick.
    wait_for: tuple[str, ...] = ()
    #: ``tcp:HOST:PORT``: every UAV is a MAVLink vehicle on PORT + 10 (i - 1) instead of a
    #: Zenoh controller's (:mod:`bridge.vehicle_links`); the run is paced to the wall clock.
    mavlink: str | None = None
    #: A private directory (``sil run``'s): the grants of every UAV's controller, the recorder
    #: and the observers waited for are written there (``controller-<i>.json``,
    #: ``recorder.json``, ``<role>.json``, each 0600), and no claim is open on the network.
    grants_dir: Path | None = None
    #: With ``mavlink``: the MAVLink 2 signing key of every vehicle link (:mod:`bridge.signing`).
    signing_key: bytes | None = field(default=None, repr=False)


@dataclass
class _Claims:
    granted: dict[int, bytes] = field(default_factory=dict)  # UAV -> its command key K_i
    alive: set[int] = field(default_factory=set)
    lock: threading.Lock = field(default_factory=threading.Lock)


class WorldServer:
    """Serve one run as the hub of its Zenoh sessions.

    Parameters
    ----------
    spec : RunSpec
        The run's configuration (given to every controller that claims a UAV).
    options : WorldOptions
        Endpoints, timeouts, fault policy.
    say : callable
        Where one-line status messages go (default: stderr).
    """

    def __init__(
        self,
        spec: RunSpec,
        options: WorldOptions,
        say: Callable[[str], None] | None = None,
    ) -> None:
        self.spec, self.options = spec, options
        self.keys = Keys(spec.run_id)
        self._say = say or (lambda text: print(text, file=sys.stderr, flush=True))
        self._inbox: queue.SimpleQueue[tuple[str, object]] = queue.SimpleQueue()
        self._claims = _Claims()
        self._private = False  # every grant went privately to the run's own processes
        self._contested: list[str] = []  # refused claims of a UAV while claims are open
        # W and R (sil.wire.authentication): made here, sent only in grants' private replies.
        self._world_key, self._report_secret = new_key(), new_key()
        self._observers = ObserverRoles(self._world_key, self._report_secret, options.wait_for)
        self._rejections = RejectionCounter()
        self._receiver = Receiver(spec.run_id, spec.n_uavs, None, self._command_key, "command")
        self._stop = threading.Event()
        #: A stop signal always asks the world to stop: from its first moment it serves a run
        #: whose end every process waits for (:mod:`sil.processes.stop_signals`).
        self.started = True
        self._failed = ""  # set (with the reason) when --fail-fast ends the run
        self._recorder_alive = threading.Event()
        self._recorder_done = threading.Event()
        self._roles: set[str] = set()
        self._links: list = []
        self.core = WorldCore(
            spec.scenario(), spec.tuning_object(), spec.n_uavs, spec.controller,  # type: ignore[arg-type]
            spec.solver, options.fmu_path, options.command_timeout_s,  # type: ignore[arg-type]
            spec.duration_s,
        )
        self._mailbox = CommandMailbox(spec.n_uavs, self.core.period_s, options.command_timeout_s)
        self._overruns = OverrunCounter(self.core.period_s)

    # ------------------------------------------------------------------ zenoh callbacks
    def _command_key(self, uav: int) -> bytes | None:
        with self._claims.lock:
            return self._claims.granted.get(uav)

    def _on_claim(self, query: zenoh.Query) -> None:
        """``claim/<i>``: UAV i's controller (K_i, P_i, W); ``claim/recorder`` and
        ``claim/observer/<role>`` (a role the world waits for): W and R.  Each once."""
        key = str(query.key_expr)
        what = self.keys.relative(key).removeprefix("claim/")
        if what == "recorder" or what.startswith("observer/"):
            query.reply(key, json.dumps(self._grant_role(what)).encode())
            return
        try:
            uav = int(what)
        except ValueError:
            query.reply_err(b"bad claim key")
            return
        reply: dict[str, object]
        with self._claims.lock:
            if not 1 <= uav <= self.spec.n_uavs:
                reply = {"granted": False, "reason": f"no UAV {uav} in this run"}
            elif uav in self._claims.granted and (self._private or self.options.mavlink):
                held = ("a MAVLink vehicle of this run" if self.options.mavlink else
                        "flown by the run's own controller: this run opens no claim")
                reply = {"granted": False, "reason": f"UAV {uav} is {held}"}
            elif uav in self._claims.granted:
                reply = {"granted": False, "reason": f"UAV {uav} already has a controller"}
                self._contested.append(f"UAV {uav}")
            else:
                claim = new_key()
                self._claims.granted[uav] = claim
                grant = ControllerGrant(claim, report_key(self._report_secret, uav),
                                        self._world_key)
                reply = {"granted": True, **grant.to_reply(), "spec": self.spec.to_json()}
        if not reply["granted"]:
            self._inbox.put(("refused", (uav, str(reply["reason"]))))
        query.reply(key, json.dumps(reply).encode())

    def _grant_role(self, role: str) -> dict[str, object]:
        reply = self._observers.grant(role)
        if not reply["granted"]:
            self._inbox.put(("refused", (0, str(reply["reason"]))))
        return reply

    def _on_info(self, query: zenoh.Query) -> None:
        # Under the run's own key, not the query's: a discovery asks ``sil/*/info``.
        query.reply(f"{self.keys.root}/info", self.spec.to_json().encode())

    def _on_command(self, sample: zenoh.Sample) -> None:
        """A controller's bundle: flown only when admitted (its command tag checks under K_i,
        it is new, and it holds only what UAV i's controller may say:
        :mod:`sil.wire.admission`)."""
        key = self.keys.relative(str(sample.key_expr))
        tick, sequence, tags = unpack_header(bytes(sample.attachment) if sample.attachment
                                             else None)
        found = self._receiver.admit(key, tick, sequence, tags, bytes(sample.payload))
        if isinstance(found, str):
            uav = sender_of(key, self.spec.n_uavs)
            what = "commands" if found == UNAUTHENTICATED else "bundles"
            self._inbox.put(("dropped", (found, f"{sender_label(uav)} {what}")))
            return
        target = f"uav/{found.sender}/attitude_target"
        for topic, _, part in found.parts:
            if topic == target:
                self._inbox.put(("command", (found.sender, found.tick, part)))

    def _on_alive(self, sample: zenoh.Sample) -> None:
        role = self.keys.relative(str(sample.key_expr)).removeprefix("alive/")
        present = sample.kind == zenoh.SampleKind.PUT
        if role == "recorder":
            (self._recorder_alive if present else self._recorder_done).set()
            if not present and not self._stop.is_set() and not self.core.finished:
                self._inbox.put(("recorder_lost", None))
            return
        if not role.startswith("controller/"):
            with self._claims.lock:
                (self._roles.add if present else self._roles.discard)(role)
            return
        if role.startswith("controller/"):
            try:
                uav = int(role.split("/")[1])
            except ValueError:
                return
            with self._claims.lock:
                (self._claims.alive.add if present else self._claims.alive.discard)(uav)
            if not present:
                self._inbox.put(("lost", (uav, "controller process gone (liveliness lost)")))

    # ------------------------------------------------------------------ main loop
    def request_stop(self) -> None:
        """Ask the loop to end after the current tick (Ctrl-C, SIGTERM)."""
        self._stop.set()
        self._inbox.put(("stop", None))

    def serve(self, ready: Callable[[], None] | None = None) -> int:
        """Run to the end; returns the exit status (0 completed, 1 stopped or a vehicle crashed,
        130 interrupted)."""
        keys, spec = self.keys, self.spec
        if self.options.grants_dir is not None:
            self._write_grants(self.options.grants_dir)
        session = open_session("peer", listen=list(self.options.listen),
                               config_file=self.options.zenoh_config)
        try:
            self._open_vehicle_links()
            return self._serve(session, keys, spec, ready)
        finally:
            for link in self._links:
                link.close()
            self.core.close()
            session.close()

    def _write_grants(self, directory: Path) -> None:
        """Every UAV and role of the run taken, their grants written privately into
        ``directory`` (:func:`sil.wire.authentication.write_grant`): nobody can claim one."""
        spec = self.spec.to_json()
        uavs = [] if self.options.mavlink else range(1, self.spec.n_uavs + 1)
        for uav in uavs:
            with self._claims.lock:
                claim = self._claims.granted[uav] = new_key()
            grant = ControllerGrant(claim, report_key(self._report_secret, uav), self._world_key)
            write_grant(directory / f"controller-{uav}.json",
                        {"granted": True, **grant.to_reply(), "spec": spec})
        for role in ("recorder", *(f"observer/{name}" for name in self.options.wait_for)):
            write_grant(directory / f"{role.removeprefix('observer/')}.json",
                        {**self._observers.take(role), "spec": spec})
        self._private = True

    def _open_vehicle_links(self) -> None:
        """``--mavlink``: each UAV listens as a MAVLink vehicle, its claim held by its link."""
        if self.options.mavlink is None:
            return
        from bridge.vehicle_links import VehicleLink, vehicle_endpoint
        from sil.simulation.autopilot import ardupilot_parameters
        from sil.wire.messages import MavlinkFrame

        core = self.core
        core.track_reference = False
        nominal = self.spec.scenario().nominal
        parameters = ardupilot_parameters(nominal.hover_thrust_n / nominal.max_thrust_n)
        core.emulate_autopilots(parameters)
        # Each vehicle's local frame is where it stands at the start, on the ground (a real
        # vehicle's EKF origin is where it booted): a pilot must place them in one frame.
        origins = core.states()[:, :3].copy()
        origins[:, 2] = 0.0

        def on_arm(uav: int, armed: bool) -> None:
            self._inbox.put(("arm", (uav, armed)))

        def on_command(uav: int, frame: bytes) -> None:
            tick = core.tick
            payload = MavlinkFrame(tick=tick, uav=uav, frame=frame).SerializeToString()
            self._inbox.put(("command", (uav, tick, payload)))  # its link holds the claim

        for uav in range(1, self.spec.n_uavs + 1):
            core.set_grounded(uav, True)
            with self._claims.lock:
                self._claims.granted[uav] = new_key()  # no Zenoh controller can claim it
            self._links.append(VehicleLink(
                uav, vehicle_endpoint(self.options.mavlink, uav), core.period_s,
                on_arm, on_command, parameters=parameters, origin_m=origins[uav - 1],
                signing_key=self.options.signing_key,
            ))

    def _sync_vehicles(self) -> None:
        """Each MAVLink vehicle's mode and parameters to the world, its landed state back."""
        for link in self._links:
            self.core.set_vehicle_status(link.uav, link.mode, dict(link.params))
            link.landed = self.core.landed(link.uav)

    def _serve(
        self, session: zenoh.Session, keys: Keys, spec: RunSpec, ready: Callable[[], None] | None
    ) -> int:
        handles = [
            session.declare_queryable(f"{keys.root}/claim/**", self._on_claim),
            session.declare_queryable(f"{keys.root}/info", self._on_info),
            session.declare_subscriber(keys.all_controllers, self._on_command),
            session.liveliness().declare_subscriber(
                f"{keys.root}/alive/**", self._on_alive, history=True
            ),
        ]
        # Back-pressure, not loss: a receiver that cannot keep up (the recorder beside a
        # flood) slows the world down; Zenoh's default for a put is to drop.
        publisher = session.declare_publisher(
            keys.world, congestion_control=zenoh.CongestionControl.BLOCK)
        self._carried: list[tuple[int, Publication]] = []
        sequence = [0]

        def publish(tick: int, publications: list[Publication]) -> None:
            # One Zenoh message: what the last step left to send (nested: a controller skips it
            # whole), then these publications.
            parts = [(pub.topic, tick, pub.payload) for pub in publications]
            if self._carried:
                carried = bundle_payload((pub.topic, t, pub.payload) for t, pub in self._carried)
                parts.insert(0, (NESTED_BUNDLE, tick, carried))
                self._carried = []
            if parts:
                payload = bundle_payload(parts)
                sequence[0] += 1
                state_tag = tag(self._world_key, "state", keys.run_id, 0, tick, sequence[0],
                                payload)
                publisher.put(payload, attachment=pack_header(tick, sequence[0], state_tag))

        token = session.liveliness().declare_token(keys.alive("world"))
        if ready is not None:
            ready()
        status = 0
        try:
            if not self._wait_for_everyone(publish):
                status = 130 if self._stop.is_set() else 2
                return status
            status = self._loop(publish)
            if status == 0 and self._contested:
                # Claims are open (sil world): two processes wanted one UAV, and which one is
                # the run's own is not known to the world.  The run is not clean.
                text = (f"a claim of {', '.join(sorted(set(self._contested)))} was refused: "
                        "another process held it, and whether that one was the run's own is "
                        "not known (close the claims: the ACL of docs/security.md)")
                self._say(f"sil world: {text}")
                publish(self.core.tick, [self.core.event(CONTESTED, text)])
                status = 1
            return 1 if status == 0 and any(self.core.crashed_flags()) else status
        finally:
            self._finish(publish, status)
            token.undeclare()
            for handle in handles:
                handle.undeclare()

    def _wait_for_everyone(self, publish: Callable[[int, list[Publication]], None]) -> bool:
        deadline = time.monotonic() + self.options.startup_timeout_s
        needed = set() if self.options.mavlink else set(range(1, self.spec.n_uavs + 1))
        early: list[Publication] = []  # events before the recorder listens: held until it does

        def hold(tick: int, publications: list[Publication]) -> None:
            early.extend(publications)

        while time.monotonic() < deadline and not self._stop.is_set():
            with self._claims.lock:
                ready = needed <= (self._claims.alive & set(self._claims.granted))
                ready = ready and set(self.options.wait_for) <= self._roles
            if ready and (not self.options.wait_for_recorder or self._recorder_alive.is_set()):
                publish(0, early)
                return True
            for kind, item in self._drain(timeout=0.05):
                if kind in ("refused", "dropped", "arm"):
                    self._handle(kind, item, 0, {}, hold)
        if not self._stop.is_set():
            with self._claims.lock:
                missing = sorted(needed - self._claims.alive)
            with self._claims.lock:
                absent = sorted(set(self.options.wait_for) - self._roles)
            what = (f"controllers for UAV {missing}" if missing
                    else f"the {', '.join(absent)} bridge" if absent else "the recorder")
            self._say(f"sil world: error: {what} did not join within "
                      f"{self.options.startup_timeout_s:g} s")
        return False

    @property
    def _counting(self) -> bool:
        """Whether late, held and skipped commands and overruns are counted: in a realtime run
        of Zenoh controllers (a MAVLink vehicle's commands are stamped with the tick they arrive
        at, so never late, and its pilot sends at its own rate; lockstep waits for every one)."""
        return self.spec.realtime_factor is not None and not self._links

    def _drain(self, timeout: float) -> list[tuple[str, object]]:
        items = []
        try:
            items.append(self._inbox.get(timeout=timeout))
            while True:
                items.append(self._inbox.get_nowait())
        except queue.Empty:
            pass
        return items

    def _loop(self, publish: Callable[[int, list[Publication]], None]) -> int:
        core, opts = self.core, self.options
        factor = self.spec.realtime_factor
        period = core.period_s
        started = time.monotonic()
        self._pending_events: list[Publication] = []
        counting = self._counting
        while not core.finished:
            k = core.tick
            # One message carries every UAV's state (O(N) messages per tick, not O(N^2)); the
            # recorder logs it as one state channel per UAV, as the in-process run does.
            publish(k, [core.clock(), Publication("states", core.state_batch())])
            commands: dict[int, bytes] = {}
            notes: list[Note] = []
            if factor is None:
                deadline = time.monotonic() + opts.tick_timeout_s
            else:
                deadline = started + (k + 1) * period / factor
                if counting:
                    notes += self._overruns.tick_sent(k, time.monotonic() - deadline)
            while not self._stop.is_set() and not self._failed:
                expected = {u for u in range(1, self.spec.n_uavs + 1) if not core.is_lost(u)}
                if factor is None and expected <= set(commands):
                    break
                now = time.monotonic()
                # Past the deadline what has arrived is still read (a world behind the wall
                # clock would otherwise never see a command again), then the tick is stepped.
                for kind, item in self._drain(timeout=max(0.0, min(0.05, deadline - now))):
                    self._handle(kind, item, k, commands, publish)
                if now >= deadline:
                    break
            if self._failed:
                publish(k, [core.event("stopped", self._failed)])
                return 1
            if self._stop.is_set():
                return 130
            if factor is None:
                for uav in sorted(expected - set(commands)):
                    event = core.mark_lost(uav, f"no command for tick {k} within "
                                                f"{opts.tick_timeout_s:g} s (hung)")
                    if event is not None:
                        self._say(f"sil world: UAV {uav}: controller hung at tick {k}")
                        publish(k, [event])
                        if opts.fail_fast:
                            publish(k, [core.event("stopped", "fail-fast: a controller failed")])
                            return 1
            else:
                commands = self._mailbox.take(k)
            if self._links:
                self._sync_vehicles()
            time_s = core.time_s
            step = core.step(commands)
            if counting:
                notes += self._mailbox.account(k, core.is_lost, core.is_failsafe)
            # The step's reports travel with the next tick's states (one message per tick).
            self._carried = [(k, pub) for pub in step.publications]
            self._carried += [(k, _note_event(time_s, note)) for note in notes]
            for uav in step.auto_disarmed:
                self._links[uav - 1].set_disarmed()
            for uav in step.crashed:
                reason = core.crash_reason(uav)
                self._say(f"sil world: UAV {uav} crashed: {reason}; disarmed, the others fly on")
                if self._links:
                    self._links[uav - 1].set_crashed(reason)
                if opts.fail_fast and not step.stop_reason:
                    step.stop_reason = f"fail-fast: UAV {uav} crashed"
            if self._links:
                self._sync_vehicles()
                states = core.states()
                for i, link in enumerate(self._links):
                    link.send_tick(core.tick, core.time_s, states[i], core.is_failsafe(i + 1))
            if step.stop_reason:
                self._say(f"sil world: stopped: {step.stop_reason}")
                publish(k, [core.event("stopped", step.stop_reason)])
                return 1
        return 0

    def _handle(
        self,
        kind: str,
        item: object,
        k: int,
        commands: dict[int, bytes],
        publish: Callable[[int, list[Publication]], None],
    ) -> None:
        core = self.core
        if kind == "command":
            uav, tick, payload = item  # type: ignore[misc]
            if self._links:
                tick = k  # a MAVLink vehicle's command counts at the tick the world takes it
            if self.spec.realtime_factor is not None:
                self._mailbox.deliver(uav, tick, payload, k)  # a late one: flown at the next step
            elif tick == k:
                commands.setdefault(uav, payload)  # flown at most once
        elif kind == "lost":
            uav, reason = item  # type: ignore[misc]
            if core.finished:
                return
            event = core.mark_lost(uav, reason)
            if event is not None:
                self._say(f"sil world: UAV {uav}: {reason}")
                publish(k, [event])
                if self.options.fail_fast:
                    self._failed = f"fail-fast: UAV {uav}: {reason}"
        elif kind == "arm":
            uav, armed = item  # type: ignore[misc]
            if core.crash_reason(uav):
                return  # crashed while the command was on its way: it stays disarmed
            core.set_grounded(uav, not armed)
            publish(k, [core.event("armed" if armed else "disarmed", "MAVLink vehicle link", uav)])
        elif kind == "refused":
            uav, reason = item  # type: ignore[misc]
            self._say(f"sil world: refused a claim: {reason}")
            publish(k, [core.event("claim_refused", reason, uav)])
        elif kind == "recorder_lost":
            # Nobody can log this; it is said, and the run goes on (the others are not
            # stopped by one process's fault): the log ends at the recorder's last chunk.
            self._say("sil world: the recorder is gone (its liveliness ended): the run goes on "
                      "unrecorded")
            publish(k, [core.event("recorder_lost", "the run goes on unrecorded")])
        elif kind == "dropped":
            reason, source = item  # type: ignore[misc]
            if self._rejections.note(f"{source} {reason}", time.monotonic()):  # one per burst
                why = WHY_DROPPED[reason]
                self._say(f"sil world: dropped {source} {why}")
                publish(k, [core.event(reason, f"{source} {why} dropped (burst begins)")])

    def _finish(self, publish: Callable[[int, list[Publication]], None], status: int) -> None:
        for link in self._links:
            if link.drops:
                counts = ", ".join(f"{why} {n}" for why, n in sorted(link.drops.items()))
                self._say(f"sil world: UAV {link.uav} MAVLink link dropped: {counts}")
                publish(self.core.tick, [self.core.event("link_drops", counts, link.uav)])
            if link.unknown_params:
                from bridge.vehicle_links import unknown_params_text

                text = unknown_params_text(link.unknown_params)
                self._say(f"sil world: UAV {link.uav} {text}")
                publish(self.core.tick, [self.core.event("unknown_params", text, link.uav)])
        if self._counting:
            notes = self._mailbox.finish() + self._overruns.finish()
            publish(self.core.tick, [_note_event(self.core.time_s, n) for n in notes])
            for uav in range(1, self.spec.n_uavs + 1):
                counts = self._mailbox.totals(uav)
                if counts.late or counts.held or counts.skipped or counts.failsafe:
                    self._say(f"sil world: UAV {uav} commands not on time: {counts.text()}")
        if self._receiver.dropped:
            counts = self._receiver.dropped_text()
            self._say(f"sil world: dropped controller bundles: {counts}")
            publish(self.core.tick, [self.core.event("dropped", f"dropped: {counts}")])
        text = {0: "completed", 1: "stopped", 130: "interrupted"}.get(status, "failed")
        publish(self.core.tick, [self.core.event("end", text)])
        if self._recorder_alive.is_set():
            self._recorder_done.wait(timeout=30.0)



def _note_event(time_s: float, note: Note) -> Publication:
    """A timeliness note as the run event of the tick it was counted at."""
    return Publication("event", event_payload(time_s, note.kind, note.text, note.uav))
