"""Error handling, FMU state and instance management of the Quadrotor FMU wrapper."""

from __future__ import annotations

import math
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from fmu.plant import INPUT_NAMES, PlantError, QuadrotorPlant, open_fleet

PlantFactory = Callable[..., QuadrotorPlant]
HOVER = 0.65 * 9.81
DT = 0.01


def _drive(plant: QuadrotorPlant, ticks: int, start: int = 0) -> np.ndarray:
    port = plant.bind_inputs(["thrust", "torque_roll", "torque_pitch", "torque_yaw"])
    rows = []
    for k in range(start, start + ticks):
        t = k * DT
        port.set([HOVER * (1 + 0.05 * math.sin(t)), 0.01 * math.sin(3 * t), 0.01, 1e-3])
        plant.step(DT)
        rows.append(plant.read_outputs())
    return np.array(rows)


# ------------------------------------------------------------------ bad parameters


@pytest.mark.parametrize(
    ("name", "value"),
    [
        ("mass", 0.0),
        ("mass", -0.65),
        ("mass", math.nan),
        ("Ixx", 0.0),
        ("Iyy", -1e-3),
        ("Izz", 0.0),
        ("Jr", -1e-6),
        ("arm_length", 0.0),
        ("arm_length", -0.2),
        ("g", -9.81),
        ("h_internal", 0.0),
        ("h_internal", -1e-3),
        ("z0", math.inf),
    ],
)
def test_bad_parameter_is_rejected(make_plant: PlantFactory, name: str, value: float) -> None:
    with pytest.raises(PlantError, match=rf"\b{name}\b"):
        make_plant(parameters={name: value})
    # the failed instance was freed cleanly; a valid one still works
    plant = make_plant()
    plant.step(DT)
    assert plant.time == pytest.approx(DT)


def test_unknown_parameter_is_rejected(make_plant: PlantFactory) -> None:
    with pytest.raises(PlantError, match="massa"):
        make_plant(parameters={"massa": 1.0})


def test_h_internal_larger_than_step_is_rejected_in_step(make_plant: PlantFactory) -> None:
    plant = make_plant(parameters={"h_internal": 0.02, "z0": 1.0})
    before = plant.read_outputs()
    with pytest.raises(PlantError, match="h_internal"):
        plant.step(0.01)
    np.testing.assert_array_equal(plant.read_outputs(), before)
    assert plant.time == 0.0
    plant.step(0.02)  # a step at least h_internal long is fine
    assert plant.time == pytest.approx(0.02)


# ------------------------------------------------------------------ bad inputs


@pytest.mark.parametrize(
    ("name", "value"),
    [
        ("thrust", math.nan),
        ("thrust", math.inf),
        ("torque_yaw", -math.inf),
        ("rotor_speed_residual", math.nan),
        ("dist_x", math.inf),
        ("dist_pitch", math.nan),
    ],
)
def test_non_finite_input_is_refused(make_plant: PlantFactory, name: str, value: float) -> None:
    plant = make_plant(parameters={"z0": 2.0})
    _drive(plant, 10)
    before, t_before = plant.read_outputs(), plant.time
    port = plant.bind_inputs([name])
    port.set([value])
    with pytest.raises(PlantError, match=rf"\b{name}\b") as excinfo:
        plant.step(DT)
    assert "not finite" in str(excinfo.value)
    np.testing.assert_array_equal(plant.read_outputs(), before)
    assert plant.time == t_before
    # still usable once the input is finite again
    port.set([HOVER if name == "thrust" else 0.0])
    plant.step(DT)
    assert np.all(np.isfinite(plant.read_outputs()))
    assert plant.time == pytest.approx(t_before + DT)


def test_non_finite_result_restores_state(make_plant: PlantFactory) -> None:
    plant = make_plant(parameters={"z0": 1.0})
    _drive(plant, 5)
    before, t_before = plant.read_outputs(), plant.time
    port = plant.bind_inputs(["thrust"])
    port.set([1e308])  # finite input whose result overflows
    with pytest.raises(PlantError, match="non-finite"):
        plant.step(DT)
    np.testing.assert_array_equal(plant.read_outputs(), before)
    assert plant.time == t_before
    port.set([HOVER])
    plant.step(DT)
    assert np.all(np.isfinite(plant.read_outputs()))


@pytest.mark.parametrize("dt", [-0.01, math.nan, math.inf])
def test_invalid_step_size_is_rejected(make_plant: PlantFactory, dt: float) -> None:
    plant = make_plant()
    with pytest.raises(PlantError, match="communicationStepSize"):
        plant.step(dt)
    assert plant.time == 0.0


