"""The marker table of the quick loop (tests/conftest.py) names files and folders that exist, and
the markers it uses are registered (pyproject.toml)."""

from __future__ import annotations

import importlib.util
import tomllib
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
_SPEC = importlib.util.spec_from_file_location("suite_conftest", ROOT / "tests" / "conftest.py")
assert _SPEC is not None and _SPEC.loader is not None
_CONFTEST = importlib.util.module_from_spec(_SPEC)
_SPEC.loader.exec_module(_CONFTEST)
MARKED: dict[str, tuple[str, ...]] = _CONFTEST.MARKED


def test_every_marked_path_exists() -> None:
    missing = [path for path in MARKED if not (ROOT / path).exists()]
    assert missing == [], f"the marker table names paths that do not exist: {missing}"


def test_every_marker_used_is_registered() -> None:
    config = tomllib.loads((ROOT / "pyproject.toml").read_text())
    registered = {line.split(":")[0] for line in config["tool"]["pytest"]["ini_options"]["markers"]}
    used = {marker for markers in MARKED.values() for marker in markers}
    assert used <= registered, used - registered
