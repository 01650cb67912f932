"""The uncertainty of a scenario reaches the flight where it acts (issue 25): the drawn plants
and the wind in the world, the sensor noise and the links in each controller; the same seed
flies the same flight, and no uncertainty flies the nominal one bit for bit."""

from __future__ import annotations

import argparse
import subprocess

import numpy as np
import pytest
from sil_processes import SIL

from controller.tunings import get_tuning
from sil.cli.uncertainty_args import add_uncertainty_arguments, uncertainty_mapping
from sil.experiment.scenario_files import load_case
from sil.experiment.uncertainty import seeds
from sil.experiment.uncertainty.options import format_table, parse_table, to_flags
from sil.experiment.uncertainty.spec import UncertaintySpec
from sil.experiment.uncertainty.wind_force import AIR_DENSITY_KG_M3, wind_acceleration
from sil.simulation.closed_loop import fly_in_process
from sil.simulation.controller_core import ControllerCore
from sil.simulation.perception import Perception
from sil.simulation.world_core import WorldCore

TUNING = get_tuning("default")
ALL = {"seed": 11, "mismatch": {"mass": 0.2, "inertia": 0.1},
       "wind": {"mean_m_s": [3.0, -1.0, 0.0], "w20_m_s": 4.0, "altitude_m": 2.0},
       "noise": {"position_std_m": 0.01, "velocity_std_m_s": 0.02},
       "link": {"delay_ticks": 2, "loss_probability": 0.2}}


def _spec(table: dict) -> UncertaintySpec:
    return UncertaintySpec.from_mapping(table)


# ------------------------------------------------------------------ the wind's force
def test_the_wind_force_is_the_drag_it_adds() -> None:
    v = np.array([1.0, -2.0, 0.5])
    assert np.array_equal(wind_acceleration(np.zeros(3), v, 0.65), np.zeros(3))  # calm: none
    w = np.array([4.0, 3.0, 0.0])  # |w| = 5: a hovering vehicle gets the wind's whole drag
    hover = wind_acceleration(w, np.zeros(3), 0.65, 0.02)
    assert np.allclose(hover, 0.5 * AIR_DENSITY_KG_M3 * 0.02 * 5.0 * w / 0.65)
    drag = lambda u: 0.5 * AIR_DENSITY_KG_M3 * 0.02 * np.linalg.norm(u) * u / 0.65  # noqa: E731
    assert np.allclose(wind_acceleration(w, v, 0.65, 0.02), drag(w - v) - drag(-v))
    small = wind_acceleration(1e-6 * w, v, 0.65, 0.02)  # continuous at W = 0
    assert np.linalg.norm(small) < 1e-5


def test_the_world_loads_each_vehicle_with_its_wind_on_its_true_mass() -> None:
    spec = _spec({"seed": 4, "mismatch": {"mass": 0.2},
                  "wind": {"mean_m_s": [5.0, 0.0, 0.0]}})  # no turbulence: the mean exactly
    scenario = load_case("2").with_uncertainty(spec)
    world = WorldCore(scenario, TUNING, 3, "impc")
    try:
        fleet = world._fleet
        fleet._apply_disturbances(0.0, 0.0)  # the states at t = 0: at rest
        for i, plant in enumerate(world._plants):
            true = spec.plant(scenario.plant, i + 1)
            assert plant.get(["mass"])[0] == true.mass_kg != scenario.plant.mass_kg
            extra = plant.get(["dist_x", "dist_y", "dist_z"]) - scenario.disturbance_at(0.0)[3:]
            expected = wind_acceleration(np.array([5.0, 0.0, 0.0]), np.zeros(3), true.mass_kg)
            assert np.allclose(extra, expected, rtol=1e-12, atol=0.0)
    finally:
        world.close()


# ------------------------------------------------------------------ what a controller sees
def test_a_controller_sees_its_own_noise_and_its_neighbours_broadcasts() -> None:
    spec = _spec({"seed": 5, "noise": {"position_std_m": 0.1}})
    truth = {j: np.full(12, float(j)) for j in (1, 2, 3)}
    one, two = Perception(1, (1, 2, 3), spec), Perception(2, (1, 2, 3), spec)
    seen_by_1, seen_by_2 = one.perceive(0, truth), two.perceive(0, truth)
    for j in (1, 2, 3):  # UAV j's noise, from j's own stream, whoever receives it
        expected = spec.sensor(j).measure(truth[j])
        assert np.array_equal(seen_by_1[j], expected)
        assert np.array_equal(seen_by_2[j], expected)
    assert not np.array_equal(seen_by_1[1], truth[1])
    assert Perception(1, (1, 2), UncertaintySpec.none()).is_identity


def test_a_delayed_link_holds_the_neighbour_of_d_ticks_ago_and_nothing_before() -> None:
    spec = _spec({"link": {"delay_ticks": 2}})
    view = Perception(1, (1, 2), spec)
    held = [view.perceive(k, {1: np.full(12, k), 2: np.full(12, 10.0 + k)}) for k in range(5)]
    assert [h[2] is None for h in held] == [True, True, False, False, False]
    assert [h[2][0] for h in held[2:]] == [10.0, 11.0, 12.0]
    assert [h[1][0] for h in held] == [0, 1, 2, 3, 4]  # its own state: no link


