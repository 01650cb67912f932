"""ArduCopter's flight-mode numbers: the ``custom_mode`` of its HEARTBEAT, SET_MODE and
MAV_CMD_DO_SET_MODE (ArduCopter's ``mode.h``, ``Mode::Number``).

Defined once, here on the floor of the imports, for every side that speaks them: our MAVLink
vehicles (:mod:`bridge.vehicle_links`), the rules they fly by (:mod:`sil.simulation.autopilot`,
:mod:`sil.simulation.world_core`) and the pilot of a real or simulated ArduCopter
(:mod:`sil.mavlink.pilot`).
"""

from __future__ import annotations

from typing import Final

__all__ = ["GUIDED", "GUIDED_MODES", "GUIDED_NOGPS", "LAND", "STABILIZE"]

#: Manual, self-levelling: what a vehicle boots in.
STABILIZE: Final = 0
#: Flown by a companion computer (position, velocity or attitude targets).
GUIDED: Final = 4
#: Automatic landing: level, descending at ``LAND_SPEED``; disarms once landed.
LAND: Final = 9
#: GUIDED without a position estimate: attitude targets only (what ``sil fly`` sets).
GUIDED_NOGPS: Final = 20
#: The modes in which ArduCopter accepts SET_ATTITUDE_TARGET.
GUIDED_MODES: Final = (GUIDED, GUIDED_NOGPS)
