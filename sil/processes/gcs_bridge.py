"""A run's traffic as MAVLink telemetry for ground stations (``sil run/replay --gcs``).

:class:`GcsBridge` consumes a run's topics — the world's states and each controller's
SET_ATTITUDE_TARGET — from Zenoh bundles (live or replayed) or straight from the in-process run,
and hands each complete tick to :class:`bridge.gcs.GcsTelemetry`.
"""

from __future__ import annotations

import threading
from collections.abc import Iterable

import numpy as np
import zenoh

from bridge.gcs import GcsTelemetry
from sil.wire.admission import Receiver
from sil.wire.authentication import ObserverGrant
from sil.wire.messages import MavlinkFrame
from sil.wire.protocol import decode_state, decode_state_batch
from sil.wire.topics import parse_uav_topic
from sil.wire.transport import Keys, unpack_header

__all__ = ["GcsBridge"]



class GcsBridge:
    """Feed a run's parts to GCS telemetry, one call per complete tick of states.

    Parameters
    ----------
    telemetry : GcsTelemetry
    n_uavs : int
    """

    def __init__(self, telemetry: GcsTelemetry, n_uavs: int) -> None:
        self.telemetry, self.n_uavs = telemetry, n_uavs
        self.rejected = 0  # bundles dropped: their tag did not check
        self._targets: list[bytes | None] = [None] * n_uavs
        self._pending: dict[int, tuple[float, np.ndarray, list[bool], set[int]]] = {}
        self._lock = threading.Lock()
        self._subscribers: list[zenoh.Subscriber] = []

    def feed(self, parts: Iterable[tuple[str, int, bytes]]) -> None:
        """Take ``(topic, tick, payload)`` parts; telemetry goes out when a tick is complete."""
        with self._lock:
            for topic, _, payload in parts:
                if topic == "states":
                    k, time_s, states, failsafe, _ = decode_state_batch(payload)
                    self.telemetry.send(k, time_s, states, list(failsafe), self._targets)
                    continue
                uav, leaf = parse_uav_topic(topic) or (0, "")
                if leaf == "attitude_target":
                    if 1 <= uav <= self.n_uavs:
                        self._targets[uav - 1] = bytes(MavlinkFrame.FromString(payload).frame)
                elif leaf == "state":
                    self._collect(payload)

    def _collect(self, payload: bytes) -> None:
        tick, time_s, uav, state, failsafe, _ = decode_state(payload)
        if not 1 <= uav <= self.n_uavs:
            return
        entry = self._pending.setdefault(
            tick, (time_s, np.zeros((self.n_uavs, 12)), [False] * self.n_uavs, set())
        )
        entry[1][uav - 1], entry[2][uav - 1] = state, failsafe
        entry[3].add(uav)
        if len(entry[3]) == self.n_uavs:
            del self._pending[tick]
            self.telemetry.send(tick, entry[0], entry[1], entry[2], self._targets)
        for old in [k for k in self._pending if k < tick - 8]:
            del self._pending[old]  # a UAV's state that never came (filtered out, lost)

    def subscribe(self, session: zenoh.Session, keys: Keys, grant: ObserverGrant) -> None:
        """Follow the run ``keys`` on ``session`` (the world's and the controllers' bundles
        that :mod:`sil.wire.admission` admits under ``grant``'s keys; the rest is counted in
        :attr:`rejected`)."""

        receiver = Receiver(keys.run_id, self.n_uavs, grant.world_key, grant.report_key)

        def on_bundle(sample: zenoh.Sample) -> None:
            tick, sequence, tags = unpack_header(bytes(sample.attachment) if sample.attachment
                                                 else None)
            found = receiver.admit(keys.relative(str(sample.key_expr)), tick, sequence, tags,
                                   bytes(sample.payload))
            if isinstance(found, str):  # not admitted (sil.wire.admission)
                self.rejected += 1
                return
            self.feed(found.parts)

        self._subscribers = [
            session.declare_subscriber(keys.world, on_bundle),
            session.declare_subscriber(keys.all_controllers, on_bundle),
        ]

    def close(self) -> None:
        """Stop following and close the links."""
        for subscriber in self._subscribers:
            subscriber.undeclare()
        self._subscribers = []
        self.telemetry.close()
