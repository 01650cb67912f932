"""What a plant FMU's disturbance inputs carry: the scenario's disturbances and the contact.

The FMU's ``dist_roll, dist_pitch, dist_yaw, dist_x, dist_y, dist_z`` (per unit mass and
inertia) are the sum of every external load on the vehicle.  Both physics of our vehicles load
them here: a world's fleet (:mod:`sil.simulation.fleet`, ``sil run`` and ``sil world``) and
ArduPilot SITL's JSON physics (:mod:`sil.processes.json_physics`).  They differ in one rule,
:attr:`ExternalLoads.disturbed_on_ground`:

- a world's vehicles meet the scenario's disturbances from ``t = 0`` wherever they are, the
  ground's contact (:class:`~sil.simulation.ground.Ground`) added while they touch it;
- a SITL vehicle's disturbances start with its take-off: while the ground pushes it, the
  contact alone.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from sil.simulation.ground import Ground

__all__ = ["ExternalLoads"]


@dataclass(frozen=True)
class ExternalLoads:
    """The disturbance inputs of a vehicle's plant FMU.

    Attributes
    ----------
    ground : Ground
        The contact at ``z = 0``.
    disturbed_on_ground : bool
        ``True``: the scenario's disturbance acts on a vehicle the ground holds too (added to the
        contact); ``False``: while the ground pushes, the contact alone.
    """

    ground: Ground
    disturbed_on_ground: bool = True

    def touching(self, states: np.ndarray) -> np.ndarray:
        """Whether each state (shape (..., 12), ENU) is within the ground's reach: below the
        spring's rest depth (higher, the contact is zero and is not computed)."""
        return np.asarray(states)[..., 2] < self.ground.rest_depth_m

    def inputs(self, state: np.ndarray | Sequence[float],
               disturbance: np.ndarray | Callable[[], np.ndarray]) -> tuple[np.ndarray, bool]:
        """The disturbance inputs for one vehicle in ``state``.

        Parameters
        ----------
        state : array of shape (12,)
            The vehicle's state (ENU).
        disturbance : ndarray of shape (6,) or callable
            The scenario's disturbance now, ``[dist_roll, ..., dist_z]``, or ``disturbance()``
            giving it, called only when it acts (a SITL vehicle's clock starts at its first
            call).

        Returns
        -------
        inputs : ndarray of shape (6,)
            ``[dist_roll, dist_pitch, dist_yaw, dist_x, dist_y, dist_z]``.
        on_ground : bool
            Whether the ground pushes the vehicle.
        """
        acting = disturbance if callable(disturbance) else lambda: disturbance
        if not state[2] < self.ground.rest_depth_m:
            return acting(), False
        contact = self.ground.contact(np.asarray(state))
        on_ground = bool(contact[5] > 0.0)
        if self.disturbed_on_ground:
            return acting() + contact, on_ground
        if on_ground:
            return contact, True
        return acting(), False
