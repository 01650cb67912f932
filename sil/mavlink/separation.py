"""The separation of every pair of vehicles over a flight: warnings, failures, the minimum.

Two distances, from the vehicle (the scenario's plant, :func:`separation_distances`):

- the **collision distance** (:func:`sil.simulation.envelope.collision_distance_m`): two
  vehicles touch when their centres are closer than twice the vehicle's radius, its arm plus a
  rotor: 0.785 m for the scenario's 0.23 m arm;
- the **warning distance**, a pilot's keep-out: the collision distance plus each vehicle's
  position-hold error (:data:`HOLD_ERROR_M`, ArduCopter's on GPS), at least :data:`KEEP_OUT_M`
  (2 m): 0.785 + 2 × 0.5 = 1.79 m for this vehicle, so 2 m.

:class:`SeparationMonitor` is given every live vehicle's position at common instants and says
when a pair comes below either distance (once per approach: again only after the pair has been
farther than the distance plus :data:`HYSTERESIS_M`), and each pair's minimum.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from controller.params import QuadrotorParams
from sil.experiment.scenario import Scenario
from sil.simulation.envelope import collision_distance_m, vehicle_radius_m

__all__ = ["HOLD_ERROR_M", "HYSTERESIS_M", "KEEP_OUT_M", "SeparationDistances",
           "SeparationMonitor", "separation_distances", "vehicle_radius_m"]

#: The smallest warning distance [m]: a pilot's keep-out around another vehicle.
KEEP_OUT_M = 2.0
#: How far a vehicle holding a position may be from it [m] (ArduCopter on GPS: about 0.5 m).
HOLD_ERROR_M = 0.5
#: A pair warned of is warned again only once farther than the distance plus this [m].
HYSTERESIS_M = 0.5

WARNING, FAILURE = "separation_warning", "separation_failure"


@dataclass(frozen=True)
class SeparationDistances:
    """How close two vehicles may come.

    Attributes
    ----------
    warn_m : float
        Below this, a warning (a pilot's keep-out).
    collision_m : float
        Below this, the vehicles touch: twice the vehicle's radius.
    """

    warn_m: float
    collision_m: float


def separation_distances(plant: QuadrotorParams) -> SeparationDistances:
    """The warning and collision distances of vehicles like ``plant``."""
    collision = collision_distance_m(plant)
    return SeparationDistances(max(KEEP_OUT_M, collision + 2.0 * HOLD_ERROR_M), collision)


_DEFAULT = separation_distances(QuadrotorParams())


class SeparationMonitor:
    """The separation of every pair of ``n_uavs`` vehicles, observed at common instants.

    Parameters
    ----------
    n_uavs : int
        UAVs ``1..n_uavs``.
    warn_m : float
        A pair closer than this is warned of (``separation_warning``).
    collision_m : float
        A pair closer than this has collided (``separation_failure``; the verdict fails).
    hysteresis_m : float
        A pair is warned of again only after it has been farther than the distance plus this.
    """

    def __init__(self, n_uavs: int, warn_m: float = _DEFAULT.warn_m,
                 collision_m: float = _DEFAULT.collision_m,
                 hysteresis_m: float = HYSTERESIS_M) -> None:
        if n_uavs < 1 or not 0.0 < collision_m < warn_m or not hysteresis_m >= 0.0:
            raise ValueError(f"a separation monitor needs UAVs and 0 < collision < warning "
                             f"distance, got {n_uavs}, {collision_m}, {warn_m}")
        self.n_uavs, self.warn_m, self.collision_m = n_uavs, warn_m, collision_m
        self.hysteresis_m = hysteresis_m
        self._minimum: dict[tuple[int, int], tuple[float, float]] = {}
        self._below: dict[tuple[str, int, int], bool] = {}  # (kind, i, j) -> in a burst

    @classmethod
    def for_scenario(cls, scenario: Scenario, n_uavs: int) -> SeparationMonitor:
        """The monitor for ``n_uavs`` vehicles like ``scenario``'s plant."""
        distances = separation_distances(scenario.plant)
        return cls(n_uavs, distances.warn_m, distances.collision_m)

    def observe(self, wall_s: float, positions: Mapping[int, np.ndarray]
                ) -> list[tuple[str, str]]:
        """Take every live UAV's position at one instant.

        Parameters
        ----------
        wall_s : float
            The instant [s] (one clock for every UAV).
        positions : mapping of int to ndarray of shape (3,)
            UAV to its position in one frame [m]; a UAV absent or not finite is not observed.

        Returns
        -------
        list of (str, str)
            ``(kind, text)`` for each pair that has just come below a distance:
            ``separation_warning`` (the warning distance) or ``separation_failure`` (the
            collision distance).

        Raises
        ------
        ValueError
            A UAV that is not ``1..n_uavs``.
        """
        live = {}
        for uav, position in positions.items():
            if not 1 <= uav <= self.n_uavs:
                raise ValueError(f"UAV {uav} is not one of 1..{self.n_uavs}")
            point = np.asarray(position, dtype=float)
            if point.shape == (3,) and np.all(np.isfinite(point)):
                live[uav] = point
        events = []
        uavs = sorted(live)
        for n, i in enumerate(uavs):
            for j in uavs[n + 1:]:
                distance = float(np.linalg.norm(live[i] - live[j]))
                if (i, j) not in self._minimum or distance < self._minimum[(i, j)][0]:
                    self._minimum[(i, j)] = (distance, wall_s)
                for kind, limit, what in ((WARNING, self.warn_m, "warning distance"),
                                          (FAILURE, self.collision_m, "collision distance")):
                    key = (kind, i, j)
                    if distance < limit and not self._below.get(key, False):
                        self._below[key] = True
                        events.append((kind, f"UAV {i} and UAV {j} {distance:.2f} m apart at "
                                             f"{wall_s:.1f} s: below the {limit:.2f} m {what}"))
                    elif distance > limit + self.hysteresis_m:
                        self._below[key] = False
        return events

    def minimum(self) -> dict[tuple[int, int], tuple[float, float]]:
        """Each pair ``(i, j)``, ``i < j``, observed together: its closest distance [m] and
        when [s]."""
        return dict(sorted(self._minimum.items()))

    def verdict(self) -> tuple[bool, str]:
        """Whether no pair came below the collision distance, and every pair's minimum
        (``closest: 1-2 4.98 m, 1-3 4.97 m, 2-3 5.01 m``, then the pairs below a distance)."""
        minimum = self.minimum()
        if not minimum:
            return True, "closest: no two UAVs observed together"
        text = "closest: " + ", ".join(f"{i}-{j} {d:.2f} m" for (i, j), (d, _) in minimum.items())
        collided = [f"{i}-{j}" for (i, j), (d, _) in minimum.items() if d < self.collision_m]
        warned = [f"{i}-{j}" for (i, j), (d, _) in minimum.items()
                  if self.collision_m <= d < self.warn_m]
        if warned:
            text += f"; below the {self.warn_m:.2f} m warning distance: {', '.join(warned)}"
        if collided:
            text += f"; below the {self.collision_m:.2f} m collision distance: " \
                    f"{', '.join(collided)}"
        return not collided, text
