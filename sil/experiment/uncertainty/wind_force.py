"""The force of the wind on a vehicle: the part of its aerodynamic drag the wind causes.

Definition
----------
A quadrotor's body drag is ``D(u) = 1/2 rho C_D A |u| u`` [N] for the air's velocity ``u``
relative to the vehicle, isotropic (one drag area ``C_D A`` on every axis) and in the world
frame.  The paper's plant (eq. 1) has no drag: it flies as if ``D = 0`` in still air.  The
wind ``W`` [m/s] (:mod:`.dryden`) adds, on a vehicle moving at ``v``::

    F_W = D(W - v) - D(-v) = 1/2 rho C_D A (|W - v| (W - v) + |v| v)

the drag in the moving air less the drag in still air, which the plant leaves out.  It enters
the plant FMU's disturbance inputs as the acceleration ``F_W / m`` [m/s^2] (``dist_x, dist_y,
dist_z``, world ENU), ``m`` the UAV's true mass (:mod:`.mismatch`).  Why this form: it is zero
in calm air, so a flight without wind stays bit for bit the paper's plant; for a vehicle
holding position it is the full drag of the wind, ``D(W)``; and it is continuous in ``W``, so a
light wind changes a flight a little (adding the full ``D(W - v)`` only when a wind is declared
would also add the vehicle's own drag, a jump at ``W = 0+``).

Constants: ``rho = 1.225 kg/m^3`` (ISA, sea level) and, by default, ``C_D A = 0.02 m^2`` — a
small quadrotor's frontal area (about 0.02 m^2 for the paper's 0.65 kg vehicle, arms and body)
with ``C_D`` about 1, the order of the drag areas measured for 0.5-1.5 kg quadrotors (0.01-0.05
m^2).  ``[uncertainty.wind] drag_area_m2`` changes it.  A 5 m/s wind then pushes a hovering
vehicle with 0.31 N, 0.47 m/s^2 on 0.65 kg.
"""

from __future__ import annotations

import numpy as np

__all__ = ["AIR_DENSITY_KG_M3", "DEFAULT_DRAG_AREA_M2", "MAX_DRAG_AREA_M2", "wind_acceleration"]

#: Air density [kg/m^3]: the ISA at sea level.
AIR_DENSITY_KG_M3 = 1.225
#: The default ``C_D A`` [m^2].
DEFAULT_DRAG_AREA_M2 = 0.02
#: The largest ``C_D A`` a table may give [m^2] (a 10 m^2 quadrotor is not one).
MAX_DRAG_AREA_M2 = 10.0


def wind_acceleration(wind_m_s: np.ndarray, velocity_m_s: np.ndarray, mass_kg: float,
                      drag_area_m2: float = DEFAULT_DRAG_AREA_M2) -> np.ndarray:
    """``F_W / m`` [m/s^2, world ENU] of the wind ``wind_m_s`` on a vehicle moving at
    ``velocity_m_s`` (both shape (3,), world ENU).

    Parameters
    ----------
    wind_m_s, velocity_m_s : ndarray of shape (3,)
    mass_kg : float
        The vehicle's true mass ``m`` (> 0).
    drag_area_m2 : float
        ``C_D A`` (>= 0).

    Returns
    -------
    ndarray of shape (3,)
        ``rho C_D A (|W - v| (W - v) + |v| v) / (2 m)``; zero when ``W = 0``.
    """
    air = np.asarray(wind_m_s, dtype=float) - velocity_m_s
    own = np.asarray(velocity_m_s, dtype=float)
    k = 0.5 * AIR_DENSITY_KG_M3 * drag_area_m2 / mass_kg
    return k * (np.linalg.norm(air) * air + np.linalg.norm(own) * own)