def test_input_port_validation(make_plant: PlantFactory) -> None:
    plant = make_plant()
    with pytest.raises(ValueError, match="not FMU inputs"):
        plant.bind_inputs(["thrust", "x"])
    with pytest.raises(ValueError, match="duplicate"):
        plant.bind_inputs(["thrust", "thrust"])
    port = plant.bind_inputs(["thrust", "dist_z"])
    with pytest.raises(ValueError):
        port.set([1.0, 2.0, 3.0])
    port.set(np.array([1.0, 2.0]))
    np.testing.assert_array_equal(plant.get(["thrust", "dist_z"]), [1.0, 2.0])


# ------------------------------------------------------------------ FMU state


def test_snapshot_restore_is_bit_exact(make_plant: PlantFactory) -> None:
    plant = make_plant(parameters={"z0": 3.0})
    full = plant.bind_inputs(INPUT_NAMES)
    full.set([HOVER, 0, 0, 0, 30.0, 0.01, 0, 0, 0.02, 0, 0])
    _drive(plant, 100)
    blob = plant.snapshot()
    t_snap = plant.time
    first = _drive(plant, 200, start=100)
    t_end = plant.time

    plant.restore(blob)
    assert plant.time == t_snap
    second = _drive(plant, 200, start=100)
    assert np.array_equal(first, second)
    assert plant.time == t_end

    other = make_plant(name="uav2")
    other.restore(blob)  # a state can be moved to another instance
    third = _drive(other, 200, start=100)
    assert np.array_equal(first, third)


def test_restore_rejects_garbage(make_plant: PlantFactory) -> None:
    plant = make_plant()
    with pytest.raises(PlantError, match="DeSerialize"):
        plant.restore(b"not a state")
    blob = bytearray(plant.snapshot())
    blob[0] ^= 0xFF
    with pytest.raises(PlantError):
        plant.restore(bytes(blob))
    plant.step(DT)


def test_instances_are_independent(make_plant: PlantFactory) -> None:
    a = make_plant(name="a", parameters={"z0": 5.0})
    b = make_plant(name="b", parameters={"z0": 5.0, "mass": 1.0})
    reference = make_plant(name="ref", parameters={"z0": 5.0})
    pa, pb, pr = (p.bind_inputs(["thrust"]) for p in (a, b, reference))
    pa.set([HOVER])
    pb.set([0.0])
    pr.set([HOVER])
    for _ in range(100):
        a.step(DT)
        b.step(DT)
        reference.step(DT)
    assert np.array_equal(a.read_outputs(), reference.read_outputs())
    assert a.read_outputs()[2] == pytest.approx(5.0, abs=1e-12)
    assert b.read_outputs()[2] == pytest.approx(5.0 - 9.81 / 2, abs=1e-9)


# ------------------------------------------------------------------ lifecycle


def test_close_is_idempotent_and_guards_calls(fmu_path: Path) -> None:
    with QuadrotorPlant(fmu_path) as plant:
        port = plant.bind_inputs(["thrust"])
        plant.step(DT)
    assert plant.closed
    plant.close()
    with pytest.raises(PlantError, match="closed"):
        plant.step(DT)
    with pytest.raises(PlantError, match="closed"):
        port.set([1.0])
    with pytest.raises(PlantError, match="closed"):
        plant.read_outputs()


def test_start_time(make_plant: PlantFactory) -> None:
    plant = make_plant(start_time=2.5)
    assert plant.time == 2.5
    plant.step(0.5)
    assert plant.time == 3.0


def test_open_fleet(fmu_path: Path) -> None:
    fleet = open_fleet(3, fmu_path, parameters=[{"z0": 1.0}, {"z0": 2.0}, {"z0": 3.0}])
    try:
        assert [p.name for p in fleet] == ["uav1", "uav2", "uav3"]
        assert [p.read_outputs()[2] for p in fleet] == [1.0, 2.0, 3.0]
        dirs = {p._slave.unzipDirectory for p in fleet}  # unzipped once
        assert len(dirs) == 1
        for p in fleet:
            p.step(DT)
    finally:
        for p in fleet:
            p.close()
    same = open_fleet(2, fmu_path, parameters={"mass": 1.0})
    try:
        assert all(p.get(["mass"])[0] == 1.0 for p in same)
    finally:
        for p in same:
            p.close()
    with pytest.raises(ValueError, match="parameter sets"):
        open_fleet(2, fmu_path, parameters=[{}])
    with pytest.raises(PlantError, match="mass"):
        open_fleet(2, fmu_path, parameters=[{}, {"mass": -1.0}])


def test_explicit_unzip_dir(fmu_path: Path, tmp_path: Path) -> None:
    with QuadrotorPlant(fmu_path, unzip_dir=tmp_path / "unz") as plant:
        plant.step(DT)
    assert (tmp_path / "unz" / "modelDescription.xml").is_file()
