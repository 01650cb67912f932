"""Loading scenario files: the packaged cases (``--case 1``, ``--case 2``) or a user's TOML.

A scenario file is read only when it is a regular file (a FIFO is refused before it is opened
for reading, so it never blocks) of at most :data:`sil.experiment.scenario.MAX_FILE_BYTES`
(1 MiB), checked before anything of it is read or parsed.
"""

from __future__ import annotations

import os
import stat
import tomllib
from pathlib import Path

from sil.experiment.scenario import MAX_FILE_BYTES, Scenario, ScenarioError

__all__ = [
    "SCENARIO_DIR",
    "available_cases",
    "load_case",
    "load_scenario_file",
    "read_scenario_bytes",
]

SCENARIO_DIR = Path(__file__).parent / "scenarios"


_KINDS = ((stat.S_ISDIR, "a directory"), (stat.S_ISFIFO, "a FIFO"),
          (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
          (stat.S_ISSOCK, "a socket"))


def _not_regular(path: Path, mode: int) -> ScenarioError:
    kind = next((name for test, name in _KINDS if test(mode)), "not a file")
    return ScenarioError(f"cannot read scenario {path}: not a regular file ({kind})")


def read_scenario_bytes(path: str | Path) -> bytes:
    """The bytes of the scenario file ``path``, once it is known to be a regular file of at
    most :data:`~sil.experiment.scenario.MAX_FILE_BYTES`.

    Raises
    ------
    ScenarioError
        It cannot be read, is not a regular file, or is larger than the bound.
    """
    path = Path(path)
    try:
        if not stat.S_ISREG(mode := os.stat(path).st_mode):
            raise _not_regular(path, mode)
        fd = os.open(path, os.O_RDONLY | os.O_NONBLOCK | os.O_CLOEXEC)
        with os.fdopen(fd, "rb") as handle:
            info = os.fstat(handle.fileno())
            if not stat.S_ISREG(info.st_mode):  # put there since the first look
                raise _not_regular(path, info.st_mode)
            os.set_blocking(fd, True)
            if info.st_size > MAX_FILE_BYTES:
                raise ScenarioError(f"scenario {path} is larger than {MAX_FILE_BYTES} bytes: "
                                    "not a scenario file")
            data = handle.read(MAX_FILE_BYTES + 1)
    except OSError as exc:
        raise ScenarioError(f"cannot read scenario {path}: {exc.strerror or exc}") from None
    if len(data) > MAX_FILE_BYTES:  # it grew since
        raise ScenarioError(f"scenario {path} is larger than {MAX_FILE_BYTES} bytes: not a "
                            "scenario file")
    return data


def load_scenario_file(path: str | Path) -> Scenario:
    """Read and validate a scenario TOML file (:func:`read_scenario_bytes`).

    Raises
    ------
    ScenarioError
        When the file cannot be read, is not a regular file, is larger than
        :data:`~sil.experiment.scenario.MAX_FILE_BYTES`, cannot be parsed, or its content is
        invalid (naming the key).
    """
    path = Path(path)
    data = read_scenario_bytes(path)
    try:
        mapping = tomllib.loads(data.decode("utf-8"))
    except tomllib.TOMLDecodeError as exc:
        raise ScenarioError(f"scenario {path} is not valid TOML: {exc}") from None
    except UnicodeDecodeError:
        raise ScenarioError(f"scenario {path} is not UTF-8 text") from None
    except RecursionError:
        raise ScenarioError(f"scenario {path} is nested too deeply to be a scenario") from None
    try:
        return Scenario.from_mapping(mapping)
    except ScenarioError as exc:
        raise ScenarioError(f"scenario {path}: {exc}") from None


def available_cases() -> list[str]:
    """The packaged cases: the paper's ``1`` and ``2``, and ``2-one-uav`` (Case 2 with its
    impulses on UAV 1 only)."""
    return sorted(p.stem.removeprefix("case") for p in SCENARIO_DIR.glob("case*.toml"))


def load_case(case: int | str) -> Scenario:
    """A packaged case (:func:`available_cases`): the paper's Case 1 or Case 2, or a variant."""
    path = SCENARIO_DIR / f"case{case}.toml"
    if not path.is_file():
        available = ", ".join(str(c) for c in available_cases())
        raise ScenarioError(f"no case {case}: available cases are {available}")
    return load_scenario_file(path)
