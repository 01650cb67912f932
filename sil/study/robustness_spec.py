"""A robustness study's configuration and each sample's uncertainty (``sil study robustness``).

Definition
----------
A study (:class:`StudySpec`) flies ``samples`` draws of the uncertainty with each of its
controllers (common random numbers: sample ``s`` is the same draw for every controller).
Sample ``s``'s ``[uncertainty]`` table is the study's base table (the ``--mismatch``, ``--wind``,
``--noise``, ``--link-*`` options; no seed) with

- ``seed`` = the first draw of the sample's stream, an integer in ``[0, MAX_SEED]``;
- for each ``--vary KEY=LOW:HIGH``, in the order given, the next draw of the same stream:
  uniform on ``[LOW, HIGH)`` for a key holding a real number, uniform on the integers
  ``LOW..HIGH`` (both included) for one holding an integer (``link.delay_ticks``);

where the sample's stream is :func:`sil.experiment.uncertainty.seeds.stream` ``(study seed,
"study.sample", s)``: a sample's draw depends on nothing but the study seed and its index (not
on the number of samples, the order they are flown in, or the worker).  A ``KEY`` is a dotted
key of the ``[uncertainty]`` table holding one number (``mismatch.mass``, ``wind.w20_m_s``,
``noise.position_std_m``, ``link.loss_probability``, ...).

The study is saved as ``DIR/study.json``; a study started again into the same directory must
be the same study (:func:`check_saved`), or it is refused in one line naming what differs.
"""

from __future__ import annotations

import copy
import dataclasses
import json
import math
import types
import typing
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from sil.experiment.uncertainty import seeds
from sil.experiment.uncertainty.spec import UncertaintySpec

__all__ = ["MAX_SAMPLES", "SAMPLE_PURPOSE", "STUDY_FILE", "StudyError", "StudySpec", "Vary",
           "check_saved", "controllers_of", "load_study", "save_study", "study_from_options"]

#: The purpose of a sample's stream (:func:`sil.experiment.uncertainty.seeds.stream`).
SAMPLE_PURPOSE = "study.sample"
#: The study's configuration in its directory.
STUDY_FILE = "study.json"
#: What ``study.json`` says it is (a file without it is not ours).
_FORMAT = "formation-sil robustness study"
_VERSION = 1
#: A study.json larger than this is not one.
_MAX_STUDY_BYTES = 1 << 20
#: The most samples of a study (a row each per controller).
MAX_SAMPLES = 10_000_000
#: The ``[uncertainty]`` sub-tables whose numbers ``--vary`` may draw.
_TABLES = ("mismatch", "wind", "noise", "link")


class StudyError(ValueError):
    """A study that cannot run as given: one line naming the option or file."""

    def __init__(self, message: str) -> None:
        super().__init__(" ".join(str(message).split()))


def _number_keys() -> dict[str, type]:
    """Every dotted key of ``[uncertainty]`` holding one number, with its type (int, float)."""
    spec = UncertaintySpec.none()
    keys: dict[str, type] = {}
    for table in _TABLES:
        value = getattr(spec, table)
        for name, hint in typing.get_type_hints(type(value)).items():
            union = typing.get_origin(hint) in (typing.Union, types.UnionType)
            args = set(typing.get_args(hint)) - {type(None)} if union else {hint}
            if args == {int}:
                keys[f"{table}.{name}"] = int
            elif args == {float}:
                keys[f"{table}.{name}"] = float
    return keys


