"""Strict reading of a TOML-like table: every refusal one line naming ``prefix.key``.

The scenario (:mod:`sil.experiment.scenario`) and its ``[uncertainty]`` table
(:mod:`sil.experiment.uncertainty.spec`) read their tables through :class:`ScenarioTable`;
what they refuse is a :class:`ScenarioError`.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping
from typing import Any

import numpy as np

__all__ = [
    "MAX_ACCELERATION",
    "MAX_ANGLE_RAD",
    "MAX_ARM_M",
    "MAX_DISTANCE_M",
    "MAX_FORCE_N",
    "MAX_INERTIA",
    "MAX_MASS_KG",
    "MAX_SPEED_M_S",
    "MAX_TIME_S",
    "ScenarioError",
    "ScenarioTable",
    "check_number",
    "shown_value",
]

#: The latest time [s]: segment starts, impulse starts and ends (and ``duration_s``).
MAX_TIME_S = 86_400.0
#: The largest |position| and |reference value| [m].
MAX_DISTANCE_M = 100_000.0
#: The largest |speed| [m/s]: trajectory slopes, ``velocity_max_m_s``.
MAX_SPEED_M_S = 1_000.0
#: The largest |acceleration| [m/s², rad/s²]: the constant disturbance, the impulses.
MAX_ACCELERATION = 1_000.0
#: The largest angle bound [rad] and angular-rate bound [rad/s].
MAX_ANGLE_RAD = 1_000.0
#: The largest force [N], torque [N m] and consensus gain [N/m].
MAX_FORCE_N = 10_000.0
#: The plant's largest mass [kg], arm length [m] and moment of inertia [kg m²].
MAX_MASS_KG = 1_000.0
MAX_ARM_M = 100.0
MAX_INERTIA = 1_000.0

#: What ``str.splitlines`` ends a line at (a path or a TOML key may hold any of them).
_LINE_BREAKS = {ord(c): repr(c)[1:-1] for c in "\n\r\x0b\x0c\x1c\x1d\x1e\x85\u2028\u2029"}


class ScenarioError(ValueError):
    """A scenario that cannot be used; the message names the offending key, in one line (what
    would end a line in it, a path's ``\\n`` or ``\\x1e``, is escaped)."""

    def __init__(self, message: str) -> None:
        super().__init__(str(message).translate(_LINE_BREAKS))


class ScenarioTable:
    """Strict access to one TOML table; every error names ``prefix.key``."""

    def __init__(self, data: Any, prefix: str) -> None:
        if not isinstance(data, Mapping):
            raise ScenarioError(f"{prefix or 'scenario file'}: must be a table")
        self.data, self.prefix = data, prefix

    def key(self, name: str) -> str:
        """``prefix.name`` (a name other than letters, digits, ``_`` and ``-`` quoted: a TOML
        key may hold a newline, and a refusal stays one line)."""
        shown = name if _PLAIN_KEY.fullmatch(name) else shown_value(name)
        return f"{self.prefix}.{shown}" if self.prefix else shown

    def only(self, *allowed: str) -> None:
        for name in self.data:
            if name not in allowed:
                raise ScenarioError(
                    f"{self.key(name)}: unknown key (allowed here: {', '.join(allowed)})"
                )

    _MISSING = object()

    def get(self, name: str, default: Any = _MISSING) -> Any:
        if name not in self.data:
            if default is ScenarioTable._MISSING:
                raise ScenarioError(f"{self.key(name)}: missing key")
            return default
        return self.data[name]

    def table(self, name: str, optional: bool = False) -> ScenarioTable | None:
        if optional and name not in self.data:
            return None
        return ScenarioTable(self.get(name), self.key(name))

    def string(self, name: str, default: Any = _MISSING) -> str:
        value = self.get(name, default)
        if not isinstance(value, str):
            raise ScenarioError(f"{self.key(name)}: must be a string, got {shown_value(value)}")
        return value

    def choice(self, name: str, options: tuple[str, ...]) -> str:
        value = self.string(name)
        if value not in options:
            raise ScenarioError(
                f"{self.key(name)}: must be one of {', '.join(options)}, got {shown_value(value)}"
            )
        return value

    def number(
        self,
        name: str,
        low: float = -math.inf,
        high: float = math.inf,
        low_open: bool = False,
        allow_inf: bool = False,
    ) -> float:
        value = self.get(name)
        return check_number(self.key(name), value, low, high, low_open, allow_inf)

    def vector(
        self, name: str, length: int, default: Any = _MISSING, low: float = -math.inf,
        low_open: bool = False, high: float = math.inf,
    ) -> np.ndarray:
        value = self.get(name, default)
        if isinstance(value, np.ndarray):
            return value
        if not isinstance(value, list) or len(value) != length:
            raise ScenarioError(
                f"{self.key(name)}: must be a list of {length} numbers, got {shown_value(value)}"
            )
        return np.array(
            [check_number(f"{self.key(name)}[{i}]", v, low, high, low_open, False)
             for i, v in enumerate(value)]
        )

    def uav_list(self, name: str) -> tuple[int, ...]:
        """An optional list of 1-based UAV ids (empty when absent)."""
        value = self.get(name, [])
        if not isinstance(value, list) or any(
            isinstance(v, bool) or not isinstance(v, int) or not 1 <= v <= 255 for v in value
        ):
            raise ScenarioError(f"{self.key(name)}: must be a list of UAV ids 1..255, "
                                f"got {shown_value(value)}")
        return tuple(value)

    def matrix(self, name: str, columns: int, max_rows: int, why: str,
               magnitude: float) -> np.ndarray:
        """A list of 1..``max_rows`` rows of ``columns`` numbers, each within +-``magnitude``
        (``why``: what bounds the rows, said when there are too many)."""
        value = self.get(name)
        if not isinstance(value, list) or not value:
            raise ScenarioError(f"{self.key(name)}: must be a non-empty list of rows")
        if len(value) > max_rows:
            raise ScenarioError(f"{self.key(name)}: at most {max_rows} rows {why}, got "
                                f"{len(value)}")
        rows = []
        for i, row in enumerate(value):
            if not isinstance(row, list) or len(row) != columns:
                raise ScenarioError(f"{self.key(name)}[{i}]: must be a list of {columns} numbers")
            rows.append([check_number(f"{self.key(name)}[{i}]", v, -magnitude, magnitude)
                         for v in row])
        return np.array(rows)


_PLAIN_KEY = re.compile(r"[A-Za-z0-9_-]{1,64}")


def shown_value(value: Any) -> str:
    """``repr(value)``, cut to a line's worth (a refusal stays one short line)."""
    text = repr(value)
    return text if len(text) <= 60 else text[:57] + "..."


def check_number(
    key: str,
    value: Any,
    low: float = -math.inf,
    high: float = math.inf,
    low_open: bool = False,
    allow_inf: bool = False,
) -> float:
    """``value`` as a float: a number (not a boolean), finite (``allow_inf``: or +inf, which
    ``high`` does not bound), at least ``low`` (above it when ``low_open``), at most ``high``."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ScenarioError(f"{key}: must be a number, got {shown_value(value)}")
    try:
        value = float(value)
    except OverflowError:  # an integer beyond any float
        raise ScenarioError(f"{key}: must be a finite number, got {shown_value(value)}") from None
    if allow_inf and value == math.inf:
        return value
    if math.isnan(value) or math.isinf(value):
        raise ScenarioError(f"{key}: must be a finite number, got {value}")
    if value < low or (low_open and value == low) or value > high:
        bound = f"> {low}" if low_open else f">= {low}"
        if high < math.inf:
            bound += f" and <= {high}"
        raise ScenarioError(f"{key}: must be {bound}, got {value}")
    return value
