"""Run metadata for the log: command line, package versions, git revision."""

from __future__ import annotations

import platform
import subprocess
from importlib import metadata as importlib_metadata
from pathlib import Path

from interfaces.numerics import math_profile

__all__ = ["run_metadata"]

_PACKAGES = (
    "formation-sil", "numpy", "scipy", "fmpy", "osqp", "eclipse-zenoh", "pymavlink", "mcap",
    "protobuf",
)


def _git_revision() -> str:
    root = Path(__file__).resolve().parents[2]
    try:
        out = subprocess.run(
            ["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True, timeout=5
        )
    except (OSError, subprocess.SubprocessError):
        return "unknown"
    revision = out.stdout.strip() if out.returncode == 0 else "unknown"
    if revision != "unknown":
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"], cwd=root,
            capture_output=True, text=True, timeout=5,
        )
        if dirty.returncode == 0 and dirty.stdout.strip():
            revision += "-dirty"
    return revision


def run_metadata(command_line: list[str]) -> dict[str, dict[str, str]]:
    """``run`` and ``versions`` metadata records."""
    versions = {"python": platform.python_version(), "math_kernels": math_profile(),
                "machine": platform.machine()}
    for name in _PACKAGES:
        try:
            versions[name] = importlib_metadata.version(name)
        except importlib_metadata.PackageNotFoundError:
            versions[name] = "not installed"
    return {
        "run": {"command_line": " ".join(command_line), "git_revision": _git_revision()},
        "versions": versions,
    }
