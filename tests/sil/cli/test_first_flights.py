"""What a new user meets in a first flight of their own scenario (issue 20): the scenario's
number of UAVs, a summary whose verdict agrees with its events, the formation after its
start-up transient, and the case whose formation error cannot tell controllers apart."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

from sil_processes import WORK_DIR

from sil.experiment.scenario_files import SCENARIO_DIR

FOUR_STARTS = "[[3.0, 1.732, 0.1], [1.0, 1.732, 0.1], [-1.0, 1.732, 0.1], [-3.0, 1.732, 0.1]]"


def sil(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "sil.cli", *args], capture_output=True,
                          text=True, timeout=300, cwd=WORK_DIR)


def scenario_file(tmp_path: Path, name: str, **replace: str) -> Path:
    """Case 1 with the lines starting with each key replaced by ``key = value``."""
    lines = (SCENARIO_DIR / "case1.toml").read_text().splitlines()
    out = []
    for line in lines:
        key = line.split("=")[0].strip()
        out.append(f"{key} = {replace[key]}" if key in replace else line)
    path = tmp_path / f"{name}.toml"
    path.write_text("\n".join(out) + "\n")
    return path


def summary_json(out: subprocess.CompletedProcess[str]) -> dict:
    return json.loads(out.stdout.strip().splitlines()[-1])


def first_state(log: Path, uav: int) -> tuple[float, float, float]:
    from sil.logs.reader import read_log
    from sil.wire.messages import VehicleState

    message = next(read_log(log).messages([f"uav/{uav}/state"]))
    state = VehicleState.FromString(message.data)
    return state.x, state.y, state.z


def first_reference(log: Path, uav: int) -> tuple[float, float, float]:
    from sil.logs.reader import read_log
    from sil.wire.messages import ControllerDiagnostics

    message = next(read_log(log).messages([f"uav/{uav}/diag"]))
    diag = ControllerDiagnostics.FromString(message.data)
    return diag.ref_x, diag.ref_y, diag.ref_z


def test_the_scenarios_own_count_of_start_points_is_flown(tmp_path: Path) -> None:
    """Four start points and no --uavs: four UAVs, each from its listed point, no note."""
    path = scenario_file(tmp_path, "four", shape='"line"', positions_m=FOUR_STARTS)
    log = tmp_path / "four.mcap"
    out = sil("run", "--inprocess", "--scenario", str(path), "--duration", "1", "--log",
              str(log), "--json")
    assert out.returncode == 0, out.stderr
    assert len(summary_json(out)["uavs"]) == 4
    assert summary_json(out)["notes"] == []
    starts = json.loads(FOUR_STARTS)
    for uav in (1, 2, 3, 4):
        assert first_state(log, uav) == tuple(starts[uav - 1])
    assert first_state(log, 4) != first_reference(log, 4)  # a start off its place

def test_another_uav_count_says_where_the_vehicles_start(tmp_path: Path) -> None:
    """--uavs 3 against four listed points: one line says the points are not used, and the
    vehicles start on their references (so the formation error starts at zero, explained)."""
    path = scenario_file(tmp_path, "four", shape='"line"', positions_m=FOUR_STARTS)
    log = tmp_path / "three.mcap"
    out = sil("run", "--inprocess", "--scenario", str(path), "--uavs", "3", "--duration", "1",
              "--log", str(log), "--json")
    assert out.returncode == 0, out.stderr
    assert summary_json(out)["notes"] == [
        "the scenario lists 4 start points and 3 UAVs fly: each starts on its own reference at "
        "t = 0, the listed points are not used"]
    assert not out.stderr.strip(), out.stderr
    assert len(summary_json(out)["uavs"]) == 3
    for uav in (1, 2, 3):
        assert first_state(log, uav) == first_reference(log, uav)
    info = sil("info", str(log))
    assert info.returncode == 0, info.stderr
    assert "note: the scenario lists 4 start points and 3 UAVs fly" in info.stdout


def test_an_impulse_naming_a_uav_that_does_not_fly_is_said(tmp_path: Path) -> None:
    out = sil("run", "--inprocess", "--case", "2-one-uav", "--uavs", "1", "--duration", "0.5",
              "--log", str(tmp_path / "one.mcap"))
    assert out.returncode == 0 and "note: disturbance" not in out.stdout  # UAV 1 flies
    from sil.experiment.scenario_files import load_case

    scenario = load_case("2-one-uav")
    assert scenario.impulses[0].uavs == (1,)
    from dataclasses import replace

    moved = replace(scenario, impulses=(replace(scenario.impulses[0], uavs=(1, 4)),))
    notes = moved.flight_notes(3)
    assert notes[0] == ("disturbance.impulse[0] names UAV 4, beyond the 3 that fly: it "
                        "reaches only the others")
    alone = replace(scenario, impulses=(replace(scenario.impulses[0], uavs=(5,)),))
    assert alone.flight_notes(3) == ["disturbance.impulse[0] names UAV 5, beyond the 3 that "
                                     "fly: it reaches no UAV"]


def test_a_start_already_diverged_is_refused_before_the_flight(tmp_path: Path) -> None:
    """A trajectory value typed 200 for 3: every UAV would start 197 m from its reference."""
    path = scenario_file(tmp_path, "typo", x="[[0.0, 200.0, 0.0], [10.0, 3.0, 1.0]]")
    log = tmp_path / "typo.mcap"
    out = sil("run", "--inprocess", "--scenario", str(path), "--log", str(log))
    assert out.returncode == 2
    assert out.stderr.strip().splitlines() == [
        "sil run: error: UAV 1 starts 197.0 m from its reference at t = 0, beyond the 50 m at "
        "which a vehicle has diverged: check [trajectory] and [initial] positions_m"]
    assert not log.exists()


def test_the_verdict_agrees_with_the_crashes(tmp_path: Path) -> None:
    """A reference that jumps 197 m at t = 1 s crashes every UAV there: the summary never says
    "every input and state bound held" beside it, in sil run and in sil info."""
    path = scenario_file(tmp_path, "jump", x="[[0.0, 3.0, 0.0], [1.0, 200.0, 0.0]]")
    log = tmp_path / "jump.mcap"
    out = sil("run", "--inprocess", "--scenario", str(path), "--duration", "3", "--log",
              str(log))
    assert out.returncode == 1, out.stderr
    info = sil("info", str(log))
    for text in (out.stdout, info.stdout):
        flat = " ".join(text.split())
        assert "crashed" in flat
        assert "every input and state bound held" not in flat, text
        assert "no bound left up to the crash of every UAV (1, 2, 3), and the flight failed" \
            in flat, text


def test_the_formation_after_its_transient_and_the_common_disturbance_note(
        tmp_path: Path) -> None:
    """A line of four started a metre off its places: the whole flight's formation RMS is
    dominated by the start (decimetres), the figure after it settles is centimetres or less."""
    path = scenario_file(tmp_path, "four", shape='"line"', positions_m=FOUR_STARTS)
    out = sil("run", "--inprocess", "--scenario", str(path), "--duration", "12", "--log",
              str(tmp_path / "four.mcap"), "--json")
    assert out.returncode == 0, out.stderr
    for row in summary_json(out)["uavs"]:
        settled = row["formation_settled"]
        assert settled["band_m"] == 0.05 and 0.0 < settled["settled_s"] < 12.0, row
        assert settled["max_m"] <= 0.05 and settled["rms_m"] < row["rms_formation_m"] / 10, row
    text = sil("run", "--inprocess", "--scenario", str(path), "--duration", "12", "--log",
               str(tmp_path / "four-text.mcap")).stdout
    assert re.search(r"formation after its start-up transient", text)
    assert "note: every UAV meets the same disturbances" not in text  # case 1: none

    case2 = sil("run", "--inprocess", "--case", "2", "--duration", "2", "--log",
                str(tmp_path / "c2.mcap"))
    one = sil("run", "--inprocess", "--case", "2-one-uav", "--duration", "2", "--log",
              str(tmp_path / "c2one.mcap"))
    assert case2.returncode == 0 and one.returncode == 0, case2.stderr + one.stderr
    flat = " ".join(case2.stdout.split())
    assert "note: every UAV meets the same disturbances and impulses here" in flat
    assert "(--case 2-one-uav)" in flat
    assert "note: every UAV meets" not in one.stdout
    compare = sil("compare", str(tmp_path / "c2.mcap"), str(tmp_path / "c2one.mcap"))
    assert compare.returncode == 0, compare.stderr
    assert "formation settled s" in compare.stdout and "then RMS/max m" in compare.stdout
    assert compare.stdout.count("note: every UAV meets") == 1


def test_arducopters_default_parameters_are_found_in_its_own_build_tree(tmp_path: Path) -> None:
    """A user's own build (``ardupilot/build/sitl/bin/arducopter``) finds its checkout's
    ``Tools/autotest/default_params``; a binary with the files beside it uses those."""
    from sil.mavlink.sitl import default_params_dir

    checkout = tmp_path / "ardupilot"
    binary = checkout / "build" / "sitl" / "bin" / "arducopter"
    params = checkout / "Tools" / "autotest" / "default_params"
    binary.parent.mkdir(parents=True)
    params.mkdir(parents=True)
    binary.write_text("")
    assert default_params_dir(binary) == binary.parent  # neither has them: beside, named
    (params / "copter.parm").write_text("")
    assert default_params_dir(binary) == params
    (binary.parent / "copter.parm").write_text("")
    assert default_params_dir(binary) == binary.parent
