"""The ``[uncertainty]`` table (sil/experiment/uncertainty/spec.py): validation, round trip,
defaults and the builders of the models."""

from __future__ import annotations

import json
import math
import tomllib

import numpy as np
import pytest

from controller.params import QuadrotorParams
from sil.experiment.scenario import ScenarioError
from sil.experiment.uncertainty.dryden import low_altitude_scales
from sil.experiment.uncertainty.spec import LinkSpec, UncertaintySpec, WindSpec

TABLE = """
[uncertainty]
seed = 42
[uncertainty.mismatch]
mass = 0.2
arm_length = 0.05
inertia = 0.1
rotor_inertia = 0.1
[uncertainty.wind]
mean_m_s = [2.0, 1.0, 0.0]
w20_m_s = 5.0
altitude_m = 2.0
[uncertainty.noise]
position_std_m = 0.02
velocity_std_m_s = 0.05
angle_std_rad = 0.005
rate_std_rad_s = 0.01
position_bias_m = [0.1, 0.0, -0.1]
[uncertainty.link]
delay_ticks = 2
loss_probability = 0.1
"""


def _full() -> UncertaintySpec:
    return UncertaintySpec.from_mapping(tomllib.loads(TABLE)["uncertainty"])


def test_a_full_table_is_read() -> None:
    spec = _full()
    assert spec.seed == 42 and spec.mismatch.mass == 0.2 and spec.mismatch.inertia == 0.1
    assert spec.wind == WindSpec((2.0, 1.0, 0.0), 5.0, None, 2.0)
    assert spec.noise.position_bias_m == (0.1, 0.0, -0.1) and spec.noise.rate_std_rad_s == 0.01
    assert spec.link == LinkSpec(2, 0.1)
    assert not spec.is_none


def test_round_trip_through_the_mapping_and_json() -> None:
    spec = _full()
    mapping = spec.to_mapping()
    assert UncertaintySpec.from_mapping(mapping) == spec
    assert UncertaintySpec.from_mapping(json.loads(json.dumps(mapping))) == spec
    intensity = UncertaintySpec.from_mapping(
        {"wind": {"intensity_m_s": [1.0, 1.0, 0.5], "altitude_m": 3.0}})
    assert UncertaintySpec.from_mapping(intensity.to_mapping()) == intensity
    none = UncertaintySpec.none()
    assert UncertaintySpec.from_mapping(none.to_mapping()) == none


def test_defaults_are_no_uncertainty() -> None:
    assert UncertaintySpec.from_mapping({}) == UncertaintySpec.none() == UncertaintySpec()
    none = UncertaintySpec.none()
    assert none.is_none and none.seed == 0
    nominal = QuadrotorParams()
    assert none.plant(nominal, 1) is nominal
    assert none.gust(1, 0.01) is None and none.sensor(1) is None
    assert none.neighbour_link(1, 2) is None
    # a seed alone changes nothing
    assert UncertaintySpec.from_mapping({"seed": 7}).is_none


def test_the_builders_draw_per_uav_and_per_link() -> None:
    spec, nominal = _full(), QuadrotorParams()
    assert spec.plant(nominal, 1) == spec.plant(nominal, 1) != spec.plant(nominal, 2)
    assert 0.8 * nominal.mass_kg <= spec.plant(nominal, 3).mass_kg <= 1.2 * nominal.mass_kg
    gust = spec.gust(1, 0.01)
    assert gust is not None and gust.turbulence.scale_m == low_altitude_scales(2.0)
    assert np.array_equal(gust.sample(50), spec.gust(1, 0.01).sample(50))
    assert not np.array_equal(spec.gust(2, 0.01).sample(50), spec.gust(1, 0.01).sample(50))
    sensor = spec.sensor(1)
    assert sensor is not None and not np.array_equal(sensor.measure(np.zeros(12)), np.zeros(12))
    a, b = spec.neighbour_link(1, 2), spec.neighbour_link(2, 1)
    assert a is not None and b is not None
    assert [a.deliver(k, k) for k in range(200)] != [b.deliver(k, k) for k in range(200)]


def test_a_mean_wind_alone_is_exactly_the_mean() -> None:
    spec = UncertaintySpec.from_mapping({"wind": {"mean_m_s": [1.5, -0.5, 0.0]}})
    gust = spec.gust(1, 0.01)
    assert gust is not None
    assert np.array_equal(gust.sample(300), np.tile([1.5, -0.5, 0.0], (300, 1)))


def test_check_plant_refuses_a_mass_that_cannot_hover() -> None:
    spec = UncertaintySpec.from_mapping({"mismatch": {"mass": 0.8}})
    with pytest.raises(ScenarioError, match=r"^uncertainty\.mismatch\.mass: .*cannot hover"):
        spec.check_plant(QuadrotorParams())
    _full().check_plant(QuadrotorParams())


