"""The uncertainty of a flight: a scenario's ``[uncertainty]`` table as validated plain data.

Definition
----------
An :class:`UncertaintySpec` holds the seed and the settings of each model; it builds each UAV's
and each link's model from its own stream (:mod:`.seeds`), so a flight is the same whatever
the order it builds them in.  Its table (every key optional; absent: no uncertainty of that
kind)::

    [uncertainty]
    seed = 1                                # 0 .. 2**63 - 1
    [uncertainty.mismatch]                  # relative half-widths, 0 <= a < 1 (mismatch.py)
    mass = 0.2
    arm_length = 0.05
    inertia = 0.1                           # ixx, iyy, izz, each drawn
    rotor_inertia = 0.1
    [uncertainty.wind]                      # dryden.py
    mean_m_s = [2.0, 0.0, 0.0]              # world ENU, each |v| <= 100 m/s
    w20_m_s = 5.0                           # or intensity_m_s = [su, sv, sw], not both
    altitude_m = 2.0                        # 0 < h <= 304.8 m; needed with a turbulence
    drag_area_m2 = 0.02                     # C_D A, 0 <= . <= 10 (wind_force.py)
    [uncertainty.noise]                     # sensor_noise.py; std >= 0, bias any sign
    position_std_m = 0.02                   # and position_bias_m = [bx, by, bz]
    velocity_std_m_s = 0.05                 # velocity_bias_m_s
    angle_std_rad = 0.005                   # angle_bias_rad (std <= pi)
    rate_std_rad_s = 0.01                   # rate_bias_rad_s
    [uncertainty.link]                      # link.py
    delay_ticks = 2                         # 0 .. 100000
    loss_probability = 0.1                  # 0 <= p < 1

A refusal is a :class:`~sil.experiment.scenario.ScenarioError` (a ``ValueError``) of one line
naming the key and its allowed range, e.g. ``uncertainty.link.loss_probability: must be >= 0
and < 1, got 1.5``.  :meth:`UncertaintySpec.none` (the default) has no uncertainty: each
builder then returns the nominal plant or ``None`` (the model is the identity: skip it), so a
flight stays bit for bit what it is without uncertainty.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field
from typing import Any

from controller.params import QuadrotorParams
from sil.experiment.tables import (
    MAX_ANGLE_RAD,
    MAX_SPEED_M_S,
    ScenarioError,
    ScenarioTable,
    shown_value,
)
from sil.experiment.uncertainty import seeds
from sil.experiment.uncertainty.dryden import LOW_ALTITUDE_MAX_M, DrydenGust, DrydenTurbulence
from sil.experiment.uncertainty.link import MAX_DELAY_TICKS, NeighbourLink
from sil.experiment.uncertainty.mismatch import MismatchWidths, check_feasible, draw_plant
from sil.experiment.uncertainty.sensor_noise import NoiseModel, SensorNoise
from sil.experiment.uncertainty.wind_force import DEFAULT_DRAG_AREA_M2, MAX_DRAG_AREA_M2

__all__ = ["MAX_NOISE_POSITION_M", "MAX_WIND_M_S", "LinkSpec", "UncertaintySpec", "WindSpec"]

#: The largest |mean wind| component, intensity and W20 [m/s].
MAX_WIND_M_S = 100.0
#: The largest position noise std and |bias| [m].
MAX_NOISE_POSITION_M = 1_000.0
#: Each ``[uncertainty.noise]`` group: (std key, bias key, bound of both).
_NOISE_KEYS = (
    ("position_std_m", "position_bias_m", MAX_NOISE_POSITION_M),
    ("velocity_std_m_s", "velocity_bias_m_s", MAX_SPEED_M_S),
    ("angle_std_rad", "angle_bias_rad", math.pi),
    ("rate_std_rad_s", "rate_bias_rad_s", MAX_ANGLE_RAD),
)
_MISMATCH_KEYS = ("mass", "arm_length", "inertia", "rotor_inertia")

Vector3 = tuple[float, float, float]


@dataclass(frozen=True)
class WindSpec:
    """The mean wind and, optionally, its turbulence (``w20_m_s`` or ``intensity_m_s``)."""

    mean_m_s: Vector3 = (0.0, 0.0, 0.0)
    w20_m_s: float | None = None
    intensity_m_s: Vector3 | None = None
    altitude_m: float | None = None
    drag_area_m2: float = DEFAULT_DRAG_AREA_M2

    @property
    def is_calm(self) -> bool:
        """No mean wind and no turbulence."""
        return not any(self.mean_m_s) and not self.has_turbulence

    @property
    def has_turbulence(self) -> bool:
        """Whether a non-zero intensity is set."""
        return bool(self.w20_m_s) or bool(self.intensity_m_s and any(self.intensity_m_s))

    def turbulence(self) -> DrydenTurbulence:
        """The model's parameters (with no turbulence: zero intensities, scales of 1 m unused)."""
        if self.altitude_m is None or not self.has_turbulence:
            return DrydenTurbulence(self.mean_m_s, (0.0, 0.0, 0.0), (1.0, 1.0, 1.0))
        return DrydenTurbulence.low_altitude(self.mean_m_s, self.altitude_m, self.w20_m_s,
                                             self.intensity_m_s)