@dataclass(frozen=True)
class Vary:
    """One ``--vary KEY=LOW:HIGH``: a number of the ``[uncertainty]`` table drawn per sample.

    Attributes
    ----------
    key : str
        Dotted key, e.g. ``wind.w20_m_s``.
    low, high : float
        The range (``low <= high``); for an integer key, whole numbers, both included.
    integer : bool
        Whether the key holds an integer (drawn as one).
    """

    key: str
    low: float
    high: float
    integer: bool = False

    @property
    def column(self) -> str:
        """Its column in the table: ``vary.<KEY>``."""
        return f"vary.{self.key}"

    @classmethod
    def parse(cls, text: str) -> Vary:
        """``KEY=LOW:HIGH`` as a :class:`Vary` (the values are checked by the study).

        Raises
        ------
        StudyError
            Not of that form, an unknown key, or a range that is not ``LOW <= HIGH``.
        """
        where = f"--vary {text!r}"
        key, equals, bounds = text.partition("=")
        low_text, colon, high_text = bounds.partition(":")
        if not equals or not colon:
            raise StudyError(f"{where}: expected KEY=LOW:HIGH, e.g. wind.w20_m_s=0:6")
        key = key.strip()
        kinds = _number_keys()
        if key not in kinds:
            raise StudyError(f"{where}: {key!r} is not a number of the [uncertainty] table "
                             f"(one of {', '.join(sorted(kinds))})")
        integer = kinds[key] is int
        try:
            low, high = (int(low_text) if integer else float(low_text),
                         int(high_text) if integer else float(high_text))
        except ValueError:
            kind = "whole numbers" if integer else "numbers"
            raise StudyError(f"{where}: LOW and HIGH must be {kind}") from None
        if not (math.isfinite(low) and math.isfinite(high) and low <= high):
            raise StudyError(f"{where}: needs finite LOW <= HIGH, got {low_text}:{high_text}")
        return cls(key, low, high, integer)

    def draw(self, rng: Any) -> float | int:
        """One value from ``rng`` (a :class:`numpy.random.Generator`)."""
        if self.integer:
            return int(rng.integers(int(self.low), int(self.high), endpoint=True))
        return float(rng.uniform(self.low, self.high))

    def text(self) -> str:
        """As on the command line (``KEY=LOW:HIGH``, a whole number without its ``.0``)."""
        return f"{self.key}={_number_text(self.low)}:{_number_text(self.high)}"


def _number_text(value: float) -> str:
    return str(int(value)) if float(value).is_integer() else repr(float(value))


def _with_value(table: Mapping[str, Any], key: str, value: float | int) -> dict[str, Any]:
    """A deep copy of ``table`` with the dotted ``key`` set to ``value``."""
    out = copy.deepcopy(dict(table))
    head, _, leaf = key.partition(".")
    sub = out.get(head)
    out[head] = {**(sub if isinstance(sub, Mapping) else {}), leaf: value}
    return out


