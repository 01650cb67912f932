"""The controller FMU (``sil fmu export-controller``, :mod:`sil.simulation.controller_export`):
FMI 2.0 and 3.0 co-simulation FMUs of one UAV's formation controller, generated as C.

- FMPy validates both versions;
- one UAV of Case 2 flown by the plant FMU and the controller FMU under our master loop
  (``controller_fmu_master.py``) commands what the Python controller commands on the same
  inputs (every TS target and U1..U4 within 1e-9; bit for bit here), and flies the library's
  in-process flight (``fly_in_process``) within the MAVLink codec's float32 quantisation;
- bad inputs (NaN state, NaN present neighbour, an infinite reference), an absent neighbour, a
  wrong step size, state save/restore (``controller_fmu_probe.py``, in a subprocess: a crash
  would end it, not pytest);
- ``sil fmu export-controller``'s bad options: one line, exit 2.

The FMUs are exported in this process, so that the Python controller compared with them is
built from the very constants they embed: the constants are computed with the floating-point
kernels of the process (``interfaces/numerics.py``), pinned in every ``sil`` command but native
in this test process (NumPy is loaded before formation-sil here), and the two differ in their
last bits, which alone moves U2..U4 by up to ~1e-8 N over 15 s (docs/fmi.md, "The controller
FMU").  ``sil fmu export-controller`` itself exports with the pinned kernels, and says so in
the FMU's description.
"""

from __future__ import annotations

import json
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
from controller_fmu_master import REFERENCE, STATE, TARGET, fly_one_uav
from fmpy import read_model_description
from fmpy.validation import validate_fmu

from controller.dense_qp import SOFTENED, SOLVED
from controller.tunings import get_tuning
from sil.cli.entry import main
from sil.experiment.scenario_files import load_case
from sil.simulation.closed_loop import fly_in_process
from sil.simulation.controller_export import export_controller

TOLERANCE = 1e-9
DURATION_S = 15.0  # through the 13-14 s impulse of Case 2
HERE = Path(__file__).resolve().parent
BAD_INPUT = -1


@pytest.fixture(scope="module")
def fmus(tmp_path_factory: pytest.TempPathFactory) -> dict[tuple[int, int], Path]:
    """UAV 1's controller FMU of Case 2 (IMPC, default tuning), per (FMI version, formation
    size): the one-UAV formation's and the three-UAV one's."""
    directory = tmp_path_factory.mktemp("controller-fmus")
    return {(v, n): export_controller("2", 1, "impc", "default",
                                      directory / f"uav1-of-{n}-fmi{v}.fmu", n, v)
            for v in (2, 3) for n in (1, 3)}


@pytest.mark.parametrize("version", [2, 3])
def test_fmpy_validates_the_controller_fmu(fmus: dict, version: int,
                                          capsys: pytest.CaptureFixture[str]) -> None:
    for n in (1, 3):
        assert validate_fmu(str(fmus[version, n])) == []
    assert main(["fmu", "validate", str(fmus[version, 3])]) == 0  # FMPy's checks, no plant's
    assert capsys.readouterr().out.strip().endswith(": valid")


@pytest.mark.parametrize("version", [2, 3])
def test_the_description_declares_the_interface(fmus: dict, version: int) -> None:
    md = read_model_description(str(fmus[version, 3]))
    variables = {v.name: v for v in md.modelVariables}
    neighbours = [f"uav{j}_{s}" for j in (2, 3) for s in STATE[:6]]
    for name in (*STATE, *neighbours, *REFERENCE):
        assert variables[name].causality == "input" and variables[name].start is not None
    assert variables["uav2_vz"].unit == "m/s" and variables["phi_dot"].unit == "rad/s"
    for j in (2, 3):
        flag = variables[f"uav{j}_present"]
        assert (flag.causality, flag.type, float(flag.start)) == (
            "input", "Int32" if version == 3 else "Integer", 1.0)
    commands = ("thrust", "torque_roll", "torque_pitch", "torque_yaw")
    for name in (*TARGET, *commands, "u_c_x", "u_c_y", "u_c_z", "ts_status", "rs_status",
                 "ts_iterations", "ts_active_constraints", "ts_cost", "ts_slack_vx"):
        assert variables[name].causality == "output" and variables[name].variability == "discrete"
    assert variables["target_thrust"].unit == "N" and variables["target_roll_rate"].unit == "rad/s"
    # U1..U4 carry the plant's input names and units: an importer wires them straight
    table = HERE.parents[2] / "fmu" / "quadrotor" / "modelDescription.xml"
    plant = {v.name: v for v in read_model_description(str(table)).modelVariables}
    for name in commands:
        assert variables[name].unit == plant[name].unit and plant[name].causality == "input"
    assert not md.coSimulation.canHandleVariableCommunicationStepSize
    assert md.coSimulation.canGetAndSetFMUstate and md.coSimulation.canSerializeFMUstate
    assert float(md.defaultExperiment.stepSize) == get_tuning("default").attitude_period_s
    with zipfile.ZipFile(fmus[version, 3]) as zf:  # rebuildable without the library
        names = set(zf.namelist())
    assert {"sources/controller.c", "sources/c_controller_core.c", "sources/dense_qp_core.c",
            "sources/instance.c", f"sources/fmi{version}Functions.c"} <= names


