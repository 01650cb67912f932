"""Physics of the Quadrotor FMU against closed forms and an independent scipy model."""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from fmu.plant import INPUT_NAMES, OUTPUT_NAMES, InputPort, QuadrotorPlant

M, L, IX, IY, IZ, JR, G = 0.65, 0.23, 7.5e-3, 7.5e-3, 1.3e-2, 6e-5, 9.81
DT = 0.01

PlantFactory = Callable[..., QuadrotorPlant]


def reference_rhs(x: np.ndarray, u: np.ndarray) -> np.ndarray:
    """The quadrotor equations, written independently of the C model."""
    _, _, _, vx, vy, vz, phi, theta, psi, p, q, r = x
    u1, u2, u3, u4, om, d1, d2, d3, d4, d5, d6 = u
    a1, a2, a3 = L / IX, L / IY, 1.0 / IZ
    b1, b2, b3, b4, b5 = (IY - IZ) / IX, JR / IX, (IZ - IX) / IY, JR / IY, (IX - IY) / IZ
    cphi, sphi = math.cos(phi), math.sin(phi)
    cth, sth = math.cos(theta), math.sin(theta)
    cpsi, spsi = math.cos(psi), math.sin(psi)
    return np.array(
        [
            vx,
            vy,
            vz,
            u1 * (cphi * sth * cpsi + sphi * spsi) / M + d4,
            u1 * (cphi * sth * spsi - sphi * cpsi) / M + d5,
            u1 * cphi * cth / M - G + d6,
            p,
            q,
            r,
            a1 * u2 + b1 * q * r + b2 * om * q + d1,
            a2 * u3 + b3 * p * r - b4 * om * p + d2,
            a3 * u4 + b5 * p * q + d3,
        ]
    )


def reference_step(x: np.ndarray, u: np.ndarray, dt: float) -> np.ndarray:
    sol = solve_ivp(
        lambda _t, y: reference_rhs(y, u),
        (0.0, dt),
        x,
        method="DOP853",
        rtol=1e-10,
        atol=1e-12,
    )
    assert sol.success
    return sol.y[:, -1]


def full_port(plant: QuadrotorPlant) -> InputPort:
    return plant.bind_inputs(INPUT_NAMES)


def test_initial_outputs_follow_initial_position(make_plant: PlantFactory) -> None:
    plant = make_plant(parameters={"x0": 1.5, "y0": -2.0, "z0": 3.25})
    expected = np.zeros(12)
    expected[:3] = [1.5, -2.0, 3.25]
    np.testing.assert_array_equal(plant.read_outputs(), expected)
    assert plant.time == 0.0


def test_hover_holds_position(make_plant: PlantFactory) -> None:
    plant = make_plant(parameters={"x0": 1.0, "y0": 2.0, "z0": 5.0})
    port = plant.bind_inputs(["thrust", "torque_roll", "torque_pitch", "torque_yaw"])
    port.set([M * G, 0.0, 0.0, 0.0])
    out = np.empty(12)
    for _ in range(1000):  # 10 s
        plant.step(DT)
        plant.read_outputs(out)
    expected = np.zeros(12)
    expected[:3] = [1.0, 2.0, 5.0]
    np.testing.assert_allclose(out, expected, rtol=0, atol=1e-9)
    assert plant.time == pytest.approx(10.0, abs=1e-9)


def test_free_fall_matches_closed_form(make_plant: PlantFactory) -> None:
    z0 = 100.0
    plant = make_plant(parameters={"z0": z0})
    for k in range(1, 301):
        plant.step(DT)
        t = k * DT
        z, vz = plant.read_outputs()[[2, 5]]
        assert z == pytest.approx(z0 - G * t * t / 2, abs=1e-9)
        assert vz == pytest.approx(-G * t, abs=1e-9)


def test_constant_roll_input_from_rest(make_plant: PlantFactory) -> None:
    u2 = 0.01
    plant = make_plant()
    plant.bind_inputs(["thrust", "torque_roll"]).set([M * G, u2])
    a1 = L / IX
    for k in range(1, 21):  # 0.2 s, angles stay small
        plant.step(DT)
        t = k * DT
        out = plant.read_outputs()
        assert out[6] == pytest.approx(a1 * u2 * t * t / 2, rel=1e-12)
        assert out[9] == pytest.approx(a1 * u2 * t, rel=1e-12)
        assert out[7] == 0.0 and out[8] == 0.0


