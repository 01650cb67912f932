"""A run seen from MAVLink: the ground-station stream of a run, the pilot that flies one
external MAVLink vehicle (an autopilot's SITL, or ``sil world --mavlink``), and ``sil fly``."""
