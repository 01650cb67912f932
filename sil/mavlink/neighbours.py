"""A pilot's formation over Zenoh: its own bundles out, its neighbours' positions in.

The pilot of UAV ``i`` publishes every bundle (its state, diagnostics, events) on
``uav/<i>/tick`` (which ``sil fly`` logs) and hears every other pilot's there.  The consensus of
the paper couples UAV ``i`` to each neighbour ``j`` in ``N_i`` through ``p_j``: the position
last heard from ``j``'s pilot, while it is fresh.  A neighbour not heard for :data:`STALE_S`
(and every neighbour in take-off and landing) is put where the formation puts it relative to
UAV ``i`` (``p_j = p_i - d_i + d_j``, the reference offsets ``d``): no consensus force, so one
vehicle's fault does not pull the others.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Callable, Iterable, Sequence

import numpy as np
import zenoh

from sil.wire.messages import VehicleState
from sil.wire.protocol import bundle_payload, split_bundle
from sil.wire.transport import Keys

__all__ = ["STALE_S", "Neighbours"]

#: A neighbour not heard for this long [s] is taken as in formation.
STALE_S = 1.0


class Neighbours:
    """UAV ``uav``'s bundles out and its neighbours' positions in, over ``session``.

    Parameters
    ----------
    uav : int
        ``i``, 1-based.
    session : zenoh.Session
        Connected to ``sil fly``'s hub.
    keys : Keys
        The run's keys.
    offsets : sequence of numpy.ndarray
        The formation's reference offsets ``d_j`` of UAVs ``1..N`` (index ``j - 1``).
    clock : callable, optional
        When a state is heard and read [s] (monotonic).
    """

    def __init__(self, uav: int, session: zenoh.Session, keys: Keys,
                 offsets: Sequence[np.ndarray], clock: Callable[[], float] = time.monotonic
                 ) -> None:
        self.uav, self.offsets, self.clock = uav, list(offsets), clock
        self._heard: dict[int, tuple[np.ndarray, float]] = {}
        self._lock = threading.Lock()
        self._publisher = session.declare_publisher(keys.controller(uav))
        self._subscriber = session.declare_subscriber(keys.all_controllers, self._on_sample)

    def publish(self, parts: Iterable[tuple[str, int, bytes]]) -> None:
        """Put one bundle of ``(topic, tick, payload)`` parts on this UAV's key."""
        self._publisher.put(bundle_payload(parts))

    def hear(self, bundle: bytes) -> None:
        """Take the finite positions of other UAVs' states in ``bundle`` (anything else, and
        anything malformed, is ignored)."""
        try:
            parts = split_bundle(bundle)
        except Exception:  # not a bundle: ignored
            return
        for topic, _, payload in parts:
            if topic.endswith("/state"):
                try:
                    message = VehicleState.FromString(payload)
                except Exception:
                    continue
                position = np.array([message.x, message.y, message.z])
                if message.uav != self.uav and np.all(np.isfinite(position)):
                    with self._lock:
                        self._heard[int(message.uav)] = (position, self.clock())

    def states(self, sources: Iterable[int], state: np.ndarray,
               in_formation: bool) -> dict[int, np.ndarray]:
        """The states a controller core reads: UAV ``i``'s own, and each neighbour's.

        Parameters
        ----------
        sources : iterable of int
            The UAVs the core reads (``i`` among them).
        state : numpy.ndarray, shape (12,)
            UAV ``i``'s state, in the scenario frame.
        in_formation : bool
            Put every neighbour where the formation puts it (take-off, landing), heard or not.

        Returns
        -------
        dict of int to numpy.ndarray
            ``j`` to ``[p_j, 0, ..., 0]`` (12 values), and ``i`` to ``state``.
        """
        now = self.clock()
        with self._lock:
            heard = dict(self._heard)
        own = self.offsets[self.uav - 1]
        states = {}
        for j in sources:
            position = state[:3] - own + self.offsets[j - 1]
            if not in_formation and j in heard and now - heard[j][1] < STALE_S:
                position = heard[j][0]
            states[j] = np.concatenate([position, np.zeros(9)])
        states[self.uav] = state
        return states

    def close(self) -> None:
        """Undeclare the subscriber and the publisher."""
        self._subscriber.undeclare()
        self._publisher.undeclare()

    def _on_sample(self, sample: zenoh.Sample) -> None:
        self.hear(bytes(sample.payload))