@pytest.fixture(scope="module")
def in_process() -> np.ndarray:
    """The library's own flight of the case: states at each TS tick, shape (K, 12)."""
    result = fly_in_process(load_case("2"), get_tuning("default"), 1, "impc",
                            duration_s=DURATION_S)
    assert result.completed and not result.crashed
    return result.states[:, 0]


@pytest.mark.parametrize("version", [2, 3])
def test_one_uav_flies_as_the_python_controller_commands(
        fmus: dict, in_process: np.ndarray, tmp_path: Path, version: int) -> None:
    flight = fly_one_uav(fmus[version, 1], tmp_path, DURATION_S, version)
    targets = np.abs(np.array(flight.fmu_targets) - np.array(flight.python_targets)).max()
    commands = np.abs(np.array(flight.fmu_inputs) - np.array(flight.python_inputs)).max()
    print(f"FMI {version}: largest |target difference| {targets:.3g}, largest |U1..U4 "
          f"difference| {commands:.3g}")
    assert targets <= TOLERANCE and commands <= TOLERANCE
    assert {SOLVED, SOFTENED} <= set(flight.ts_status) and SOLVED in flight.rs_status
    # the QP report a log keeps of each tick: iterations, active rows, cost, slacks
    assert flight.fmu_reports == flight.python_reports
    assert any(report[0] > 0 for report in flight.fmu_reports)
    assert any(max(report[3:]) > 0.0 for report in flight.fmu_reports)  # a softened tick
    assert BAD_INPUT not in flight.ts_status + flight.rs_status
    # The trajectory: the world flies each target as MAVLink decoded it (float32 fields), the
    # FMU's own in double: measured 3.2e-8 m and 1.5e-7 m/s over the 15 s.
    states = np.array(flight.states)
    assert states.shape == in_process.shape
    gap = np.abs(states - in_process)
    print(f"FMI {version}: largest |position difference| {gap[:, :3].max():.3g} m, |velocity "
          f"difference| {gap[:, 3:6].max():.3g} m/s against fly_in_process")
    assert gap[:, :3].max() < 1e-6 and gap[:, 3:6].max() < 1e-5
    assert np.ptp(states[:, 1]) > 5.0  # it flew the trajectory, not a hover


def _probe(fmu: Path, directory: Path) -> tuple[dict, list[str]]:
    done = subprocess.run([sys.executable, str(HERE / "controller_fmu_probe.py"), str(fmu),
                           str(directory)], capture_output=True, text=True, timeout=120,
                          cwd=HERE)
    assert done.returncode == 0, done.stderr[-2000:]
    lines = done.stdout.splitlines()
    return json.loads(lines[-1]), [line for line in lines[:-1] if line.startswith("[")]


@pytest.mark.parametrize("version", [2, 3])
def test_bad_inputs_warn_and_hold_the_command(fmus: dict, tmp_path: Path, version: int) -> None:
    result, log = _probe(fmus[version, 3], tmp_path)
    r = result["record"]
    for label, value in r.items():
        assert np.all(np.isfinite(value["outputs"])), label
    good = r["good4"]
    assert good["status"] == 0 and good["statuses"] == [SOLVED, SOLVED]
    # NaN in the own state at a TS tick: warning, both statuses -1, the whole command held
    nan_state = r["nan_state"]
    assert nan_state["status"] == 1 and nan_state["statuses"] == [BAD_INPUT, BAD_INPUT]
    assert nan_state["outputs"] == good["outputs"]
    assert r["after_nan_state"]["status"] == 0 and r["after_nan_state"]["statuses"][1] >= 0
    # NaN in a present neighbour: the TS refuses (target held), the RS steps on
    nan_neighbour, before = r["nan_neighbour"], r["fill2"]
    assert nan_neighbour["status"] == 1 and nan_neighbour["statuses"] == [BAD_INPUT, SOLVED]
    assert nan_neighbour["outputs"][:7] == before["outputs"][:7]
    # an infinite reference: as a NaN neighbour
    assert r["inf_reference"]["status"] == 1 and r["inf_reference"]["statuses"][0] == BAD_INPUT
    # the warnings are logged, one per refusal
    warnings = [line for line in log if line.startswith("[WARNING]")]
    assert len(warnings) == 4 and sum("TS tick" in w for w in warnings) == 3
    # a wrong step size: an error, logged, nothing done; the next right step goes on
    wrong = r["wrong_step"]
    assert wrong["status"] == 3 and wrong["step"] == r["inf_reference"]["step"]
    assert wrong["outputs"] == r["inf_reference"]["outputs"]
    assert any(line.startswith("[ERROR]") and "communication step of 0.02" in line
               for line in log)
    assert r["after_wrong_step"]["status"] == 0
    # save/restore: the same steps from the saved state, in memory and serialized
    runs = np.array(result["restore_runs"])
    assert np.array_equal(runs[0], runs[1]) and np.array_equal(runs[0], runs[2])


