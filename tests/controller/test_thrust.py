"""Eq. (18)-(19): thrust and attitude from the TS force, with saturation."""

from __future__ import annotations

import math

import numpy as np
import pytest

from controller.params import QuadrotorParams
from controller.thrust import force_to_thrust_attitude

PARAMS = QuadrotorParams()
MG = PARAMS.hover_thrust_n
U_MAX = PARAMS.max_thrust_n
TILT = 0.5


def body_z_in_world(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """``R e3`` with ``R = Rz(yaw) Ry(pitch) Rx(roll)`` (ZYX Euler), built from the factors."""
    cr, sr, cp, sp, cy, sy = (
        math.cos(roll),
        math.sin(roll),
        math.cos(pitch),
        math.sin(pitch),
        math.cos(yaw),
        math.sin(yaw),
    )
    Rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    Ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    Rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return Rz @ Ry @ Rx @ np.array([0.0, 0.0, 1.0])


def produced_force(thrust: float, roll: float, pitch: float, yaw: float) -> np.ndarray:
    return thrust * body_z_in_world(roll, pitch, yaw) - np.array([0.0, 0.0, MG])


def test_unsaturated_forces_are_realised_exactly() -> None:
    rng = np.random.default_rng(0)
    n_checked = 0
    for _ in range(400):
        force = np.array([*rng.uniform(-2.0, 2.0, 2), rng.uniform(-2.0, 3.0)])
        yaw = float(rng.uniform(-math.pi, math.pi))
        out = force_to_thrust_attitude(force, yaw, PARAMS, TILT)
        vertical = force[2] + MG
        inside = math.hypot(force[0], force[1]) < vertical * math.tan(TILT) and (
            np.linalg.norm([force[0], force[1], vertical]) < U_MAX
        )
        if not inside:
            continue
        n_checked += 1
        assert not out.saturated
        np.testing.assert_allclose(out.realized_force_n, force, atol=1e-12)
        np.testing.assert_allclose(
            produced_force(out.thrust_n, out.roll_rad, out.pitch_rad, yaw), force, atol=1e-12
        )
        assert out.thrust_n == pytest.approx(math.sqrt(force[0] ** 2 + force[1] ** 2 + vertical**2))
    assert n_checked > 100


def test_saturation_bounds_thrust_and_tilt_and_force_is_consistent() -> None:
    rng = np.random.default_rng(1)
    n_saturated = 0
    for _ in range(1000):
        force = rng.uniform(-12.0, 12.0, 3)  # far beyond what the vehicle can do
        yaw = float(rng.uniform(-math.pi, math.pi))
        out = force_to_thrust_attitude(force, yaw, PARAMS, TILT)
        n_saturated += out.saturated
        assert 0.0 <= out.thrust_n <= U_MAX + 1e-12
        tilt = math.acos(max(-1.0, min(1.0, math.cos(out.roll_rad) * math.cos(out.pitch_rad))))
        assert tilt <= TILT + 1e-12
        # Whatever was requested, the returned force is what this thrust and attitude produce.
        np.testing.assert_allclose(
            produced_force(out.thrust_n, out.roll_rad, out.pitch_rad, yaw),
            out.realized_force_n,
            atol=1e-9,
        )
        realised = out.realized_force_n
        # The vertical part is kept as far as the thrust range allows ...
        assert realised[2] + MG == pytest.approx(min(max(force[2] + MG, 0.0), U_MAX), abs=1e-12)
        # ... and the horizontal part keeps its direction, only shortened.
        h_req, h_out = force[:2], realised[:2]
        assert np.linalg.norm(h_out) <= np.linalg.norm(h_req) + 1e-12
        if np.linalg.norm(h_out) > 1e-9:
            cosine = h_req @ h_out / (np.linalg.norm(h_req) * np.linalg.norm(h_out))
            assert cosine == pytest.approx(1.0, abs=1e-12)
        if not out.saturated:
            np.testing.assert_allclose(realised, force, atol=1e-12)
    assert n_saturated > 500


def test_corner_cases() -> None:
    # Free fall requested: no thrust, level, realised force -m g.
    out = force_to_thrust_attitude(np.array([1.0, -1.0, -2.0 * MG]), 0.3, PARAMS, TILT)
    assert out.thrust_n == 0.0 and out.saturated
    np.testing.assert_allclose(out.realized_force_n, [0.0, 0.0, -MG])
    # Hover.
    out = force_to_thrust_attitude(np.zeros(3), 1.0, PARAMS, TILT)
    assert out.thrust_n == pytest.approx(MG) and not out.saturated
    assert out.roll_rad == pytest.approx(0.0, abs=1e-15)
    assert out.pitch_rad == pytest.approx(0.0, abs=1e-15)
    # Full vertical thrust leaves nothing for the horizontal.
    out = force_to_thrust_attitude(np.array([2.0, 0.0, U_MAX]), 0.0, PARAMS, TILT)
    assert out.thrust_n == pytest.approx(U_MAX)
    np.testing.assert_allclose(out.realized_force_n, [0.0, 0.0, U_MAX - MG], atol=1e-12)
    # Yaw compensation: a +x force at yaw pi/2 is a roll (to the body's right), not a pitch.
    out = force_to_thrust_attitude(np.array([0.5, 0.0, 0.0]), math.pi / 2, PARAMS, TILT)
    assert out.pitch_rad == pytest.approx(0.0, abs=1e-12)
    assert out.roll_rad > 0.0