MAX_SEED = 2**63 - 1
BAD = [
    ({"sed": 1}, "uncertainty.sed: unknown key (allowed here: seed, mismatch, wind, noise, "
                 "link)"),
    ({"se\ned": 1}, "uncertainty.'se\\ned': unknown key"),
    ({"seed": -1}, f"uncertainty.seed: must be an integer >= 0 and <= {MAX_SEED}, got -1"),
    ({"seed": 2**63}, f"uncertainty.seed: must be an integer >= 0 and <= {MAX_SEED}, got "
                      f"{2**63}"),
    ({"seed": 1.0}, "uncertainty.seed: must be an integer >= 0"),
    ({"seed": True}, "uncertainty.seed: must be an integer >= 0"),
    ({"mismatch": 0.2}, "uncertainty.mismatch: must be a table"),
    ({"mismatch": {"weight": 0.1}}, "uncertainty.mismatch.weight: unknown key (allowed here: "
                                    "mass, arm_length, inertia, rotor_inertia)"),
    ({"mismatch": {"mass": 1.0}}, "uncertainty.mismatch.mass: must be >= 0 and < 1, got 1.0"),
    ({"mismatch": {"inertia": -0.1}}, "uncertainty.mismatch.inertia: must be >= 0 and < 1, got "
                                      "-0.1"),
    ({"mismatch": {"mass": "0.2"}}, "uncertainty.mismatch.mass: must be a number, got '0.2'"),
    ({"mismatch": {"mass": math.nan}}, "uncertainty.mismatch.mass: must be a finite number"),
    ({"wind": {"gusts": 1}}, "uncertainty.wind.gusts: unknown key (allowed here: mean_m_s, "
                             "w20_m_s, intensity_m_s, altitude_m, drag_area_m2)"),
    ({"wind": {"drag_area_m2": -0.1}}, "uncertainty.wind.drag_area_m2: must be >= 0.0 and "
                                       "<= 10.0, got -0.1"),
    ({"wind": {"mean_m_s": [1.0, 2.0]}}, "uncertainty.wind.mean_m_s: must be a list of 3 "
                                         "numbers, got [1.0, 2.0]"),
    ({"wind": {"mean_m_s": 3.0}}, "uncertainty.wind.mean_m_s: must be a list of 3 numbers"),
    ({"wind": {"mean_m_s": [200.0, 0.0, 0.0]}}, "uncertainty.wind.mean_m_s[0]: must be >= "
                                                "-100.0 and <= 100.0, got 200.0"),
    ({"wind": {"w20_m_s": 5.0}}, "uncertainty.wind.altitude_m: missing key (the turbulence's "
                                 "scale lengths need it, > 0 and <= 304.8 m)"),
    ({"wind": {"w20_m_s": -1.0, "altitude_m": 2.0}}, "uncertainty.wind.w20_m_s: must be >= 0.0 "
                                                     "and <= 100.0, got -1.0"),
    ({"wind": {"w20_m_s": 5.0, "intensity_m_s": [1, 1, 1], "altitude_m": 2.0}},
     "uncertainty.wind: give w20_m_s or intensity_m_s, not both"),
    ({"wind": {"intensity_m_s": [1, -1, 1], "altitude_m": 2.0}},
     "uncertainty.wind.intensity_m_s[1]: must be >= 0.0 and <= 100.0, got -1.0"),
    ({"wind": {"w20_m_s": 5.0, "altitude_m": 0.0}}, "uncertainty.wind.altitude_m: must be > "
                                                    "0.0 and <= 304.8, got 0.0"),
    ({"wind": {"w20_m_s": 5.0, "altitude_m": 400}}, "uncertainty.wind.altitude_m: must be > "
                                                    "0.0 and <= 304.8, got 400.0"),
    ({"noise": {"position_std": 0.1}}, "uncertainty.noise.position_std: unknown key"),
    ({"noise": {"angle_std_rad": 4.0}}, "uncertainty.noise.angle_std_rad: must be >= 0.0 and "
                                        f"<= {math.pi}, got 4.0"),
    ({"noise": {"velocity_std_m_s": -0.1}}, "uncertainty.noise.velocity_std_m_s: must be >= "
                                            "0.0 and <= 1000.0, got -0.1"),
    ({"noise": {"position_bias_m": "x"}}, "uncertainty.noise.position_bias_m: must be a list "
                                          "of 3 numbers, got 'x'"),
    ({"noise": {"rate_bias_rad_s": [0, 0, math.inf]}}, "uncertainty.noise.rate_bias_rad_s[2]: "
                                                       "must be a finite number, got inf"),
    ({"link": {"delay": 1}}, "uncertainty.link.delay: unknown key (allowed here: delay_ticks, "
                             "loss_probability)"),
    ({"link": {"delay_ticks": 1.5}}, "uncertainty.link.delay_ticks: must be an integer >= 0 "
                                     "and <= 100000, got 1.5"),
    ({"link": {"delay_ticks": -1}}, "uncertainty.link.delay_ticks: must be an integer >= 0 "
                                    "and <= 100000, got -1"),
    ({"link": {"delay_ticks": 100_001}}, "uncertainty.link.delay_ticks: must be an integer >= "
                                         "0 and <= 100000, got 100001"),
    ({"link": {"loss_probability": 1.0}}, "uncertainty.link.loss_probability: must be >= 0 and "
                                          "< 1, got 1.0"),
    ({"link": {"loss_probability": -0.5}}, "uncertainty.link.loss_probability: must be >= 0 "
                                           "and < 1, got -0.5"),
]


@pytest.mark.parametrize(("data", "message"), BAD, ids=[m.split(":")[0] for _, m in BAD])
def test_bad_input_is_refused_with_one_line_naming_the_key(data: dict, message: str) -> None:
    with pytest.raises(ScenarioError) as info:
        UncertaintySpec.from_mapping(data)
    text = str(info.value)
    assert text.startswith(message), text
    assert "\n" not in text and isinstance(info.value, ValueError)


def test_the_table_itself_must_be_a_table() -> None:
    with pytest.raises(ScenarioError, match=r"^uncertainty: must be a table$"):
        UncertaintySpec.from_mapping([1, 2])  # type: ignore[arg-type]