@dataclass(frozen=True)
class StudySpec:
    """The configuration of one study (what ``DIR/study.json`` holds).

    Attributes
    ----------
    case : str
        The packaged case flown (``"2"``).
    controllers : tuple of str
        Each flies every sample.
    samples : int
        Samples ``0 .. samples - 1``.
    seed : int
        The study's seed (each sample's uncertainty seed is drawn from it).
    n_uavs : int
    duration_s : float or None
        Simulated seconds of each flight (``None``: the case's).
    tuning : str
    uncertainty : dict
        The base ``[uncertainty]`` table, without ``seed``.
    vary : tuple of Vary
    """

    case: str
    controllers: tuple[str, ...]
    samples: int
    seed: int
    n_uavs: int = 3
    duration_s: float | None = None
    tuning: str = "default"
    uncertainty: dict[str, Any] = field(default_factory=dict)
    vary: tuple[Vary, ...] = ()

    # ------------------------------------------------------------ samples
    def sample_mapping(self, sample: int) -> dict[str, Any]:
        """Sample ``sample``'s ``[uncertainty]`` table: the base, its seed and its draws."""
        rng = seeds.stream(self.seed, SAMPLE_PURPOSE, sample)
        table: dict[str, Any] = {**copy.deepcopy(self.uncertainty),
                                 "seed": int(rng.integers(0, seeds.MAX_SEED, endpoint=True))}
        for vary in self.vary:
            table = _with_value(table, vary.key, vary.draw(rng))
        return table

    def sample_draws(self, sample: int) -> dict[str, float | int]:
        """Sample ``sample``'s value of each varied key, by column (``vary.<KEY>``)."""
        table = self.sample_mapping(sample)
        return {v.column: table[v.key.split(".")[0]][v.key.split(".")[1]] for v in self.vary}

    def sample_spec(self, sample: int) -> UncertaintySpec:
        """Sample ``sample``'s uncertainty, validated (``ScenarioError`` naming the key)."""
        return UncertaintySpec.from_mapping(self.sample_mapping(sample))

    # ------------------------------------------------------------ checks
    def check(self) -> None:
        """Refuse a study that cannot run, in one line.

        Every value is checked, and the base table with each varied key at either end of its
        range (every sample lies between them) through ``UncertaintySpec.from_mapping``.

        Raises
        ------
        StudyError
        """
        from controller.registry import CONTROLLER_KINDS
        from controller.tunings import TUNING_NAMES
        from sil.experiment.scenario_files import load_case

        try:
            load_case(self.case)
        except ValueError as exc:
            raise StudyError(f"--case: {exc}") from None
        if not self.controllers:
            raise StudyError("--controllers: give at least one")
        for name in self.controllers:
            if name not in CONTROLLER_KINDS:
                raise StudyError(f"--controllers: unknown controller {name!r} (known: "
                                 f"{', '.join(CONTROLLER_KINDS)})")
        if len(set(self.controllers)) != len(self.controllers):
            raise StudyError("--controllers: a controller is named twice")
        if self.tuning not in TUNING_NAMES:
            raise StudyError(f"--tuning: unknown tuning {self.tuning!r} (known: "
                             f"{', '.join(TUNING_NAMES)})")
        if not 1 <= self.samples <= MAX_SAMPLES:
            raise StudyError(f"--samples: must be 1 .. {MAX_SAMPLES}, got {self.samples}")
        if not 0 <= self.seed <= seeds.MAX_SEED:
            raise StudyError(f"--seed: must be 0 .. {seeds.MAX_SEED}, got {self.seed}")
        if "seed" in self.uncertainty:
            raise StudyError("the base [uncertainty] table has a seed: each sample's is drawn "
                             "from the study's --seed")
        if len({v.key for v in self.vary}) != len(self.vary):
            raise StudyError("--vary: a key is varied twice")
        self._check_table(self.uncertainty, "the base uncertainty")
        for vary in self.vary:
            for end in (vary.low, vary.high):
                self._check_table(_with_value(self.uncertainty, vary.key, end),
                                  f"--vary {vary.text()}")

    @staticmethod
    def _check_table(table: Mapping[str, Any], where: str) -> None:
        try:
            UncertaintySpec.from_mapping(table)
        except ValueError as exc:
            raise StudyError(f"{where}: {exc}") from None

    # ------------------------------------------------------------ JSON
    def to_mapping(self) -> dict[str, Any]:
        """Plain data (``from_mapping(spec.to_mapping()) == spec``)."""
        data = dataclasses.asdict(self)
        data["controllers"] = list(self.controllers)
        data["vary"] = [dataclasses.asdict(v) for v in self.vary]
        return data

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any]) -> StudySpec:
        """The spec of :meth:`to_mapping`'s data (``StudyError`` if it is not one)."""
        try:
            vary = tuple(Vary(str(v["key"]), float(v["low"]), float(v["high"]),
                              bool(v["integer"])) for v in data["vary"])
            duration = data["duration_s"]
            spec = cls(case=str(data["case"]), controllers=tuple(map(str, data["controllers"])),
                       samples=_whole(data["samples"]), seed=_whole(data["seed"]),
                       n_uavs=_whole(data["n_uavs"]),
                       duration_s=None if duration is None else float(duration),
                       tuning=str(data["tuning"]), uncertainty=dict(data["uncertainty"]),
                       vary=vary)
        except (KeyError, TypeError, ValueError, AttributeError) as exc:
            raise StudyError(f"not a study's configuration ({type(exc).__name__}: {exc})") \
                from None
        if set(data) != {f.name for f in dataclasses.fields(cls)}:
            raise StudyError("not a study's configuration (unexpected keys)")
        return spec


def _whole(value: Any) -> int:
    if isinstance(value, bool) or not isinstance(value, int):
        raise ValueError(f"expected an integer, got {value!r}")
    return value


