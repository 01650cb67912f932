"""Scenarios (the paper's Case 1 and Case 2, or a user's own) as validated plain data.

A scenario is read from a mapping (the command line loads it from TOML).  Unknown keys, missing
keys and out-of-range values raise :class:`ScenarioError` naming the key, for example
``limits.velocity_max_m_s: must be > 0, got -1``.  See ``sil/experiment/scenarios/case1.toml`` for
the layout.

A scenario is untrusted input, so everything in it is bounded (``docs/scenarios.md`` has the
table).  Its file is at most :data:`MAX_FILE_BYTES` (1 MiB, checked before it is read: the
packaged cases are 2 KB).  It lists at most :data:`MAX_SEGMENTS` (10 000) segments per
trajectory axis, :data:`MAX_IMPULSES` (1 000) impulses and :data:`MAX_START_POINTS` (255, one
per UAV) start points, counted before any is checked.  Every number is finite and within a
physical bound of its quantity, far beyond any quadrotor's: times (segment starts, impulses) at
most :data:`MAX_TIME_S` (86 400 s, as ``duration_s``); positions and reference values
:data:`MAX_DISTANCE_M` (100 km); speeds (slopes, ``velocity_max_m_s``) :data:`MAX_SPEED_M_S`
(1 000 m/s); accelerations (disturbances, impulses; m/s² and rad/s²) :data:`MAX_ACCELERATION`
(1 000); angles and angular rates :data:`MAX_ANGLE_RAD` (1 000 rad, rad/s); forces and
torques (``thrust_max_n``, the input bounds) and consensus gains :data:`MAX_FORCE_N`
(10 000 N, N m, N/m); the plant's mass :data:`MAX_MASS_KG` (1 000 kg), arm
:data:`MAX_ARM_M` (100 m) and inertias :data:`MAX_INERTIA` (1 000 kg m²).  A slope of 1e308 m/s
would otherwise fly: a reference at infinity, and NaN in every state after it.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from controller.attitude import AttitudeLimits
from controller.consensus import FormationGraph, adjacency, formation_offsets
from controller.params import QuadrotorParams
from controller.trajectory import PiecewiseLinear, Trajectory
from sil.experiment.tables import (
    MAX_ACCELERATION,
    MAX_ANGLE_RAD,
    MAX_ARM_M,
    MAX_DISTANCE_M,
    MAX_FORCE_N,
    MAX_INERTIA,
    MAX_MASS_KG,
    MAX_SPEED_M_S,
    MAX_TIME_S,
    ScenarioError,
    ScenarioTable,
    check_number,
    shown_value,
)
from sil.experiment.uncertainty.spec import UncertaintySpec

__all__ = [
    "MAX_ACCELERATION",
    "MAX_ANGLE_RAD",
    "MAX_ARM_M",
    "MAX_DISTANCE_M",
    "MAX_FILE_BYTES",
    "MAX_FORCE_N",
    "MAX_IMPULSES",
    "MAX_INERTIA",
    "MAX_MASS_KG",
    "MAX_SEGMENTS",
    "MAX_SPEED_M_S",
    "MAX_START_POINTS",
    "MAX_TIME_S",
    "Impulse",
    "Scenario",
    "ScenarioError",
    "ScenarioLimits",
    "ScenarioTable",
    "shown_value",
]

#: A scenario file larger than this is not one (checked before it is read; the same bound as
#: ``sil.wire.runspec.MAX_SCENARIO_BYTES``, which a log's or a peer's scenario meets).
MAX_FILE_BYTES = 1 << 20
#: The most segments of one trajectory axis.
MAX_SEGMENTS = 10_000
#: The most ``[[disturbance.impulse]]`` tables.
MAX_IMPULSES = 1_000
#: The most start points (rows of ``initial.positions_m``): one per UAV, system ids 1..255.
MAX_START_POINTS = 255
#: The upper bound of each key of ``[limits]`` (the tilts: pi/2, checked after).
_LIMIT_BOUNDS = {
    "velocity_max_m_s": MAX_SPEED_M_S, "command_tilt_max_rad": math.inf,
    "tilt_max_rad": math.inf, "yaw_max_rad": MAX_ANGLE_RAD,
    "roll_pitch_rate_max_rad_s": MAX_ANGLE_RAD, "yaw_rate_max_rad_s": MAX_ANGLE_RAD,
    "thrust_max_n": MAX_FORCE_N, "roll_pitch_input_max": MAX_FORCE_N,
    "yaw_input_max": MAX_FORCE_N,
}
#: The upper bound of each key of ``[plant]``.
_PLANT_BOUNDS = {
    "mass_kg": MAX_MASS_KG, "arm_length_m": MAX_ARM_M, "ixx": MAX_INERTIA, "iyy": MAX_INERTIA,
    "izz": MAX_INERTIA, "jr": MAX_INERTIA,
}


@dataclass(frozen=True)
class Impulse:
    """An additional acceleration on the TS over ``start_s < t <= end_s`` (eq. 37), on the
    UAVs ``uavs`` (1-based; empty: every UAV, as in the paper)."""

    start_s: float
    end_s: float
    acceleration_m_s2: np.ndarray
    uavs: tuple[int, ...] = ()

    def active(self, t: float, uav: int | None = None) -> bool:
        """Whether ``t`` lies in ``(start_s, end_s]`` (and the impulse reaches ``uav``)."""
        reaches = uav is None or not self.uavs or uav in self.uavs
        return reaches and self.start_s < t <= self.end_s


@dataclass(frozen=True)
class ScenarioLimits:
    """State and input bounds of section 5.1 (plus the commanded-tilt bound of the TS)."""

    velocity_max_m_s: float
    command_tilt_max_rad: float
    tilt_max_rad: float
    yaw_max_rad: float
    roll_pitch_rate_max_rad_s: float
    yaw_rate_max_rad_s: float
    thrust_max_n: float
    roll_pitch_input_max: float
    yaw_input_max: float

    def attitude_limits(self) -> AttitudeLimits:
        """The RS part of the limits."""
        return AttitudeLimits(
            tilt_max_rad=self.tilt_max_rad,
            yaw_max_rad=self.yaw_max_rad,
            roll_pitch_rate_max_rad_s=self.roll_pitch_rate_max_rad_s,
            yaw_rate_max_rad_s=self.yaw_rate_max_rad_s,
            roll_pitch_input_max=self.roll_pitch_input_max,
            yaw_input_max=self.yaw_input_max,
        )


@dataclass(frozen=True)
class Scenario:
    """A formation flight to simulate.

    Attributes
    ----------
    name, description : str
    duration_s : float
    shape, topology : str
        Formation geometry and communication graph (see :mod:`controller.consensus`).
    size_m : float
        Circumradius or spacing of the formation.
    consensus_gain_n_per_m : ndarray of shape (3,)
        ``k_x, k_y, k_z`` of eq. (8).
    trajectory : Trajectory
        The leader's (UAV 1's) reference.
    initial_positions_m : ndarray of shape (n, 3)
        Start positions for a formation of exactly ``n`` vehicles.
    limits : ScenarioLimits
    disturbance : ndarray of shape (6,)
        Constant ``d1..d6`` (rad/s^2 for roll, pitch, yaw; m/s^2 for x, y, z), unknown to the
        controller.
    impulses : tuple of Impulse
    plant : QuadrotorParams
        The true parameters of the simulated vehicles.
    nominal : QuadrotorParams
        The controllers' model (differences are the model uncertainty of eq. 1).
    uncertainty : UncertaintySpec
        The ``[uncertainty]`` table (:mod:`sil.experiment.uncertainty`): each UAV's true plant
        drawn around :attr:`plant`, the wind, the sensor noise and the neighbour links, from
        its seed (none by default).
    """

    name: str
    description: str
    duration_s: float
    shape: str
    topology: str
    size_m: float
    consensus_gain_n_per_m: np.ndarray
    trajectory: Trajectory
    initial_positions_m: np.ndarray
    limits: ScenarioLimits
    disturbance: np.ndarray
    impulses: tuple[Impulse, ...]
    plant: QuadrotorParams
    nominal: QuadrotorParams
    uncertainty: UncertaintySpec = field(default_factory=UncertaintySpec.none)

    # -------------------------------------------------------------- derived
    def formation(self, n: int) -> FormationGraph:
        """The formation of ``n`` vehicles (a triangle of other than 3 becomes a ring)."""
        shape = "ring" if self.shape == "triangle" and n != 3 else self.shape
        return FormationGraph(
            formation_offsets(shape, n, self.size_m),  # type: ignore[arg-type]
            adjacency(self.topology, n),  # type: ignore[arg-type]
            self.consensus_gain_n_per_m,
        )

    @property
    def n_start_points(self) -> int:
        """How many start points ``[initial] positions_m`` lists: the scenario's own number of
        UAVs, flown when no other number is asked for."""
        return int(self.initial_positions_m.shape[0])

    def start_points_note(self, n: int) -> str:
        """What :meth:`initial_positions` does for ``n`` vehicles, when it is not to start each
        at its listed point (``""`` when the scenario lists exactly ``n``)."""
        m = self.n_start_points
        if n == m:
            return ""
        return (f"the scenario lists {m} start point{'s' if m != 1 else ''} and {n} UAV"
                f"{'s' if n != 1 else ''} fly: each starts on its own reference at t = 0, "
                f"the listed points are not used")

    def flight_notes(self, n: int) -> list[str]:
        """What flying ``n`` vehicles does differently from what the scenario lists: its
        :meth:`start_points_note`, and impulses naming UAVs beyond ``n`` (they reach only the
        UAVs that fly, or none)."""
        notes = [self.start_points_note(n)]
        for k, impulse in enumerate(self.impulses):
            beyond = [uav for uav in impulse.uavs if uav > n]
            if beyond:
                names = ", ".join(str(uav) for uav in beyond)
                reach = ("reaches no UAV" if len(beyond) == len(impulse.uavs) else
                         "reaches only the others")
                notes.append(f"disturbance.impulse[{k}] names UAV {names}, beyond the {n} "
                             f"that fly: it {reach}")
        return [note for note in notes if note]

    def initial_positions(self, n: int) -> np.ndarray:
        """Start positions of ``n`` vehicles.

        The listed positions when the scenario lists exactly ``n``; otherwise each vehicle starts
        on its own reference at ``t = 0`` (the listed points belong to the scenario's own
        formation of :attr:`n_start_points`; :meth:`start_points_note` says so).
        """
        if n == self.initial_positions_m.shape[0]:
            return self.initial_positions_m.copy()
        graph = self.formation(n)
        return np.array(
            [self.trajectory.sample(0.0, graph.reference_offset(i)).position_m for i in range(n)]
        )

    def disturbance_at(self, t: float, uav: int | None = None) -> np.ndarray:
        """``d1..d6`` plus the impulses active at time ``t`` on UAV ``uav`` (1-based; ``None``:
        every impulse, whichever UAVs it reaches)."""
        d = self.disturbance.copy()
        for impulse in self.impulses:
            if impulse.active(t, uav):
                d[3:] += impulse.acceleration_m_s2
        return d

    @property
    def per_uav_impulses(self) -> bool:
        """Whether some impulse reaches only some UAVs."""
        return any(impulse.uavs for impulse in self.impulses)

    def with_uncertainty(self, spec: UncertaintySpec) -> Scenario:
        """This scenario with the uncertainty ``spec`` instead of its own.

        Raises
        ------
        ScenarioError
            Mismatch widths that could draw a plant unable to hover.
        """
        spec.check_plant(self.plant)
        return replace(self, uncertainty=spec)

    # -------------------------------------------------------------- parsing
    @classmethod
    def from_mapping(cls, data: Mapping[str, Any]) -> Scenario:
        """Validate and build a scenario from a TOML-like mapping.

        Raises
        ------
        ScenarioError
            Naming the first unknown, missing or out-of-range key.
        """
        top = ScenarioTable(data, "")
        top.only("scenario", "formation", "trajectory", "initial", "limits", "disturbance", "plant",
                 "uncertainty")
        sc = top.table("scenario")
        sc.only("name", "description", "duration_s")
        name = sc.string("name")
        description = sc.string("description", default="")
        duration = sc.number("duration_s", low=0.0, high=MAX_TIME_S, low_open=True)

        fm = top.table("formation")
        fm.only("shape", "size_m", "topology", "consensus_gain_n_per_m")
        shape = fm.choice("shape", ("triangle", "ring", "line", "grid"))
        size = fm.number("size_m", low=0.0, high=1e4, low_open=True)
        topology = fm.choice("topology", ("complete", "ring"))
        gains = fm.vector("consensus_gain_n_per_m", 3, low=0.0, low_open=True,
                          high=MAX_FORCE_N)

        tr = top.table("trajectory")
        tr.only("x", "y", "z")
        axes = []
        for axis in ("x", "y", "z"):
            rows = tr.get(axis)
            _check_segments(f"trajectory.{axis}", rows)
            try:
                axes.append(PiecewiseLinear.from_rows(rows))
            except (TypeError, ValueError) as exc:
                raise ScenarioError(f"trajectory.{axis}: {exc}") from None
        trajectory = Trajectory(*axes)

        ini = top.table("initial")
        ini.only("positions_m")
        positions = ini.matrix("positions_m", 3, MAX_START_POINTS, "(one per UAV)",
                               MAX_DISTANCE_M)

        lm = top.table("limits")
        fields = (
            "velocity_max_m_s", "command_tilt_max_rad", "tilt_max_rad", "yaw_max_rad",
            "roll_pitch_rate_max_rad_s", "yaw_rate_max_rad_s", "thrust_max_n",
            "roll_pitch_input_max", "yaw_input_max",
        )
        lm.only(*fields)
        values = {f: lm.number(f, low=0.0, low_open=True, high=_LIMIT_BOUNDS[f]) for f in fields}
        for f in ("command_tilt_max_rad", "tilt_max_rad"):
            if values[f] > math.pi / 2 + 1e-12:
                raise ScenarioError(f"limits.{f}: must be <= pi/2, got {values[f]}")
        if values["command_tilt_max_rad"] >= math.pi / 2:
            raise ScenarioError("limits.command_tilt_max_rad: must be < pi/2")
        limits = ScenarioLimits(**values)

        db = top.table("disturbance", optional=True)
        disturbance = np.zeros(6)
        impulses: list[Impulse] = []
        if db is not None:
            db.only("constant", "impulse")
            disturbance = db.vector("constant", 6, default=np.zeros(6), low=-MAX_ACCELERATION,
                                    high=MAX_ACCELERATION)
            listed = db.get("impulse", default=[])
            if not isinstance(listed, list):
                raise ScenarioError("disturbance.impulse: must be an array of tables "
                                    "([[disturbance.impulse]])")
            if len(listed) > MAX_IMPULSES:
                raise ScenarioError(f"disturbance.impulse: at most {MAX_IMPULSES} impulses, "
                                    f"got {len(listed)}")
            for k, raw in enumerate(listed):
                imp = ScenarioTable(raw, f"disturbance.impulse[{k}]")
                imp.only("start_s", "end_s", "acceleration_m_s2", "uavs")
                start = imp.number("start_s", low=0.0, high=MAX_TIME_S)
                end = imp.number("end_s", low=start, low_open=True, high=MAX_TIME_S,
                                 allow_inf=True)
                acceleration = imp.vector("acceleration_m_s2", 3, low=-MAX_ACCELERATION,
                                          high=MAX_ACCELERATION)
                impulses.append(Impulse(start, end, acceleration, imp.uav_list("uavs")))

        try:
            nominal = QuadrotorParams(max_thrust_n=limits.thrust_max_n)
        except ValueError as exc:
            raise ScenarioError(f"limits.thrust_max_n: {exc}") from None
        plant_table = top.table("plant", optional=True)
        plant = nominal
        if plant_table is not None:
            names = ("mass_kg", "arm_length_m", "ixx", "iyy", "izz", "jr")
            plant_table.only(*names)
            overrides = {
                n: plant_table.number(n, low=0.0, low_open=n != "jr", high=_PLANT_BOUNDS[n])
                for n in names
                if n in plant_table.data
            }
            try:
                plant = replace(nominal, **overrides)
            except ValueError as exc:
                raise ScenarioError(f"plant: {exc}") from None
        uncertainty = UncertaintySpec.none()
        if "uncertainty" in data:
            uncertainty = UncertaintySpec.from_mapping(top.get("uncertainty"))
            uncertainty.check_plant(plant)
        return cls(
            name, description, duration, shape, topology, size, gains, trajectory, positions,
            limits, disturbance, tuple(impulses), plant, nominal, uncertainty,
        )


def _check_segments(key: str, rows: Any) -> None:
    """At most :data:`MAX_SEGMENTS` segments, and the numbers of each ``[start_s, value,
    slope]`` finite and within their bounds (:data:`MAX_TIME_S`, :data:`MAX_DISTANCE_M`,
    :data:`MAX_SPEED_M_S`); the order of the starts is checked by
    :meth:`controller.trajectory.PiecewiseLinear.from_rows`."""
    if not isinstance(rows, list):
        return
    if len(rows) > MAX_SEGMENTS:
        raise ScenarioError(f"{key}: at most {MAX_SEGMENTS} segments, got {len(rows)}")
    for i, row in enumerate(rows):
        if not isinstance(row, list) or len(row) != 3:
            raise ScenarioError(f"{key}[{i}]: a segment is [start_s, value, slope], got "
                                f"{shown_value(row)}")
        start, value, slope = row
        check_number(f"{key}[{i}] start_s", start, -MAX_TIME_S, MAX_TIME_S)
        check_number(f"{key}[{i}] value", value, -MAX_DISTANCE_M, MAX_DISTANCE_M)
        check_number(f"{key}[{i}] slope", slope, -MAX_SPEED_M_S, MAX_SPEED_M_S)
