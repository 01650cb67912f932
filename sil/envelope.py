"""The envelope in which the plant model is trusted; a run stops cleanly outside it."""

from __future__ import annotations

import math

import numpy as np

from controller.types import ANGLES, POSITION

__all__ = [
    "POSITION_ENVELOPE_M",
    "TILT_ENVELOPE_RAD",
    "TRACKING_ENVELOPE_M",
    "state_out_of_bounds",
]

#: Tilt beyond which a run is stopped: the model's Euler angles are singular at pi/2.
TILT_ENVELOPE_RAD = 0.5 * math.pi * 0.98
POSITION_ENVELOPE_M = 1000.0
#: Distance from its reference at which a vehicle is considered to have diverged.
TRACKING_ENVELOPE_M = 50.0


def state_out_of_bounds(state: np.ndarray, reference_m: np.ndarray | None = None) -> str:
    """A reason when a state has left the envelope the model is valid in, else ``""``.

    With ``reference_m`` a vehicle more than :data:`TRACKING_ENVELOPE_M` from its reference has
    diverged (the run stops rather than fly on meaninglessly).
    """
    if not np.all(np.isfinite(state)):
        return "non-finite state"
    tilt = np.max(np.abs(state[ANGLES][:2]))
    if tilt > TILT_ENVELOPE_RAD:
        return f"tilt {tilt:.2f} rad beyond {TILT_ENVELOPE_RAD:.2f} rad"
    if np.max(np.abs(state[POSITION])) > POSITION_ENVELOPE_M:
        return f"position beyond {POSITION_ENVELOPE_M:.0f} m"
    if reference_m is not None:
        error = float(np.linalg.norm(state[POSITION] - reference_m))
        if error > TRACKING_ENVELOPE_M:
            return f"diverged: {error:.1f} m from its reference (> {TRACKING_ENVELOPE_M:.0f} m)"
    return ""


