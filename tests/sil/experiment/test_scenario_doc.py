"""``docs/scenarios.md`` and its example ``docs/examples/line-of-four.toml`` keep up with the code.

The example flies through the real command line and its log holds four UAVs; it uses what it
says it shows (a line, four start points, several segments, a constant disturbance, an
impulse on some UAVs, a plant unlike the model). Every key the parser accepts (the names of
the ``only(...)`` calls of ``sil/experiment/scenario.py``, read from its source) has a row in the
doc, and every top-level table a heading, so a new key cannot go undocumented.
"""

from __future__ import annotations

import ast
import re
import subprocess
from pathlib import Path

import numpy as np
from sil_processes import SIL, WORK_DIR

import sil.experiment.scenario
from sil.experiment.scenario_files import load_scenario_file
from sil.logs.reader import read_log

ROOT = Path(__file__).resolve().parents[3]
DOC = ROOT / "docs" / "scenarios.md"
EXAMPLE = ROOT / "docs" / "examples" / "line-of-four.toml"


def parser_keys() -> tuple[list[str], list[str]]:
    """(top-level tables, other keys) the parser accepts: the arguments of every
    ``<table>.only(...)`` call of ``Scenario.from_mapping``, a starred tuple resolved to the
    tuple literal assigned to that name in the same function."""
    tree = ast.parse(Path(sil.experiment.scenario.__file__).read_text())
    function = next(node for node in ast.walk(tree)
                    if isinstance(node, ast.FunctionDef) and node.name == "from_mapping")
    tuples = {
        target.id: [element.value for element in node.value.elts]
        for node in ast.walk(function) if isinstance(node, ast.Assign)
        and isinstance(node.value, ast.Tuple)
        and all(isinstance(e, ast.Constant) and isinstance(e.value, str) for e in node.value.elts)
        for target in node.targets if isinstance(target, ast.Name)
    }
    top: list[str] = []
    keys: list[str] = []
    for node in ast.walk(function):
        if not (isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute)
                and node.func.attr == "only"):
            continue
        names: list[str] = []
        for arg in node.args:
            if isinstance(arg, ast.Constant) and isinstance(arg.value, str):
                names.append(arg.value)
            elif isinstance(arg, ast.Starred) and isinstance(arg.value, ast.Name):
                names += tuples[arg.value.id]
            else:
                raise AssertionError(f"line {node.lineno}: an only(...) argument this test "
                                     f"cannot read: {ast.dump(arg)}")
        receiver = node.func.value
        is_top = isinstance(receiver, ast.Name) and receiver.id == "top"
        (top if is_top else keys).extend(names)
    return top, keys


def test_the_parser_keys_are_found() -> None:
    top, keys = parser_keys()
    assert {"scenario", "formation", "trajectory", "initial", "limits", "disturbance",
            "plant", "uncertainty"} == set(top)
    for key in ("name", "duration_s", "shape", "size_m", "topology", "positions_m",
                "velocity_max_m_s", "yaw_input_max", "constant", "impulse", "uavs", "jr"):
        assert key in keys


def test_the_doc_has_a_row_for_every_key_the_parser_accepts() -> None:
    text = DOC.read_text()
    top, keys = parser_keys()
    headings = re.findall(r"^#+ .*$", text, re.M)
    for table in top:
        assert any(f"`[{table}]`" in h for h in headings), f"no heading for [{table}]"
    assert any("`[[disturbance.impulse]]`" in h for h in headings)
    rows = set(re.findall(r"^\| `([A-Za-z0-9_]+)` \|", text, re.M))
    missing = sorted(set(keys) - rows)
    assert not missing, f"docs/scenarios.md has no '| `key` |' row for {missing}"


#: Every key of ``[uncertainty]`` (its parser is ``UncertaintySpec.from_mapping``).
FULL_UNCERTAINTY = {
    "seed": 1,
    "mismatch": {"mass": 0.1, "arm_length": 0.1, "inertia": 0.1, "rotor_inertia": 0.1},
    "wind": {"mean_m_s": [1.0, 0.0, 0.0], "intensity_m_s": [0.5, 0.5, 0.3], "altitude_m": 2.0,
             "drag_area_m2": 0.02},
    "noise": {f"{q}_{kind}{unit}": value for q, unit, value in (
        ("position", "_m", 0.01), ("velocity", "_m_s", 0.01), ("angle", "_rad", 0.01),
        ("rate", "_rad_s", 0.01)) for kind, value in (("std", value), ("bias", [0.0] * 3))},
    "link": {"delay_ticks": 1, "loss_probability": 0.1},
}


def test_the_doc_has_a_row_for_every_uncertainty_key() -> None:
    from sil.experiment.uncertainty.spec import UncertaintySpec

    spec = UncertaintySpec.from_mapping(FULL_UNCERTAINTY)  # every key listed is one it reads
    assert not spec.wind.w20_m_s and not spec.is_none
    keys = {"seed", "w20_m_s"} | {k for table in FULL_UNCERTAINTY.values()
                                  if isinstance(table, dict) for k in table}
    rows = set(re.findall(r"^\| `([A-Za-z0-9_]+)` \|", DOC.read_text(), re.M))
    assert not sorted(keys - rows), f"docs/scenarios.md lacks rows for {sorted(keys - rows)}"


def test_the_doc_names_every_shape_and_topology_the_parser_accepts() -> None:
    text = DOC.read_text()
    source = Path(sil.experiment.scenario.__file__).read_text()
    for key in ("shape", "topology"):
        match = re.search(rf'fm\.choice\("{key}", \(([^)]*)\)\)', source)
        assert match is not None, key
        for option in re.findall(r'"([a-z]+)"', match.group(1)):
            assert f'`"{option}"`' in text, f"{key} = {option!r} is not in the doc"


def test_the_example_shows_what_the_doc_says_it_shows() -> None:
    scenario = load_scenario_file(EXAMPLE)
    assert scenario.shape == "line"
    assert scenario.initial_positions_m.shape == (4, 3)
    assert len(scenario.trajectory.x.segments) > 1
    assert np.any(scenario.disturbance != 0.0)
    assert any(0 < len(impulse.uavs) < 4 for impulse in scenario.impulses)
    assert scenario.plant != scenario.nominal
    # Its start points are its references at t = 0 (its comment says so).
    graph = scenario.formation(4)
    for i in range(4):
        reference = scenario.trajectory.sample(0.0, graph.reference_offset(i)).position_m
        assert np.allclose(scenario.initial_positions_m[i], reference), i


def test_the_example_flies_four_uavs_through_the_command_line(tmp_path: Path) -> None:
    log = tmp_path / "line-of-four.mcap"
    out = subprocess.run([*SIL, "run", "--inprocess", "--scenario", str(EXAMPLE),
                          "--duration", "4", "--log", str(log)],
                         cwd=WORK_DIR, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stdout + out.stderr
    assert "note:" not in out.stdout  # its four start points: four UAVs, each from its own
    contents = read_log(log)
    assert contents.n_uavs == 4
    states = sorted(t for t in contents.channels if re.fullmatch(r"/uav/\d+/state", t))
    assert states == [f"/uav/{i}/state" for i in range(1, 5)]
    assert contents.attachments["scenario.toml"] == EXAMPLE.read_bytes()
    assert not contents.truncated and not contents.warnings
