"""Piecewise-linear reference trajectories (the paper's eq. 35 and 36).

Each axis is a list of segments ``(start_s, value, slope)``: from ``start_s`` until the next
segment starts, ``R(t) = value + slope (t - start_s)``.  Eq. (35), for example, is
``x: [(0, 3, 0), (10, 3, 1)]``.
"""

from __future__ import annotations

import bisect
import itertools
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from interfaces.types import ReferenceSample

__all__ = ["PiecewiseLinear", "Trajectory"]


@dataclass(frozen=True)
class PiecewiseLinear:
    """One axis of a reference: segments ``(start_s, value, slope)`` with increasing starts."""

    segments: tuple[tuple[float, float, float], ...]

    def __post_init__(self) -> None:
        if not self.segments:
            raise ValueError("a trajectory axis needs at least one segment")
        starts = [s[0] for s in self.segments]
        if starts[0] != 0.0:
            raise ValueError(f"the first segment must start at t = 0 s, got {starts[0]}")
        if any(b <= a for a, b in itertools.pairwise(starts)):
            raise ValueError(f"segment start times must increase strictly, got {starts}")
        if not np.all(np.isfinite(np.array(self.segments, dtype=float))):
            raise ValueError("trajectory segments must be finite numbers")
        object.__setattr__(self, "_starts", tuple(starts))  # what _segment bisects

    @classmethod
    def from_rows(cls, rows: Sequence[Sequence[float]]) -> PiecewiseLinear:
        """Build from ``[[start_s, value, slope], ...]``."""
        segments = []
        for row in rows:
            if len(row) != 3:
                raise ValueError(f"a segment is [start_s, value, slope], got {list(row)}")
            segments.append((float(row[0]), float(row[1]), float(row[2])))
        return cls(tuple(segments))

    def _segment(self, t: float) -> tuple[float, float, float]:
        # A segment covers (start, next start]: the paper writes "t <= 10 s" for the first.
        index = max(bisect.bisect_left(self._starts, t) - 1, 0)
        return self.segments[index]

    def value(self, t: float) -> float:
        """``R(t)``."""
        start, value, slope = self._segment(t)
        return value + slope * (t - start)

    def slope(self, t: float) -> float:
        """``dR/dt`` at ``t``."""
        return self._segment(t)[2]


@dataclass(frozen=True)
class Trajectory:
    """The leader's 3-D reference (ENU): one :class:`PiecewiseLinear` per axis."""

    x: PiecewiseLinear
    y: PiecewiseLinear
    z: PiecewiseLinear

    def sample(self, t: float, offset_m: np.ndarray | None = None) -> ReferenceSample:
        """Position and velocity at ``t``, shifted by a formation offset ``p_i* - p_1*``."""
        segments = [axis._segment(t) for axis in (self.x, self.y, self.z)]
        # PiecewiseLinear.value and .slope of each axis, its segment looked up once.
        position = np.array([value + slope * (t - start) for start, value, slope in segments])
        if offset_m is not None:
            position = position + offset_m
        return ReferenceSample(position, np.array([slope for _, _, slope in segments]))
