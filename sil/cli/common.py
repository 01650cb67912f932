"""What every ``sil`` command shares: the usage error, argument types, path checks."""

from __future__ import annotations

import argparse
import contextlib
import os
from collections.abc import Callable, Iterator
from pathlib import Path

__all__ = [
    "EXIT_USAGE",
    "UsageError",
    "bounded",
    "check_config",
    "check_log_path",
    "default_log_path",
    "earth_point",
    "ensure_plant",
    "positive_float",
    "positive_int",
    "run_id",
    "uav_count",
    "working",
]

#: Exit status of every user error (bad option, bad value, unreadable file, busy port ...).
EXIT_USAGE = 2


class UsageError(Exception):
    """Bad input: one line on stderr, exit status 2."""


def positive_int(text: str) -> int:
    """``argparse`` type: a whole number >= 1."""
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a whole number, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {value}")
    return value


def positive_float(text: str) -> float:
    """``argparse`` type: a positive finite number."""
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
    if not value > 0.0 or value == float("inf"):
        raise argparse.ArgumentTypeError(f"must be a positive finite number, got {text}")
    return value


def bounded(option: str) -> Callable[[str], float]:
    """``argparse`` type of ``option``: a number within its run limit
    (:data:`sil.wire.runspec.LIMITS`, the one table of them), e.g. ``bounded("--duration")``."""
    from sil.wire.runspec import LIMITS

    limit = LIMITS[option]

    def parse(text: str) -> float:
        try:
            value = float(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected a number, got {text!r}") from None
        try:
            return limit.check(value)
        except ValueError as exc:
            raise argparse.ArgumentTypeError(str(exc)) from None

    parse.__name__ = f"bounded {option}"
    return parse


def uav_count(text: str) -> int:
    """``argparse`` type: a formation size, 1..255 (MAVLink system ids)."""
    from sil.wire.runspec import MAX_UAVS

    value = positive_int(text)
    if value > MAX_UAVS:
        raise argparse.ArgumentTypeError(
            f"at most {MAX_UAVS} UAVs (each is a MAVLink system, ids 1..255), got {value}")
    return value


def earth_point(text: str) -> str:
    """``argparse`` type: ``LAT,LON,ALT`` on Earth, in degrees and metres (kept as text)."""
    from bridge.gcs import GcsError, Home

    try:
        Home.parse(text)
    except GcsError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return text


def run_id(text: str) -> str:
    """``argparse`` type: a run id (it becomes a Zenoh key and a file name)."""
    from sil.wire.transport import RUN_ID_PATTERN

    if not RUN_ID_PATTERN.match(text):
        raise argparse.ArgumentTypeError(
            f"a run id is 1-64 letters, digits, '_' or '-', got {text!r}")
    return text


def default_log_path(given: Path | None, run: str) -> Path:
    """The log a command writes: ``--log`` when ``given``, else ``logs/<run id>.mcap``."""
    return given if given is not None else Path("logs") / f"{run}.mcap"


def check_log_path(path: Path, force: bool = False) -> None:
    """Fail early, with the reason, when the log ``path`` cannot be written, or exists and
    ``force`` (``--force``) was not given; creates nothing but its directory."""
    if path.is_symlink():  # dangling or not: a log path is never followed
        raise UsageError(f"cannot write the log {path}: it is a symbolic link")
    if path.is_dir():
        raise UsageError(f"cannot write the log {path}: it is a directory")
    if path.exists() and not path.is_file():
        raise UsageError(f"cannot write the log {path}: not a regular file")
    if path.exists() and not force:
        raise UsageError(f"the log {path} exists: give another --log, or --force to "
                         "overwrite it")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UsageError(f"cannot write the log {path}: {exc.strerror or exc}") from None
    writable = (os.access(path, os.W_OK) if path.exists()
                else os.access(path.parent, os.W_OK | os.X_OK))
    if not writable:
        raise UsageError(f"cannot write the log {path}: permission denied")


def check_config(path: Path | None) -> None:
    """Fail early when a ``--zenoh-config`` file does not exist."""
    if path is not None and not path.is_file():
        raise UsageError(f"no such Zenoh config file: {path}")


@contextlib.contextmanager
def working(command: str, text: str) -> Iterator[None]:
    """Say what a long step is doing, on a terminal: a spinner on stderr that vanishes when the
    step is done.  Off a terminal nothing is said (an error stays one line on stderr); the
    command ends with what it wrote."""
    from rich.console import Console

    console = Console(stderr=True)
    if console.is_terminal:
        with console.status(f"{command}: {text}"):
            yield
    else:
        yield


def ensure_plant(command: str, fmi_version: int = 2) -> Path:
    """The plant FMU of ``fmi_version`` (2 or 3), built first (and said so) when this is its
    first use."""
    from fmu.build import cache_root, cached_fmu_path, ensure_fmu

    if cached_fmu_path(fmi_version=fmi_version).is_file():
        return ensure_fmu(fmi_version=fmi_version)
    name = "plant FMU" if fmi_version == 2 else "FMI 3.0 plant FMU"
    with working(command, f"building the {name} (first use; cached under {cache_root()}, "
                          "FORMATION_SIL_CACHE moves it)"):
        return ensure_fmu(fmi_version=fmi_version)
    with working(command, f"building the plant FMU (first use; cached under {cache_root()}, "
                          "FORMATION_SIL_CACHE moves it)"):
        return ensure_fmu()