@dataclass(frozen=True)
class LinkSpec:
    """Every directed neighbour link's delay ``d`` [ticks] and loss probability ``p``."""

    delay_ticks: int = 0
    loss_probability: float = 0.0

    @property
    def is_ideal(self) -> bool:
        """``d = 0`` and ``p = 0``: each message arrives at once."""
        return self.delay_ticks == 0 and self.loss_probability == 0.0


@dataclass(frozen=True)
class UncertaintySpec:
    """The seed and the settings of every uncertainty model of a flight."""

    seed: int = 0
    mismatch: MismatchWidths = field(default_factory=MismatchWidths)
    wind: WindSpec = field(default_factory=WindSpec)
    noise: NoiseModel = field(default_factory=NoiseModel)
    link: LinkSpec = field(default_factory=LinkSpec)

    @classmethod
    def none(cls) -> UncertaintySpec:
        """No uncertainty (the default): every model is the identity."""
        return cls()

    @property
    def is_none(self) -> bool:
        """Whether every model is the identity (the seed does not matter then)."""
        return (self.mismatch.is_zero and self.wind.is_calm and self.noise.is_zero
                and self.link.is_ideal)

    # ------------------------------------------------------------ builders
    def plant(self, nominal: QuadrotorParams, uav: int) -> QuadrotorParams:
        """UAV ``uav``'s true plant (``nominal`` itself with no mismatch)."""
        if self.mismatch.is_zero:
            return nominal
        return draw_plant(nominal, self.mismatch, seeds.stream(self.seed, seeds.MISMATCH, uav))

    def check_plant(self, nominal: QuadrotorParams) -> None:
        """Refuse mismatch widths that could draw a plant unable to hover (``ScenarioError``)."""
        try:
            check_feasible(nominal, self.mismatch)
        except ValueError as exc:
            raise ScenarioError(f"uncertainty.mismatch.mass: {exc}") from None

    def gust(self, uav: int, dt_s: float) -> DrydenGust | None:
        """UAV ``uav``'s wind, one sample per ``dt_s`` (``None`` in calm air)."""
        if self.wind.is_calm:
            return None
        return DrydenGust(self.wind.turbulence(), dt_s, seeds.stream(self.seed, seeds.WIND, uav))

    def sensor(self, uav: int) -> SensorNoise | None:
        """UAV ``uav``'s sensor noise (``None`` without noise)."""
        if self.noise.is_zero:
            return None
        return SensorNoise(self.noise, seeds.stream(self.seed, seeds.NOISE, uav))

    def neighbour_link(self, receiver: int, sender: int) -> NeighbourLink | None:
        """The link ``receiver <- sender`` (``None`` for an ideal link)."""
        if self.link.is_ideal:
            return None
        rng = seeds.stream(self.seed, seeds.LINK, receiver, sender)
        return NeighbourLink(self.link.delay_ticks, self.link.loss_probability, rng)

    # ------------------------------------------------------------ the table
    @classmethod
    def from_mapping(cls, data: Mapping[str, Any]) -> UncertaintySpec:
        """Validate and build the spec from the content of an ``[uncertainty]`` table.

        Raises
        ------
        ScenarioError
            Naming the first unknown, mistyped or out-of-range key.
        """
        top = ScenarioTable(data, "uncertainty")
        top.only("seed", "mismatch", "wind", "noise", "link")
        seed = _integer(top, "seed", seeds.MAX_SEED, 0)
        mismatch = MismatchWidths()
        if (mt := top.table("mismatch", optional=True)) is not None:
            mt.only(*_MISMATCH_KEYS)
            mismatch = MismatchWidths(**{k: _fraction(mt, k) for k in _MISMATCH_KEYS})
        wind = WindSpec()
        if (wt := top.table("wind", optional=True)) is not None:
            wind = _wind(wt)
        noise = NoiseModel()
        if (nt := top.table("noise", optional=True)) is not None:
            nt.only(*(k for keys in _NOISE_KEYS for k in keys[:2]))
            values: dict[str, Any] = {}
            for std, bias, high in _NOISE_KEYS:
                values[std] = _number(nt, std, 0.0, 0.0, high)
                values[bias] = _vector(nt, bias, (0.0, 0.0, 0.0), -high, high)
            noise = NoiseModel(**values)
        link = LinkSpec()
        if (lt := top.table("link", optional=True)) is not None:
            lt.only("delay_ticks", "loss_probability")
            link = LinkSpec(_integer(lt, "delay_ticks", MAX_DELAY_TICKS, 0),
                            _fraction(lt, "loss_probability"))
        return cls(seed, mismatch, wind, noise, link)

    def overridden(self, changes: Mapping[str, Any]) -> UncertaintySpec:
        """This spec with the keys ``changes`` names replaced (``{"seed": 2, "wind":
        {"w20_m_s": 3.0}}`` keeps the mean wind): how command-line flags change a scenario's
        table.

        Raises
        ------
        ScenarioError
            As :meth:`from_mapping`, for the merged table.
        """
        if not isinstance(changes, Mapping):
            raise ScenarioError("uncertainty: must be a table")
        merged = self.to_mapping()
        for key, value in changes.items():
            if isinstance(value, Mapping) and isinstance(merged.get(key), dict):
                merged[key] = {**merged[key], **value}
            else:
                merged[key] = value
        return UncertaintySpec.from_mapping(merged)

    def to_mapping(self) -> dict[str, Any]:
        """The ``[uncertainty]`` table of this spec (plain ints, floats and lists, for TOML and
        a log's metadata): ``from_mapping(spec.to_mapping()) == spec``."""
        wind = {k: list(v) if isinstance(v, tuple) else v
                for k, v in asdict(self.wind).items() if v is not None}
        noise = {k: list(v) if isinstance(v, tuple) else v for k, v in asdict(self.noise).items()}
        return {"seed": self.seed, "mismatch": asdict(self.mismatch), "wind": wind,
                "noise": noise, "link": asdict(self.link)}