def _document(study: StudySpec, row_format: str) -> dict[str, Any]:
    return {"format": _FORMAT, "version": _VERSION, "rows": row_format,
            "study": study.to_mapping()}


def save_study(directory: Path, study: StudySpec, row_format: str) -> None:
    """Write ``directory/study.json`` (the study and how its rows are stored)."""
    text = json.dumps(_document(study, row_format), indent=2, sort_keys=True)
    path = directory / STUDY_FILE
    partial = path.with_name(f".{STUDY_FILE}.partial")
    partial.write_text(text + "\n")
    partial.replace(path)


def load_study(directory: Path) -> tuple[StudySpec, str]:
    """The study of ``directory`` and its row format (``"csv"`` or ``"parquet"``).

    Raises
    ------
    StudyError
        No ``study.json``, or one that is not ours.
    """
    path = directory / STUDY_FILE
    try:
        if path.stat().st_size > _MAX_STUDY_BYTES:
            raise StudyError(f"{path}: not a study's configuration (larger than "
                             f"{_MAX_STUDY_BYTES} bytes)")
        document = json.loads(path.read_text())
    except FileNotFoundError:
        raise StudyError(f"{directory}: not a study directory (no {STUDY_FILE})") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise StudyError(f"{path}: not a study's configuration ({exc})") from None
    if not isinstance(document, dict) or document.get("format") != _FORMAT:
        raise StudyError(f"{path}: not a study's configuration (no \"format\": {_FORMAT!r})")
    if document.get("version") != _VERSION or document.get("rows") not in ("csv", "parquet"):
        raise StudyError(f"{path}: a study of another version or row format")
    study = document.get("study")
    if not isinstance(study, dict):
        raise StudyError(f"{path}: not a study's configuration (no study)")
    try:
        return StudySpec.from_mapping(study), document["rows"]
    except StudyError as exc:
        raise StudyError(f"{path}: {exc}") from None


def check_saved(directory: Path, study: StudySpec, row_format: str) -> None:
    """Refuse to resume into ``directory`` a study other than the one it holds.

    Raises
    ------
    StudyError
        Naming what differs (e.g. ``samples 500 here, 400 in DIR/study.json``).
    """
    saved, saved_format = load_study(directory)
    ours, theirs = study.to_mapping(), saved.to_mapping()
    differ = [f"{key} {_shown(ours[key])} here, {_shown(theirs[key])} in the directory"
              for key in ours if ours[key] != theirs[key]]
    if saved_format != row_format:
        differ.append(f"--format {row_format} here, {saved_format} in the directory")
    if differ:
        raise StudyError(f"{directory / STUDY_FILE} holds another study ({'; '.join(differ)}): "
                         "give another --out, or the same options to resume it")


def _shown(value: Any) -> str:
    if isinstance(value, list) and value and isinstance(value[0], dict):  # the --vary list
        return ",".join(Vary(**v).text() for v in value) or "none"
    text = json.dumps(value, sort_keys=True) if isinstance(value, dict | list) else str(value)
    return text if len(text) <= 60 else text[:57] + "..."


def controllers_of(text: str) -> tuple[str, ...]:
    """``impc,rmpc,smc`` as a tuple (empty names dropped)."""
    return tuple(name.strip() for name in text.split(",") if name.strip())


def study_from_options(case: str, controllers: Sequence[str], samples: int, seed: int,
                       n_uavs: int, duration_s: float | None, tuning: str,
                       uncertainty: Mapping[str, Any], vary: Sequence[str]) -> StudySpec:
    """The study of a command line, checked (``StudyError`` in one line)."""
    base = {k: v for k, v in uncertainty.items() if k != "seed"}
    spec = StudySpec(case=str(case), controllers=tuple(controllers), samples=samples, seed=seed,
                     n_uavs=n_uavs, duration_s=duration_s, tuning=tuning,
                     uncertainty=json.loads(json.dumps(base)),
                     vary=tuple(Vary.parse(text) for text in vary))
    spec.check()
    return spec
