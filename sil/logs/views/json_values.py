"""Numbers in the JSON views: JSON has no NaN, so a number that is not finite is ``null``."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

__all__ = ["INTEGER", "NUMBER", "number", "numbers"]

#: A number that is null when not finite (JSON has no NaN).  One type, not ["number", "null"]:
#: Foxglove's JSON-schema reader refuses a list of types, and with it the whole channel.
NUMBER: dict[str, Any] = {"type": "number", "description": "null when not finite"}
#: An integer.
INTEGER: dict[str, Any] = {"type": "integer"}


def number(value: float) -> float | None:
    """A JSON number (``None`` for NaN and infinities, which JSON cannot hold)."""
    value = float(value)
    return value if math.isfinite(value) else None


def numbers(values: np.ndarray) -> list[float | None]:
    """A JSON array of numbers (``None`` for NaN and infinities)."""
    out = values.tolist()
    if not np.isfinite(values).all():
        out = [number(v) for v in out]
    return out
