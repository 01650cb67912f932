"""Local offsets between points on Earth, as ArduPilot computes them (flat earth).

ArduPilot places a vehicle's local NED frame at its EKF origin and converts between that frame
and latitude / longitude with a flat-earth approximation (``Location::get_distance_NE``,
``Location::offset``): one 1e-7 degree of latitude is ``LOCATION_SCALING_FACTOR`` metres, one of
longitude that times ``cos(latitude)``.  Using the same approximation, a position computed from
an EKF origin and LOCAL_POSITION_NED lands where the autopilot itself thinks it is (the error of
the approximation itself is below 1 mm per 100 m at these distances).
"""

from __future__ import annotations

import math

__all__ = ["LOCATION_SCALING_FACTOR", "displaced", "north_east_offset"]

#: Metres per 1e-7 degree of latitude (ArduPilot's ``LOCATION_SCALING_FACTOR``, R = 6378100 m).
LOCATION_SCALING_FACTOR = 0.011131884502145034
_METRES_PER_DEGREE = LOCATION_SCALING_FACTOR * 1e7


def _longitude_scale(lat_deg: float) -> float:
    return max(math.cos(math.radians(lat_deg)), 0.01)


def north_east_offset(lat0_deg: float, lon0_deg: float, lat_deg: float,
                      lon_deg: float) -> tuple[float, float]:
    """``(north, east)`` [m] of the point ``lat, lon`` from ``lat0, lon0``."""
    d_lon = (lon_deg - lon0_deg + 180.0) % 360.0 - 180.0
    north = (lat_deg - lat0_deg) * _METRES_PER_DEGREE
    east = d_lon * _METRES_PER_DEGREE * _longitude_scale(0.5 * (lat0_deg + lat_deg))
    return north, east


def displaced(lat_deg: float, lon_deg: float, north_m: float,
              east_m: float) -> tuple[float, float]:
    """Latitude and longitude [deg] of the point ``north_m``, ``east_m`` from ``lat, lon``
    (the inverse of :func:`north_east_offset`)."""
    lat = lat_deg + north_m / _METRES_PER_DEGREE
    lon = lon_deg + east_m / (_METRES_PER_DEGREE * _longitude_scale(0.5 * (lat_deg + lat)))
    return lat, (lon + 180.0) % 360.0 - 180.0
