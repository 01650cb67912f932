"""Fixtures for the FMU tests: the FMU is built once per session into a temporary cache."""

from __future__ import annotations

import sys
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

_REPO_ROOT = Path(__file__).resolve().parents[2]
if str(_REPO_ROOT) not in sys.path:  # allow running without an installed package
    sys.path.insert(0, str(_REPO_ROOT))

from fmu.build import build_fmu  # noqa: E402
from fmu.plant import QuadrotorPlant  # noqa: E402


@pytest.fixture(scope="session")
def fmu_cache(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Temporary cache root shared by the session."""
    return tmp_path_factory.mktemp("formation-sil-cache")


@pytest.fixture(scope="session")
def fmu_path(fmu_cache: Path) -> Path:
    """Path of the FMU built (once) from the current sources."""
    return build_fmu(cache_dir=fmu_cache)


@pytest.fixture
def make_plant(fmu_path: Path) -> Iterator[Callable[..., QuadrotorPlant]]:
    """Factory creating plants from the session FMU; all are closed at teardown."""
    plants: list[QuadrotorPlant] = []

    def factory(**kwargs: object) -> QuadrotorPlant:
        plant = QuadrotorPlant(fmu_path, **kwargs)  # type: ignore[arg-type]
        plants.append(plant)
        return plant

    yield factory
    for plant in plants:
        plant.close()
