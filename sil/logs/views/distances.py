"""The formation distances view: the separations of all pairs of UAVs at each tick.

========================  ==================================  ===============================
channel                   schema                              from
========================  ==================================  ===============================
``/formation/distances``  formation_sil.FormationDistances    all N states of one tick
                          (JSON)                              (N > 1)
========================  ==================================  ===============================

For the pairs ``i < j``: ``p_j - p_i``, its length, and with the formation positions ``p_i*``
the formation error ``e_ij = (p_j - p_i) - (p_j* - p_i*)``.
"""

from __future__ import annotations

import math
from typing import Any, ClassVar

import numpy as np

from sil.logs.views.base import NS, DerivedMessage, json_bytes, json_schema
from sil.logs.views.json_values import INTEGER, NUMBER, number, numbers

__all__ = ["DISTANCES_SCHEMA", "DistancesView"]

_PENDING_TICKS = 64  # incomplete ticks kept while waiting for the other UAVs' states

_INTEGERS = {"type": "array", "items": INTEGER}
_NUMBERS = {"type": "array", "items": NUMBER}
_PAIR_COLUMNS = {
    "i": {**_INTEGERS, "description": "first UAV of each pair (i < j, UAVs numbered from 1)"},
    "j": {**_INTEGERS, "description": "second UAV of each pair"},
    "dx_m": {**_NUMBERS, "description": "x_j - x_i (ENU)"},
    "dy_m": {**_NUMBERS, "description": "y_j - y_i (ENU)"},
    "dz_m": {**_NUMBERS, "description": "z_j - z_i (ENU)"},
    "distance_m": {**_NUMBERS, "description": "|p_j - p_i|"},
    "error_x_m": {**_NUMBERS, "description": "(p_j - p_i) - (p_j* - p_i*), x"},
    "error_y_m": _NUMBERS,
    "error_z_m": _NUMBERS,
    "error_m": {**_NUMBERS, "description": "|(p_j - p_i) - (p_j* - p_i*)|"},
}
DISTANCES_SCHEMA: dict[str, Any] = {
    "$schema": "https://json-schema.org/draft/2020-12/schema",
    "title": "formation_sil.FormationDistances",
    "description": "Pairwise separations of all UAVs at one tick, one column per quantity and "
    "one entry per pair (pair k is UAVs i[k] < j[k]; a Foxglove plot path is, for example, "
    "distance_m[0]); error columns only when the formation offsets are known.",
    "type": "object",
    "properties": {
        "tick": INTEGER,
        "time_s": NUMBER,
        **_PAIR_COLUMNS,
        "min_distance_m": NUMBER,
        "max_error_m": NUMBER,
        "rms_error_m": NUMBER,
    },
    "required": ["tick", "time_s", "i", "j", "dx_m", "dy_m", "dz_m", "distance_m",
                 "min_distance_m"],
}
_DISTANCES = json_schema(DISTANCES_SCHEMA)


class DistancesView:
    """``/formation/distances`` once a tick's states of all N UAVs are in.

    Parameters
    ----------
    n_uavs : int
        Number of vehicles N (UAVs 1..N); with one, there is nothing to write.
    formation_offsets_m : ndarray of shape (N, 3), optional
        Formation positions ``p_i*``; with them the messages carry formation errors.
    """

    kinds: ClassVar[tuple[str, ...]] = ("state",)

    def __init__(self, n_uavs: int, formation_offsets_m: np.ndarray | None = None) -> None:
        self.n_uavs = n_uavs
        self._tick_positions: dict[int, list[tuple[float, float, float] | None]] = {}
        self._tick_filled: dict[int, int] = {}
        first, second = np.triu_indices(n_uavs, k=1)  # pairs i < j, in row order
        self._pair_index = (first, second)
        self._pair_names = ((first + 1).tolist(), (second + 1).tolist())
        offsets = (
            None if formation_offsets_m is None else np.asarray(formation_offsets_m, dtype=float)
        )
        self._pair_offsets = None if offsets is None else offsets[second] - offsets[first]

    def derive(self, kind: str, uav: int, log_time_ns: int, state: Any) -> list[DerivedMessage]:
        """The tick's distances when ``state`` is its last UAV's (see :class:`.ViewBuilder`)."""
        if self.n_uavs == 1:
            return []
        tick = state.tick
        positions = self._tick_positions.get(tick)
        if positions is None:
            positions = self._tick_positions[tick] = [None] * self.n_uavs
            self._tick_filled[tick] = 0
            if len(self._tick_positions) > _PENDING_TICKS:
                oldest = next(iter(self._tick_positions))
                del self._tick_positions[oldest], self._tick_filled[oldest]
        if positions[uav - 1] is not None:
            return []
        positions[uav - 1] = (state.x, state.y, state.z)
        filled = self._tick_filled[tick] = self._tick_filled[tick] + 1
        if filled < self.n_uavs:
            return []
        del self._tick_positions[tick], self._tick_filled[tick]
        data = json_bytes(self._distances(log_time_ns, tick, positions))
        return [("/formation/distances", _DISTANCES, data)]

    def _distances(self, log_time_ns: int, tick: int, positions: list[Any]) -> dict[str, Any]:
        """The message of ``tick``: ``positions`` holds the N positions ``p_i``."""
        p = np.array(positions)
        first, second = self._pair_index
        delta = p[second] - p[first]
        distance = np.sqrt(delta[:, 0] ** 2 + delta[:, 1] ** 2 + delta[:, 2] ** 2)
        out: dict[str, Any] = {
            "tick": tick, "time_s": log_time_ns / NS, "i": self._pair_names[0],
            "j": self._pair_names[1], "dx_m": numbers(delta[:, 0]),
            "dy_m": numbers(delta[:, 1]), "dz_m": numbers(delta[:, 2]),
            "distance_m": numbers(distance), "min_distance_m": number(distance.min()),
        }
        if self._pair_offsets is not None:
            error = delta - self._pair_offsets
            size = np.sqrt(error[:, 0] ** 2 + error[:, 1] ** 2 + error[:, 2] ** 2)
            out.update(
                error_x_m=numbers(error[:, 0]), error_y_m=numbers(error[:, 1]),
                error_z_m=numbers(error[:, 2]), error_m=numbers(size),
                max_error_m=number(size.max()), rms_error_m=number(math.sqrt(np.mean(size**2))),
            )
        return out
