"""One frame for vehicles with different homes: the scenario's, anchored at UAV 1.

Each vehicle reports its position in its own local frame (LOCAL_POSITION_NED), whose origin is
its EKF origin (GPS_GLOBAL_ORIGIN: where it booted, or was told).  Vehicles started at different
``--home`` positions have different origins, so their local positions cannot be compared.  The
pilots place them in the scenario's frame instead:

- the **anchor** is the point on Earth of the scenario frame's origin at ground level.  UAV 1's
  pilot chooses it before take-off so that its resting vehicle is at its start point's ``x, y``
  (ENU), on the ground: ``anchor = origin_1 + rest_1 - start_1`` (flat earth,
  :mod:`bridge.geodetic`), and serves it to the other pilots;
- every vehicle's position in the scenario frame is then its local position plus the offset of
  its own origin from the anchor, minus ``altitude_offset_m`` (the scenario's ``z = 0`` is flown
  that high above the anchor's ground, so that a scenario starting at 0.1 m does not begin with
  a hover in ground effect).

Vehicles started at their start points (``sil sitl``'s default) take off vertically; vehicles
started at one place (``sil sitl --spread same``) are carried to their start points by the
take-off (:mod:`sil.mavlink.flight_plan`).
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass

import numpy as np

from bridge.gcs import Home
from bridge.geodetic import north_east_offset

__all__ = ["FrameError", "ScenarioFrame"]


class FrameError(ValueError):
    """An anchor that is not a place on Earth (a malformed or hostile reply)."""


@dataclass(frozen=True)
class ScenarioFrame:
    """The scenario's frame on Earth.

    Attributes
    ----------
    anchor : Home
        The scenario frame's origin, at ground level.
    altitude_offset_m : float
        How high above the anchor's ground the scenario's ``z = 0`` is flown [m].
    """

    anchor: Home
    altitude_offset_m: float = 0.0

    @classmethod
    def anchored(cls, origin: Home, rest_enu_m: np.ndarray, start_m: np.ndarray,
                 altitude_offset_m: float) -> ScenarioFrame:
        """The frame that puts a vehicle resting at ``rest_enu_m`` (local ENU, from its EKF
        ``origin``) at its start point's ``x, y``, on the ground."""
        east, north, up = (float(v) for v in rest_enu_m)
        anchor = origin.moved(north - float(start_m[1]), east - float(start_m[0]), up)
        return cls(anchor, altitude_offset_m)

    def origin_offset(self, origin: Home) -> np.ndarray:
        """Where a vehicle's EKF ``origin`` is in the scenario frame (ENU) [m]: add it to the
        vehicle's local position."""
        north, east = north_east_offset(self.anchor.lat_deg, self.anchor.lon_deg,
                                        origin.lat_deg, origin.lon_deg)
        return np.array([east, north, origin.alt_m - self.anchor.alt_m - self.altitude_offset_m])

    def to_json(self) -> bytes:
        """The frame as UAV 1's pilot serves it."""
        return json.dumps({"lat_deg": self.anchor.lat_deg, "lon_deg": self.anchor.lon_deg,
                           "alt_m": self.anchor.alt_m,
                           "altitude_offset_m": self.altitude_offset_m}).encode()

    @classmethod
    def from_json(cls, data: bytes) -> ScenarioFrame:
        """The frame served by UAV 1's pilot.

        Raises
        ------
        FrameError
            Not a frame, or not on Earth.
        """
        try:
            raw = json.loads(data)
            lat, lon, alt, offset = (float(raw[k]) for k in ("lat_deg", "lon_deg", "alt_m",
                                                             "altitude_offset_m"))
        except (ValueError, TypeError, KeyError) as exc:
            raise FrameError(f"not a scenario frame: {exc}") from None
        if not (-90.0 < lat < 90.0 and -180.0 <= lon <= 180.0 and all(
                math.isfinite(v) and abs(v) < 1e5 for v in (alt, offset))):
            raise FrameError("the scenario frame's anchor is not on Earth")
        return cls(Home(lat, lon, alt), offset)
