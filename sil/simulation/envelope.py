"""The envelope in which the plant model is trusted: a vehicle outside it has crashed (the world
takes it out of the flight, :class:`sil.simulation.world_core.WorldCore`); and the size of a
vehicle, below which two of them touch (:func:`collision_distance_m`).

Two vehicles touch when their centres are closer than twice the vehicle's radius, its arm plus
a rotor.  The rotor is the largest one the arm carries (a quadrotor's neighbouring hubs are
``arm √2`` apart, so a rotor radius of ``arm / √2`` makes their discs touch): for the scenario's
0.23 m arm, a 0.163 m rotor (a 12.8-inch propeller; ArduPilot SITL's default quad has 0.35 m
discs, 0.175 m), a radius of 0.393 m and a collision distance of 0.785 m."""

from __future__ import annotations

import math

import numpy as np

from controller.params import QuadrotorParams
from interfaces.types import ANGLES, POSITION
from sil.experiment.scenario import Scenario, ScenarioError

__all__ = [
    "POSITION_ENVELOPE_M",
    "TILT_ENVELOPE_RAD",
    "TRACKING_ENVELOPE_M",
    "check_start",
    "collision_distance_m",
    "fleet_out_of_bounds",
    "state_out_of_bounds",
    "vehicle_radius_m",
]

#: Tilt beyond which a run is stopped: the model's Euler angles are singular at pi/2.
TILT_ENVELOPE_RAD = 0.5 * math.pi * 0.98
POSITION_ENVELOPE_M = 1000.0
#: Distance from its reference at which a vehicle is considered to have diverged.
TRACKING_ENVELOPE_M = 50.0


def vehicle_radius_m(plant: QuadrotorParams) -> float:
    """The radius of a quadrotor with ``plant``'s arm: the arm plus the largest rotor it
    carries (``arm / √2``, neighbouring discs touching) [m]."""
    return plant.arm_length_m * (1.0 + 1.0 / math.sqrt(2.0))


def collision_distance_m(plant: QuadrotorParams) -> float:
    """Two vehicles like ``plant`` touch below this distance of their centres [m]: twice
    :func:`vehicle_radius_m`."""
    return 2.0 * vehicle_radius_m(plant)


def state_out_of_bounds(state: np.ndarray, reference_m: np.ndarray | None = None) -> str:
    """A reason when a state has left the envelope the model is valid in, else ``""``.

    With ``reference_m`` a vehicle more than :data:`TRACKING_ENVELOPE_M` from its reference has
    diverged (it is taken out rather than fly on meaninglessly).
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


def fleet_out_of_bounds(
    states: np.ndarray, references_m: np.ndarray, tracked: np.ndarray,
    checked: np.ndarray | None = None,
) -> list[tuple[int, str]]:
    """Every vehicle outside the envelope and why, in order (empty: none).

    Every vehicle at once (a world checks its whole fleet every tick): the same verdicts as
    :func:`state_out_of_bounds` on each row, whose reason text it returns.

    Parameters
    ----------
    states : ndarray of shape (n, 12)
    references_m : ndarray of shape (n, 3)
        Each vehicle's reference position.
    tracked : ndarray of bool, shape (n,)
        Whether a vehicle's distance from its reference counts (not in failsafe, say).
    checked : ndarray of bool, shape (n,), optional
        The vehicles to check (default: all; a crashed one is not checked again).
    """
    error = states[:, POSITION] - references_m
    suspect = (
        ~np.isfinite(states).all(axis=1)
        | (np.abs(states[:, ANGLES][:, :2]).max(axis=1) > TILT_ENVELOPE_RAD)
        | (np.abs(states[:, POSITION]).max(axis=1) > POSITION_ENVELOPE_M)
        # A margin below the threshold: rounding never hides a vehicle from the exact test.
        | (tracked & ((error * error).sum(axis=1) > (TRACKING_ENVELOPE_M - 1e-6) ** 2))
    )
    if checked is not None:
        suspect &= checked
    out = []
    for i in np.flatnonzero(suspect):
        reason = state_out_of_bounds(states[i], references_m[i] if tracked[i] else None)
        if reason:
            out.append((int(i), reason))
    return out


def check_start(scenario: Scenario, n_uavs: int) -> None:
    """The formation holds ``n_uavs`` and no vehicle starts where it has already diverged.

    Raises
    ------
    ValueError
        A formation that cannot hold ``n_uavs``.
    sil.experiment.scenario.ScenarioError
        A start point farther from its UAV's reference at ``t = 0`` than a vehicle may be from
        its reference (:data:`TRACKING_ENVELOPE_M`): it would crash at once.
    """
    graph = scenario.formation(n_uavs)
    starts = scenario.initial_positions(n_uavs)
    for i in range(n_uavs):
        reference = scenario.trajectory.sample(0.0, graph.reference_offset(i)).position_m
        distance = float(np.linalg.norm(starts[i] - reference))
        if distance > TRACKING_ENVELOPE_M:
            raise ScenarioError(
                f"UAV {i + 1} starts {distance:.1f} m from its reference at t = 0, beyond the "
                f"{TRACKING_ENVELOPE_M:.0f} m at which a vehicle has diverged: check "
                f"[trajectory] and [initial] positions_m")
