"""What UAV ``i``'s controller knows of itself and of its neighbours: its own sensors' reading
and the states its neighbours' messages carry, through the links between vehicles.

Definition
----------
At tick ``k`` the controller of UAV ``i`` holds, of each UAV ``j`` among its sources (itself and
its neighbours of eq. 8):

- ``j = i``: its own state as its sensors measure it, ``x_i + b + sigma n``
  (:class:`~sil.experiment.uncertainty.sensor_noise.SensorNoise` of UAV ``i``'s stream);
- ``j != i``: what the link ``i <- j`` holds at ``k``
  (:class:`~sil.experiment.uncertainty.link.NeighbourLink`, delayed and lossy) of the states
  ``j`` sends, each ``j``'s own measurement (``j``'s stream: every receiver of ``j`` sees the
  same noisy state, the one ``j``'s estimator broadcast), or nothing before the first arrives.

A neighbour of which nothing is held counts as absent for eq. (8), as a crashed one does.  With
the scenario's uncertainty none, every state is the true one (:attr:`Perception.is_identity`,
the fast path a flight without uncertainty takes, bit for bit as before).  Each model draws
from its own stream once per tick, so the in-process and the distributed run perceive alike.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

import numpy as np

from sil.experiment.uncertainty.spec import UncertaintySpec

__all__ = ["Perception"]


class Perception:
    """UAV ``uav``'s view of its sources.

    Parameters
    ----------
    uav : int
        1-based UAV id.
    sources : sequence of int
        The UAVs whose states it needs (itself and its neighbours), 1-based.
    spec : UncertaintySpec
        The flight's uncertainty (its noise and link models are used).
    """

    def __init__(self, uav: int, sources: Sequence[int], spec: UncertaintySpec) -> None:
        self.uav = uav
        self._sensors = {j: spec.sensor(j) for j in sources}
        self._links = {j: spec.neighbour_link(uav, j) for j in sources if j != uav}
        #: Whether every state is perceived as it is (no noise, ideal links).
        self.is_identity = spec.noise.is_zero and spec.link.is_ideal

    def perceive(self, tick: int,
                 states: Mapping[int, np.ndarray]) -> dict[int, np.ndarray | None]:
        """What the controller holds at ``tick`` of each UAV of ``states`` (true states, 1-based
        keys): a state, or ``None`` for a neighbour of which nothing has arrived yet."""
        held: dict[int, np.ndarray | None] = {}
        for j, state in states.items():
            sensor = self._sensors.get(j)
            seen = sensor.measure(state) if sensor is not None else state
            link = self._links.get(j)
            held[j] = link.deliver(tick, seen) if link is not None else seen
        return held