def _wind(table: ScenarioTable) -> WindSpec:
    table.only("mean_m_s", "w20_m_s", "intensity_m_s", "altitude_m", "drag_area_m2")
    mean = _vector(table, "mean_m_s", (0.0, 0.0, 0.0), -MAX_WIND_M_S, MAX_WIND_M_S)
    w20 = _number(table, "w20_m_s", None, 0.0, MAX_WIND_M_S)
    intensity = _vector(table, "intensity_m_s", None, 0.0, MAX_WIND_M_S)
    if w20 is not None and intensity is not None:
        raise ScenarioError(f"{table.prefix}: give w20_m_s or intensity_m_s, not both")
    altitude = None
    if "altitude_m" in table.data:
        altitude = table.number("altitude_m", 0.0, LOW_ALTITUDE_MAX_M, low_open=True)
    elif w20 is not None or intensity is not None:
        raise ScenarioError(f"{table.key('altitude_m')}: missing key (the turbulence's scale "
                            f"lengths need it, > 0 and <= {LOW_ALTITUDE_MAX_M} m)")
    drag = _number(table, "drag_area_m2", DEFAULT_DRAG_AREA_M2, 0.0, MAX_DRAG_AREA_M2)
    return WindSpec(mean, w20, intensity, altitude, drag)


def _number(table: ScenarioTable, name: str, default: float | None, low: float,
            high: float) -> float | None:
    """An optional number in ``[low, high]`` (``default`` when absent)."""
    return table.number(name, low, high) if name in table.data else default


def _vector(table: ScenarioTable, name: str, default: Vector3 | None, low: float,
            high: float) -> Vector3 | None:
    """An optional list of 3 numbers in ``[low, high]`` (``default`` when absent)."""
    if name not in table.data:
        return default
    if not isinstance(table.get(name), list):  # ScenarioTable.vector would pass an array through
        raise ScenarioError(f"{table.key(name)}: must be a list of 3 numbers, got "
                            f"{shown_value(table.get(name))}")
    return tuple(float(v) for v in table.vector(name, 3, low=low, high=high))


def _fraction(table: ScenarioTable, name: str) -> float:
    """An optional number ``0 <= value < 1`` (0 when absent)."""
    value = table.number(name) if name in table.data else 0.0
    if not 0.0 <= value < 1.0:
        raise ScenarioError(f"{table.key(name)}: must be >= 0 and < 1, got {value}")
    return value


def _integer(table: ScenarioTable, name: str, high: int, default: int) -> int:
    """An optional integer in ``[0, high]`` (``default`` when absent)."""
    value = table.get(name, default)
    if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= high:
        raise ScenarioError(f"{table.key(name)}: must be an integer >= 0 and <= {high}, got "
                            f"{shown_value(value)}")
    return value
