"""The processes of a run do not import from the directory ``sil run`` is typed in (issue 22, 6).

``python -m sil.cli ...`` puts the working directory first on ``sys.path``: a ``secrets.py``
lying there (our modules import the standard library's ``secrets``) ran inside the world, the
recorder and every controller.  The children are started with ``python -P`` (no working
directory on the path), and still import the installed package from anywhere.
"""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

from sil.processes.launcher import python_module

ROOT = Path(__file__).resolve().parents[3]

#: A ``secrets.py`` that says who imported it, then is the standard library's ``secrets`` (the
#: run flies on either way: only the marker tells).
_PLANTED = '''\
import os, sys, sysconfig
with open({marker!r}, "a") as _f:
    _f.write(f"{{os.getpid()}} {{' '.join(sys.argv)}}\\n")
_path = os.path.join(sysconfig.get_paths()["stdlib"], "secrets.py")
with open(_path) as _f:
    exec(compile(_f.read(), _path, "exec"))
'''


def _sil_as_typed() -> list[str]:
    """``sil`` as a user types it: the installed console script (its own directory, not the
    working one, is first on its path)."""
    script = Path(sys.executable).with_name("sil")
    return [str(script)] if script.is_file() else [sys.executable, "-P", "-m", "sil.cli"]


def test_a_run_does_not_import_from_the_working_directory(tmp_path: Path) -> None:
    marker = tmp_path / "imported-by"
    (tmp_path / "secrets.py").write_text(_PLANTED.format(marker=str(marker)))
    log = tmp_path / "run.mcap"
    out = subprocess.run([*_sil_as_typed(), "run", "--uavs", "1", "--case", "1", "--duration",
                          "0.5", "--log", str(log), "--json"],
                         cwd=tmp_path, capture_output=True, text=True, timeout=300)
    imported = marker.read_text() if marker.exists() else ""
    assert imported == "", f"the planted secrets.py ran in:\n{imported}"
    assert out.returncode == 0, out.stderr
    assert log.is_file()


def test_the_isolated_command_imports_the_package_from_elsewhere(tmp_path: Path) -> None:
    """Off the checkout, without the working directory on its path, a child still finds the
    installed package (``pip install -e``, as CI installs it)."""
    out = subprocess.run([*python_module("sil.cli"), "--help"], cwd=tmp_path,
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert "usage: sil" in out.stdout
    assert python_module("sil.cli")[:3] == [sys.executable, "-P", "-u"]


def test_every_python_child_is_started_through_the_one_function() -> None:
    """No module of ours starts ``sys.executable`` itself: every Python child goes through
    :func:`sil.processes.launcher.python_module`, and so is isolated the same way."""
    starters = []
    for top in ("sil", "bridge", "controller", "fmu", "interfaces"):
        for path in (ROOT / top).rglob("*.py"):
            tree = ast.parse(path.read_text())
            for node in ast.walk(tree):
                if (isinstance(node, ast.Attribute) and node.attr == "executable"
                        and isinstance(node.value, ast.Name) and node.value.id == "sys"):
                    starters.append(f"{path.relative_to(ROOT)}:{node.lineno}")
    assert len(starters) == 1 and starters[0].startswith("sil/processes/launcher.py:"), \
        starters