def _manoeuvre_inputs(t: float) -> np.ndarray:
    return np.array(
        [
            M * G * (1.0 + 0.1 * math.sin(2 * math.pi * 0.5 * t)),
            0.05 * math.sin(2 * math.pi * 0.7 * t),
            0.04 * math.cos(2 * math.pi * 0.3 * t),
            0.002 + 0.001 * math.sin(1.3 * t),
            40.0 + 20.0 * math.sin(t),
            0.2 * math.sin(0.9 * t),
            -0.1 * math.cos(1.1 * t),
            0.05 * math.sin(0.4 * t),
            0.3 * math.sin(0.5 * t),
            -0.2 * math.cos(0.6 * t),
            0.1 * math.sin(0.8 * t),
        ]
    )


def test_manoeuvre_matches_scipy(make_plant: PlantFactory) -> None:
    plant = make_plant(parameters={"z0": 10.0})
    port = full_port(plant)
    x = np.zeros(12)
    x[2] = 10.0
    max_err = 0.0
    for k in range(500):  # 5 s, inputs piecewise constant per communication step
        u = _manoeuvre_inputs(k * DT)
        port.set(u)
        plant.step(DT)
        x = reference_step(x, u, DT)
        max_err = max(max_err, float(np.max(np.abs(plant.read_outputs() - x))))
    assert max_err < 1e-6
    # the manoeuvre is genuinely nonlinear: noticeable attitude and yaw excursions
    assert abs(x[8]) > 0.5 and np.max(np.abs(x[6:8])) > 0.01


def _constant_inputs() -> np.ndarray:
    u = _manoeuvre_inputs(0.3)
    u[3] = 0.003
    return u


@pytest.mark.parametrize("dt", [0.001, 0.0123, 0.05, 0.1])
def test_any_communication_step_size(make_plant: PlantFactory, dt: float) -> None:
    plant = make_plant()
    u = _constant_inputs()
    full_port(plant).set(u)
    n = round(0.5 / dt)
    for _ in range(n):
        plant.step(dt)
    expected = reference_step(np.zeros(12), u, n * dt)
    np.testing.assert_allclose(plant.read_outputs(), expected, rtol=0, atol=1e-8)
    assert plant.time == pytest.approx(n * dt, rel=1e-12)


def test_variable_communication_steps(make_plant: PlantFactory) -> None:
    plant = make_plant()
    u = _constant_inputs()
    full_port(plant).set(u)
    steps = np.random.default_rng(7).uniform(0.001, 0.05, size=40)
    for dt in steps:
        plant.step(float(dt))
    expected = reference_step(np.zeros(12), u, float(np.sum(steps)))
    np.testing.assert_allclose(plant.read_outputs(), expected, rtol=0, atol=1e-8)
    assert plant.time == pytest.approx(float(np.sum(steps)), rel=1e-12)


def test_coarser_internal_step_is_still_accurate(make_plant: PlantFactory) -> None:
    plant = make_plant(parameters={"h_internal": 0.005})
    u = _constant_inputs()
    full_port(plant).set(u)
    for _ in range(50):
        plant.step(0.01)
    expected = reference_step(np.zeros(12), u, 0.5)
    np.testing.assert_allclose(plant.read_outputs(), expected, rtol=0, atol=1e-6)


def test_custom_parameters_are_used(make_plant: PlantFactory) -> None:
    plant = make_plant(parameters={"mass": 1.3, "g": 3.71})
    plant.bind_inputs(["thrust"]).set([1.3 * 3.71])  # hover on Mars
    for _ in range(100):
        plant.step(DT)
    assert np.max(np.abs(plant.read_outputs())) < 1e-12


def test_output_order(make_plant: PlantFactory) -> None:
    plant = make_plant(parameters={"x0": 1.0, "y0": 2.0, "z0": 3.0})
    values = plant.get(OUTPUT_NAMES)
    np.testing.assert_array_equal(values, plant.read_outputs())
