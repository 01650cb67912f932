"""What the autopilots' motors did: the log of ``sil world --autopilot-physics ardupilot``.

Per UAV, over its flight (from its take-off to its first touchdown after it, on its own SITL
clock): the peak FMU inputs ``|U1..U4|`` (:mod:`fmu.motors` turned the PWM into them), the
peak PWM of each motor, the fastest rotor, the peak speed and roll/pitch rate; over the whole
log: the frames stepped, lost, repeated, and SITL restarts.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from sil.logs.reader import LogContents
from sil.run.messages import MotorOutputs, VehicleInputs

__all__ = ["motor_summary"]


def motor_summary(log: LogContents, period_s: float) -> list[dict[str, Any]]:
    """One row per UAV with ``uav/<i>/motors`` in ``log`` (empty for other logs); ``period_s``
    is the log's tick (times are log times: tick x period).

    Returns
    -------
    list of dict
        ``uav``, ``takeoff_s`` and ``touchdown_s`` (``nan`` when it never took off or never
        came down), ``flight_s``, ``peak_thrust_n``, ``peak_u2_u3_n``, ``peak_u4_nm``,
        ``peak_pwm_us`` (per motor), ``peak_rotor_speed_rad_s``, ``peak_speed_m_s`` (per axis,
        the largest), ``peak_rate_rad_s`` (roll/pitch), ``frames``, ``frames_lost``,
        ``frames_duplicate``, ``resets``, ``frame_rate_hz``.
    """
    rows = []
    for uav in range(1, log.n_uavs + 1):
        motors = [MotorOutputs.FromString(m.data) for m in log.messages([f"uav/{uav}/motors"])]
        if not motors:
            continue
        inputs = {m.tick: m for m in (VehicleInputs.FromString(x.data)
                                      for x in log.messages([f"uav/{uav}/inputs"]))}
        period = period_s
        first = next((k for k, m in enumerate(motors) if not m.on_ground), None)
        last = len(motors)
        if first is not None:
            last = next((k for k in range(first, len(motors)) if motors[k].on_ground), last)
        flying = motors[first:last] if first is not None else []
        peaks = [inputs[m.tick] for m in flying if m.tick in inputs]
        end = motors[-1]
        rows.append({
            "uav": uav,
            "takeoff_s": motors[first].tick * period if first is not None else math.nan,
            "touchdown_s": (motors[last].tick * period if first is not None
                            and last < len(motors) else math.nan),
            "flight_s": len(flying) * period,
            "peak_thrust_n": max((p.peak_thrust_n for p in peaks), default=0.0),
            "peak_u2_u3_n": max((max(p.peak_u2, p.peak_u3) for p in peaks), default=0.0),
            "peak_u4_nm": max((p.peak_u4 for p in peaks), default=0.0),
            "peak_pwm_us": (np.max([list(m.peak_pwm_us) for m in flying], axis=0).tolist()
                            if flying else [0, 0, 0, 0]),
            "peak_rotor_speed_rad_s": max((max(m.rotor_speed_rad_s) for m in flying),
                                          default=0.0),
            "peak_speed_m_s": max((max(p.peak_vx, p.peak_vy, p.peak_vz) for p in peaks),
                                  default=0.0),
            "peak_rate_rad_s": max((max(p.peak_roll_rate, p.peak_pitch_rate) for p in peaks),
                                   default=0.0),
            "frames": int(end.frames),
            "frames_lost": int(end.frames_lost),
            "frames_duplicate": int(end.frames_duplicate),
            "resets": int(end.resets),
            "frame_rate_hz": int(end.frame_rate_hz),
        })
    return rows