@pytest.mark.parametrize("version", [2, 3])
def test_an_absent_neighbour_is_left_out_of_eq_8(fmus: dict, tmp_path: Path,
                                                 version: int) -> None:
    """UAV 3 absent (its values NaN, not read): u_c is eq. (8) without it, as the library's
    graph leaves a crashed UAV out."""
    result, _ = _probe(fmus[version, 3], tmp_path)
    absent, present = result["record"]["absent"], result["record"]["present_again"]
    assert absent["status"] == 0 and absent["statuses"][0] >= 0
    graph = load_case("2").formation(3)
    positions = np.array([[3.0, 1.732, 1.0], [0.1, 3.464, 1.0], [0.1, 0.1, 1.0]])
    without = graph.consensus_force(0, positions, np.array([False, False, True]))
    with_it = graph.consensus_force(0, positions)
    assert np.max(np.abs(np.array(absent["outputs"][11:14]) - without)) <= TOLERANCE
    assert np.max(np.abs(np.array(present["outputs"][11:14]) - with_it)) <= TOLERANCE
    assert np.max(np.abs(without - with_it)) > 1e-4


def _export(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, str]:
    """``sil fmu export-controller ARGS`` in this process: its exit status and stderr."""
    try:
        status = main(["fmu", "export-controller", *args])
    except SystemExit as exc:  # argparse's
        status = int(exc.code or 0)
    return status, capsys.readouterr().err


@pytest.mark.parametrize("args", [
    ("--controller", "smc"), ("--uav", "4"), ("--uav", "2", "--uavs", "1"), ("--fmi", "4"),
    ("--uav", "0"), ("--case", "9"), ("--tuning", "fast"),
])
def test_export_controller_bad_options_are_one_line_and_exit_2(
        tmp_path: Path, capsys: pytest.CaptureFixture[str], args: tuple[str, ...]) -> None:
    out = tmp_path / "c.fmu"
    status, err = _export(capsys, *args, "--out", str(out))
    assert status == 2 and len(err.strip().splitlines()) == 1, err
    assert not out.exists()


def test_export_controller_refuses_a_bad_out(tmp_path: Path,
                                             capsys: pytest.CaptureFixture[str]) -> None:
    for out in (tmp_path / "c.txt", tmp_path / "missing" / "c.fmu", tmp_path):
        status, err = _export(capsys, "--out", str(out))
        assert status == 2 and len(err.strip().splitlines()) == 1, err
    status, err = _export(capsys, "--out", str(tmp_path / "smc.fmu"), "--controller", "smc")
    assert "not an MPC" in err


def test_export_controller_prints_the_fmu_path(tmp_path: Path,
                                               capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "uav2.fmu"
    assert main(["fmu", "export-controller", "--uav", "2", "--controller", "rmpc", "--tuning",
                 "paper", "--fmi", "3", "--out", str(out)]) == 0
    assert capsys.readouterr().out.strip().splitlines()[-1] == str(out)
    md = read_model_description(str(out))
    assert md.fmiVersion == "3.0" and "uav1_x" in {v.name for v in md.modelVariables}


def test_the_command_exports_with_the_pinned_kernels_and_says_so(tmp_path: Path) -> None:
    out = tmp_path / "uav2.fmu"
    done = subprocess.run([sys.executable, "-m", "sil.cli", "fmu", "export-controller",
                           "--case", "2", "--uav", "2", "--fmi", "3", "--out", str(out)],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    description = read_model_description(str(out)).description
    assert "UAV 2 of 3" in description
    assert "math kernels pinned: OpenBLAS Nehalem, 1 thread" in description


def test_a_compiler_that_fails_is_exit_1_not_a_usage_error(
        tmp_path: Path, capsys: pytest.CaptureFixture[str],
        monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("CC", "false")  # a compiler that fails every compile
    out = tmp_path / "c.fmu"
    status, err = _export(capsys, "--out", str(out))
    assert status == 1 and len(err.strip().splitlines()) == 1, err
    assert err.startswith("sil fmu: error: ") and not out.exists()
