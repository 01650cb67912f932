"""``sil replay``: a recorded flight back onto Zenoh, paced by its simulation time.

The replayer takes the world's place: it answers ``sil/<run>/info`` with the recorded run
configuration, holds the world's liveliness token, and publishes the log's raw topics
(:mod:`sil.wire.messages`) tick by tick under the run's key expressions — the world's topics
(``clock``, ``uav/<i>/state``, ``uav/<i>/inputs``, ``event``) in a bundle on ``world``, each
controller's (``attitude_target``, ``diag``, ``timing``, ``heartbeat``) in a bundle on
``uav/<i>/tick``.  States go out as the log holds them, one ``uav/<i>/state`` part per UAV, not
as the live run's ``states`` batch.  So ``sil record`` (or any subscriber) sees the flight again.
As the world does, it makes the run's world key and report secret, grants them to the recorder
and to observers (``claim/recorder``, ``claim/observer/<role>``, each once) and tags every
bundle (:mod:`sil.wire.authentication`); it grants no UAV: nothing flies a replay.
"""

from __future__ import annotations

import fnmatch
import json
import threading
import time
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass

import zenoh

from sil.logs.reader import LogContents, LogError
from sil.wire.admission import CONTROLLER_LEAVES
from sil.wire.authentication import TAG_SIZE, ObserverRoles, new_key, report_key, tag
from sil.wire.protocol import bundle_payload
from sil.wire.runspec import RunSpec
from sil.wire.topics import parse_uav_topic
from sil.wire.transport import Keys, pack_header

__all__ = ["ReplayStats", "Replayer", "raw_topics"]



def raw_topics(log: LogContents, patterns: Sequence[str] = ()) -> list[str]:
    """The log's raw topics (schema ``sil.*``, no leading ``/``) matching any glob pattern.

    Raises
    ------
    LogError
        When patterns are given and none matches.
    """
    topics = sorted(
        info.topic.lstrip("/") for info in log.channels.values()
        if info.schema_name.startswith("sil.")
    )
    if patterns:
        topics = [t for t in topics if any(fnmatch.fnmatchcase(t, p) for p in patterns)]
        if not topics:
            raise LogError(f"no topic of {log.path} matches {' '.join(patterns)}")
    return topics


@dataclass
class ReplayStats:
    """What a replay published."""

    messages: int = 0
    bundles: int = 0
    ticks: int = 0
    last_time_s: float = 0.0
    interrupted: bool = False


