"""Take-off and landing paths, flown as a pilot flies them, as references for the TS.

Take-off: from where the vehicle rests, climb vertically to a safe altitude (``safe_height_m``
above the ground, or the start point's height if higher), then go to the start point
horizontally, then vertically to its height — at bounded speeds, as a ramped reference the TS
tracks (it sees the ramp over its horizon).  A vehicle already below its start point (within
``_COLUMN_M``) climbs straight to it.

Landing: from where the scenario left the vehicle, descend vertically at a bounded speed (never
above the scenario's speed limit) to ``flare_height_m`` above the ground; the autopilot's landing
(ArduCopter's LAND mode) does the rest.

A path is a :class:`controller.trajectory.Trajectory` starting at ``t = 0`` (after the motors
have spooled up) that ends holding its last point; :func:`path` builds it from waypoints.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from controller.trajectory import PiecewiseLinear, Trajectory

__all__ = ["FlightPath", "landing_path", "path", "takeoff_path"]

_COLUMN_M = 0.3  # a start point this close horizontally is straight above


@dataclass(frozen=True)
class FlightPath:
    """A path and how long it takes to fly it.

    Attributes
    ----------
    trajectory : Trajectory
        The vehicle's own reference (ENU, scenario frame).
    duration_s : float
        When it reaches its last point.
    end_m : ndarray of shape (3,)
    """

    trajectory: Trajectory
    duration_s: float
    end_m: np.ndarray


def path(waypoints: Sequence[np.ndarray], speeds_m_s: Sequence[float],
         start_s: float = 0.0) -> FlightPath:
    """Straight legs between ``waypoints`` at ``speeds_m_s`` (one per leg), holding the first
    point until ``start_s`` and the last one after."""
    points = [np.asarray(p, dtype=float) for p in waypoints]
    rows: list[list[list[float]]] = [[[0.0, float(v), 0.0]] for v in points[0]]
    t = start_s
    for a, b, speed in zip(points[:-1], points[1:], speeds_m_s, strict=True):
        length = float(np.linalg.norm(b - a))
        if length < 1e-9:
            continue
        duration = length / speed
        for axis in range(3):
            if t > rows[axis][-1][0]:
                rows[axis].append([t, float(a[axis]), float(b[axis] - a[axis]) / duration])
            else:  # a leg at t = 0: it replaces the initial hold
                rows[axis][-1] = [t, float(a[axis]), float(b[axis] - a[axis]) / duration]
        t += duration
    for axis in range(3):
        rows[axis].append([t + 1e-6 if t <= rows[axis][-1][0] else t, float(points[-1][axis]),
                           0.0])
    axes = [PiecewiseLinear.from_rows(r) for r in rows]
    return FlightPath(Trajectory(*axes), t, points[-1])


def takeoff_path(rest_m: np.ndarray, start_m: np.ndarray, safe_height_m: float,
                 climb_m_s: float, transfer_m_s: float, start_s: float = 0.0) -> FlightPath:
    """From ``rest_m`` on the ground to ``start_m``: vertical climb first, then the transfer."""
    rest, start = np.asarray(rest_m, dtype=float), np.asarray(start_m, dtype=float)
    if np.linalg.norm(start[:2] - rest[:2]) < _COLUMN_M:
        return path([rest, start], [climb_m_s], start_s)
    safe = max(float(start[2]), float(rest[2]) + safe_height_m)
    above_rest = np.array([rest[0], rest[1], safe])
    above_start = np.array([start[0], start[1], safe])
    return path([rest, above_rest, above_start, start],
                [climb_m_s, transfer_m_s, climb_m_s], start_s)


def landing_path(position_m: np.ndarray, ground_z_m: float, flare_height_m: float,
                 descent_m_s: float) -> FlightPath:
    """From ``position_m`` straight down to ``flare_height_m`` above the ground."""
    top = np.asarray(position_m, dtype=float)
    bottom = np.array([top[0], top[1], min(float(top[2]), ground_z_m + flare_height_m)])
    return path([top, bottom], [descent_m_s])