def test_a_neighbour_not_yet_heard_of_is_left_out_of_the_consensus() -> None:
    scenario = load_case("2")
    delayed = scenario.with_uncertainty(_spec({"link": {"delay_ticks": 3}}))
    states = np.array([np.r_[p, np.zeros(9)] for p in scenario.initial_positions(3)])
    states[1, :3] += 5.0  # far from its place: the consensus term would pull UAV 1
    plain = ControllerCore(1, 3, scenario, TUNING, "impc")
    cores = [ControllerCore(1, 3, delayed, TUNING, "impc") for _ in range(2)]
    plain.on_state_batch(0, states)
    lonely = cores[0].on_state_batch(0, states)  # heard of no neighbour yet
    absent = ControllerCore(1, 3, scenario, TUNING, "impc")
    crashed = absent.on_state_batch(0, states, [False, True, True])
    assert lonely[-1].payload == crashed[-1].payload  # as if both neighbours were gone
    assert plain.last_output.target != cores[0].last_output.target


# ------------------------------------------------------------------ flights
def test_the_same_seed_flies_the_same_flight_and_another_seed_another() -> None:
    scenario = load_case("2")
    flights = [fly_in_process(scenario.with_uncertainty(_spec({**ALL, "seed": seed})),
                              TUNING, 3, "impc", duration_s=1.5) for seed in (11, 11, 12)]
    assert np.array_equal(flights[0].states, flights[1].states)
    assert np.array_equal(flights[0].targets, flights[1].targets)
    assert not np.array_equal(flights[0].states[1:], flights[2].states[1:])


def test_no_uncertainty_flies_the_nominal_flight_bit_for_bit() -> None:
    scenario = load_case("2")
    nominal = fly_in_process(scenario, TUNING, 3, "impc", duration_s=1.0)
    seeded = fly_in_process(scenario.with_uncertainty(UncertaintySpec(seed=99)), TUNING, 3,
                            "impc", duration_s=1.0)  # a seed alone draws nothing
    assert np.array_equal(nominal.states, seeded.states)
    assert np.array_equal(nominal.targets, seeded.targets)


# ------------------------------------------------------------------ flags
def test_the_flags_give_the_table_and_a_world_gets_it_back_exactly() -> None:
    parser = argparse.ArgumentParser()
    add_uncertainty_arguments(parser)
    args = parser.parse_args(["--seed", "7", "--mismatch", "0.1", "--wind",
                              "mean_m_s=1:2:0.1,w20_m_s=3,altitude_m=2", "--noise",
                              "position_std_m=0.01,position_bias_m=0.1:0:0", "--link-loss",
                              "0.3"])
    mapping = uncertainty_mapping(args)
    assert mapping == {
        "seed": 7, "mismatch": dict.fromkeys(("mass", "arm_length", "inertia",
                                              "rotor_inertia"), 0.1),
        "wind": {"mean_m_s": [1.0, 2.0, 0.1], "w20_m_s": 3.0, "altitude_m": 2.0},
        "noise": {"position_std_m": 0.01, "position_bias_m": [0.1, 0.0, 0.0]},
        "link": {"loss_probability": 0.3}}
    assert uncertainty_mapping(parser.parse_args(to_flags(mapping))) == mapping
    for table in mapping.values():
        if isinstance(table, dict):
            assert parse_table(format_table(table)) == table
    assert uncertainty_mapping(parser.parse_args([])) is None
    spec = UncertaintySpec.none().overridden(mapping)
    assert spec.overridden({"wind": {"w20_m_s": 1.0}}).wind.mean_m_s == (1.0, 2.0, 0.1)


@pytest.mark.parametrize("argv", [["--wind", "foo"], ["--noise", "a=1,a=2"],
                                  ["--mismatch", "x"], ["--seed", "-1"], ["--link-delay", "1.5"]])
def test_a_bad_flag_is_an_argparse_error(argv: list[str]) -> None:
    parser = argparse.ArgumentParser(exit_on_error=False)
    add_uncertainty_arguments(parser)
    with pytest.raises(argparse.ArgumentError):
        parser.parse_args(argv)


def test_each_model_draws_from_its_own_stream() -> None:
    spec = _spec(ALL)
    first = spec.sensor(1).measure(np.zeros(12))
    rng = seeds.stream(11, seeds.NOISE, 1)
    expected = spec.noise.std_vector() * rng.standard_normal(12) + spec.noise.bias_vector()
    assert np.array_equal(first, expected)


@pytest.mark.parametrize("argv, says", [
    (["world", "--autopilot-physics", "ardupilot", "--wind", "mean_m_s=1:0:0"],
     "not modelled with --autopilot-physics"),
    (["run", "--vehicle-links", "--noise", "position_std_m=0.1"], "act in sil's controllers"),
    (["world", "--mavlink", "--link-loss", "0.1"], "act in sil's controllers"),
    (["run", "--inprocess", "--link-loss", "1.5"],
     "uncertainty.link.loss_probability: must be >= 0 and < 1, got 1.5"),
])
def test_uncertainty_a_run_would_not_apply_is_refused_in_one_line(argv: list[str],
                                                                   says: str) -> None:
    done = subprocess.run([*SIL, *argv], capture_output=True, text=True, timeout=60)
    assert done.returncode == 2
    assert says in done.stderr and len(done.stderr.strip().splitlines()) == 1, done.stderr