class Replayer:
    """Publish a log's traffic on a Zenoh session.

    Parameters
    ----------
    log : LogContents
        From :func:`sil.logs.reader.read_log`.
    session : zenoh.Session
        Where to publish.
    run_id : str, optional
        Publish under this run id instead of the recorded one.
    topics : sequence of str
        Glob patterns of raw topics to replay (all when empty), e.g. ``uav/1/*``.
    speed : float or None
        Simulated seconds per wall-clock second; ``None`` publishes as fast as possible.
    """

    def __init__(
        self,
        log: LogContents,
        session: zenoh.Session,
        run_id: str | None = None,
        topics: Sequence[str] = (),
        speed: float | None = 1.0,
    ) -> None:
        try:
            spec = RunSpec.from_json(log.metadata["spec"]["json"])
        except (KeyError, TypeError, ValueError) as exc:
            raise LogError(f"{log.path} has no readable run configuration: {exc}") from None
        if run_id is not None:
            spec = RunSpec(**{**json.loads(spec.to_json()), "run_id": run_id})
        self.log, self.session, self.spec, self.speed = log, session, spec, speed
        self.keys = Keys(spec.run_id)
        self.topics = raw_topics(log, topics)
        self.period_ns = round(spec.tuning_object().translational_period_s * 1e9)
        self._publishers: dict[str, zenoh.Publisher] = {}
        self._sequences: dict[str, int] = {}  # per sender key: its last sequence number
        # As the world does: the run's configuration for whoever asks (a recorder) and the
        # world's liveliness token, from now until close().
        self._queryable = session.declare_queryable(
            f"{self.keys.root}/info",
            lambda query: query.reply(f"{self.keys.root}/info", self.spec.to_json().encode()),
        )
        self._world_key, self._report_secret = new_key(), new_key()
        self._roles = ObserverRoles(self._world_key, self._report_secret)
        self._claims = session.declare_queryable(f"{self.keys.root}/claim/**", self._on_claim)
        self._token = session.liveliness().declare_token(self.keys.alive("world"))

    def _on_claim(self, query: zenoh.Query) -> None:
        role = self.keys.relative(str(query.key_expr)).removeprefix("claim/")
        reply = (self._roles.grant(role) if role == "recorder" or role.startswith("observer/")
                 else {"granted": False, "reason": "a replay has no vehicle to fly"})
        query.reply(str(query.key_expr), json.dumps(reply).encode())

    def _header(self, key: str, tick: int, payload: bytes) -> bytes:
        """The attachment of a bundle on ``key``: its tick, the next sequence number of its
        sender, and the world's state tag or a controller's report tag (after zeros: nothing
        flies a replay)."""
        run = self.keys.run_id
        sequence = self._sequences[key] = self._sequences.get(key, 0) + 1
        if key == self.keys.world:
            return pack_header(tick, sequence, tag(self._world_key, "state", run, 0, tick,
                                                   sequence, payload))
        uav = int(key.split("/")[-2])
        return pack_header(tick, sequence, bytes(TAG_SIZE) + tag(
            report_key(self._report_secret, uav), "report", run, uav, tick, sequence, payload))

    def close(self) -> None:
        """Withdraw the queryables and the liveliness token."""
        time.sleep(0.2)  # let the last samples leave before the token goes
        self._token.undeclare()
        self._claims.undeclare()
        self._queryable.undeclare()

    def _publisher(self, key: str) -> zenoh.Publisher:
        publisher = self._publishers.get(key)
        if publisher is None:
            publisher = self._publishers[key] = self.session.declare_publisher(
                key, congestion_control=zenoh.CongestionControl.BLOCK)
        return publisher

    def wait_for_subscriber(self, timeout_s: float, stop: threading.Event) -> bool:
        """Wait until someone subscribes to the world's key (or any controller's)."""
        keys = [self.keys.world] + [self.keys.controller(i) for i in range(1, self.spec.n_uavs + 1)]
        publishers = [self._publisher(key) for key in keys]
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if any(p.matching_status.matching for p in publishers):
                return True
            if stop.wait(0.02):
                return False
        return False

    def serve(
        self,
        stop: threading.Event,
        tap: Callable[[list[tuple[str, int, bytes]]], None] | None = None,
    ) -> ReplayStats:
        """Publish everything (paced) in log order, unless ``stop`` is set.

        ``tap`` also gets every bundle's parts (``sil replay --gcs`` feeds its telemetry so).
        """
        stats = ReplayStats()
        started = time.monotonic()
        first_ns: int | None = None
        for time_ns, bundles in self._ticks():
            if first_ns is None:
                first_ns = time_ns
            if self.speed is not None:
                due = started + (time_ns - first_ns) / 1e9 / self.speed
                delay = due - time.monotonic()
                if delay > 0 and stop.wait(delay):
                    stats.interrupted = True
                    break
            if stop.is_set():
                stats.interrupted = True
                break
            tick = round(time_ns / self.period_ns)
            for key, parts in bundles:
                payload = bundle_payload(parts)
                self._publisher(key).put(payload, attachment=self._header(key, tick, payload))
                if tap is not None:
                    tap(parts)
                stats.bundles += 1
                stats.messages += len(parts)
            stats.ticks += 1
            stats.last_time_s = time_ns / 1e9
        return stats

    def _ticks(self) -> Iterator[tuple[int, list[tuple[str, list[tuple[str, int, bytes]]]]]]:
        """Per log time: the bundles to publish, world first, then each controller's."""
        current: int | None = None
        groups: dict[str, list[tuple[str, int, bytes]]] = {}
        for message in self.log.messages(self.topics):
            if message.log_time_ns != current:
                if groups:
                    yield current, self._ordered(groups)  # type: ignore[misc]
                current, groups = message.log_time_ns, {}
            topic = message.topic.lstrip("/")
            uav, leaf = parse_uav_topic(topic) or (0, "")
            key = self.keys.controller(uav) if leaf in CONTROLLER_LEAVES else self.keys.world
            tick = round(message.log_time_ns / self.period_ns)
            groups.setdefault(key, []).append((topic, tick, message.data))
        if groups:
            yield current, self._ordered(groups)  # type: ignore[misc]

    def _ordered(self, groups: dict[str, list[tuple[str, int, bytes]]]
                 ) -> list[tuple[str, list[tuple[str, int, bytes]]]]:
        world = self.keys.world
        rest = sorted((k for k in groups if k != world), key=lambda k: int(k.split("/")[-2]))
        return [(k, groups[k]) for k in ([world] if world in groups else []) + rest]
