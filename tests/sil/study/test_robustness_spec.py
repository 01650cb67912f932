"""A study's configuration: each sample's draw by its definition, --vary, study.json on resume."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from sil.experiment.uncertainty import seeds
from sil.study.robustness_spec import (
    SAMPLE_PURPOSE,
    StudyError,
    StudySpec,
    Vary,
    check_saved,
    load_study,
    save_study,
    study_from_options,
)

BASE = {"mismatch": {"mass": 0.1}, "wind": {"altitude_m": 2.0}}


def study(samples: int = 50, vary: tuple[str, ...] = ("wind.w20_m_s=0:6",
                                                      "link.delay_ticks=0:4"),
          **changes: object) -> StudySpec:
    options: dict = {"case": "2", "controllers": ("impc", "rmpc"), "samples": samples,
                     "seed": 7, "n_uavs": 3, "duration_s": None, "tuning": "default",
                     "uncertainty": BASE, "vary": vary}
    options.update(changes)
    return study_from_options(**options)  # type: ignore[arg-type]


def test_a_sample_is_its_own_stream_seed_first_then_each_vary_in_order() -> None:
    spec = study()
    rng = seeds.stream(7, SAMPLE_PURPOSE, 3)
    seed = int(rng.integers(0, seeds.MAX_SEED, endpoint=True))
    w20 = float(rng.uniform(0.0, 6.0))
    delay = int(rng.integers(0, 4, endpoint=True))
    table = spec.sample_mapping(3)
    assert table == {"seed": seed, "mismatch": {"mass": 0.1},
                     "wind": {"altitude_m": 2.0, "w20_m_s": w20},
                     "link": {"delay_ticks": delay}}
    assert spec.sample_draws(3) == {"vary.wind.w20_m_s": w20, "vary.link.delay_ticks": delay}
    built = spec.sample_spec(3)
    assert built.seed == seed and built.link.delay_ticks == delay and built.wind.w20_m_s == w20


def test_a_samples_draw_does_not_depend_on_the_number_of_samples_nor_their_order() -> None:
    small, large = study(samples=5), study(samples=500)
    assert [small.sample_mapping(s) for s in (4, 0, 2)] == [large.sample_mapping(s)
                                                           for s in (4, 0, 2)]
    assert len({large.sample_mapping(s)["seed"] for s in range(500)}) == 500


def test_integer_keys_are_drawn_as_integers_both_ends_included_reals_within_the_range() -> None:
    spec = study(samples=400)
    delays = [spec.sample_draws(s)["vary.link.delay_ticks"] for s in range(400)]
    winds = np.array([spec.sample_draws(s)["vary.wind.w20_m_s"] for s in range(400)])
    assert all(isinstance(d, int) for d in delays) and set(delays) == {0, 1, 2, 3, 4}
    assert winds.min() >= 0.0 and winds.max() < 6.0
    assert abs(winds.mean() - 3.0) < 0.35  # uniform on [0, 6): mean 3, sd of the mean 0.087


@pytest.mark.parametrize(("text", "named"), [
    ("wind.w20=0:1", "'wind.w20' is not a number of the [uncertainty] table"),
    ("link.loss_probability=0.3", "expected KEY=LOW:HIGH"),
    ("link.loss_probability=a:b", "LOW and HIGH must be numbers"),
    ("link.delay_ticks=0:1.5", "must be whole numbers"),
    ("mismatch.mass=0.3:0.1", "needs finite LOW <= HIGH"),
    ("wind.mean_m_s=0:3", "is not a number of the [uncertainty] table"),
    ("seed=0:3", "is not a number of the [uncertainty] table"),
])
def test_a_bad_vary_is_one_line_naming_it(text: str, named: str) -> None:
    with pytest.raises(StudyError) as caught:
        Vary.parse(text)
    assert named in str(caught.value) and text in str(caught.value)
    assert "\n" not in str(caught.value)


@pytest.mark.parametrize(("vary", "named"), [
    ("link.loss_probability=0:1.5", "uncertainty.link.loss_probability: must be >= 0 and < 1"),
    ("noise.position_std_m=-1:0", "uncertainty.noise.position_std_m"),
])
def test_a_range_the_table_refuses_is_refused_before_anything_flies(vary: str,
                                                                    named: str) -> None:
    with pytest.raises(StudyError, match=f"--vary {vary}") as caught:
        study(vary=(vary,))
    assert named in str(caught.value)


def test_turbulence_without_an_altitude_is_refused_naming_the_key() -> None:
    with pytest.raises(StudyError, match=r"uncertainty\.wind\.altitude_m"):
        study(uncertainty={}, vary=("wind.w20_m_s=0:6",))


@pytest.mark.parametrize(("changes", "named"), [
    ({"controllers": ("impc", "pid")}, "unknown controller 'pid'"),
    ({"controllers": ("impc", "impc")}, "named twice"),
    ({"tuning": "fast"}, "unknown tuning"),
    ({"case": "9"}, "no case 9"),
    ({"vary": ("mismatch.mass=0:0.1", "mismatch.mass=0:0.2")}, "varied twice"),
])
def test_a_study_that_cannot_run_is_one_line(changes: dict, named: str) -> None:
    with pytest.raises(StudyError, match=named):
        study(**changes)


def test_study_json_round_trips_and_a_different_study_is_refused_naming_what_differs(
        tmp_path: Path) -> None:
    spec = study()
    save_study(tmp_path, spec, "csv")
    assert load_study(tmp_path) == (spec, "csv")
    check_saved(tmp_path, spec, "csv")  # the same study resumes
    with pytest.raises(StudyError) as caught:
        check_saved(tmp_path, study(samples=60, vary=("wind.w20_m_s=0:5",)), "csv")
    text = str(caught.value)
    assert "samples 60 here, 50 in the directory" in text
    assert "vary wind.w20_m_s=0:5 here" in text and "\n" not in text
    with pytest.raises(StudyError, match="--format parquet here, csv in the directory"):
        check_saved(tmp_path, spec, "parquet")


@pytest.mark.parametrize("content", ["not json", json.dumps({"format": "other"}),
                                     json.dumps([1, 2]), json.dumps(
                                         {"format": "formation-sil robustness study",
                                          "version": 1, "rows": "csv", "study": {"case": 2}})])
def test_a_study_json_that_is_not_ours_is_one_line(tmp_path: Path, content: str) -> None:
    (tmp_path / "study.json").write_text(content)
    with pytest.raises(StudyError, match=r"not a study's configuration|another version"):
        load_study(tmp_path)
