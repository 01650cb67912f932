"""The formation as an SSP system (``sil fmu export-system``, ``sil fmu run-system``): Case 2,
three UAVs, IMPC, the archive's default step ``T_R / 10``.

- the archive's description is valid against the SSP 1.0 schema (FMPy's validating reader);
  it holds 3 plant FMUs, 3 controller FMUs and the scenario FMU, each valid for FMPy, wired as
  the formation graph says;
- our Gauss-Seidel master flies the library's in-process run (``fly_in_process``, what ``sil
  run --inprocess`` flies) within :data:`GAUSS_SEIDEL_TOLERANCE_M` over the 60 s (the run's
  attitude target crosses MAVLink as float32, the system's does not), and the same bits at
  ``T_R`` and at ``T_R / 10``;
- OSP libcosim runs the archive itself (its SSP parser, its loader, its Jacobi fixed-step
  algorithm): every plant state at every communication point is our Jacobi master's within
  :data:`LIBCOSIM_TOLERANCE_M` (libcosim counts time in integer nanoseconds, so its step sizes
  differ from ``T_R / 10`` in their last bits);
- Jacobi feeds every command one communication step late: at ``T_R / 10`` it moves the flight
  by less than :data:`JACOBI_BOUND_M`; at ``T_R`` it drives the attitude loop into a limit
  cycle (roll/pitch rates beyond twice their bound), which is why the archive steps at
  ``T_R / 10``;
- ``sil fmu run-system`` logs the flight as a run: ``sil info`` reads it, with the in-process
  run's metrics; ``sil replay --verify`` finds the FMUs' commands the library's; Ctrl-C leaves a
  readable log (exit 130); bad input is one line and exit 2.
"""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest
from fmpy.ssp.ssd import read_ssd
from fmpy.validation import validate_fmu

from controller.tunings import get_tuning
from fmu.ssp import read_ssp
from sil.cli.entry import main
from sil.experiment.scenario_files import load_case
from sil.simulation.closed_loop import fly_in_process
from sil.simulation.ground import Ground
from sil.simulation.system_export import export_system
from sil.simulation.system_run import fly_system

#: Gauss-Seidel against the in-process run over 60 s (measured 4.5e-8 m).
GAUSS_SEIDEL_TOLERANCE_M = 1e-6
#: libcosim against our Jacobi master (measured 2.7e-11 m over 60 s).
LIBCOSIM_TOLERANCE_M = 1e-8
#: Jacobi at T_R / 10 against the in-process run (measured 0.72 mm over 60 s).
JACOBI_BOUND_M = 0.005
#: The Jacobi flights' length here: through the first impulse (13-14 s).
JACOBI_S = 16.0
RATE_BOUND_RAD_S = 0.76


@pytest.fixture(scope="module")
def system(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return export_system("2", 3, "impc", "default",
                         tmp_path_factory.mktemp("system") / "case2.ssp")


@pytest.fixture(scope="module")
def reference() -> np.ndarray:
    """``sil run --inprocess --case 2 --uavs 3``'s states at every TS tick."""
    flight = fly_in_process(load_case("2"), get_tuning("default"), 3)
    assert flight.completed and flight.states.shape[0] == 1200
    return flight.states


@pytest.fixture(scope="module")
def jacobi(system: Path) -> np.ndarray:
    """Our Jacobi master's plant states at every 1 ms communication point."""
    return fly_system(system, "jacobi", duration_s=JACOBI_S).step_states


def test_the_archive_holds_the_formation_wired_by_its_graph(system: Path,
                                                             tmp_path: Path) -> None:
    assert read_ssd(str(system), validate=True).name == "formation_case2_3uavs_impc"  # schema
    ssp = read_ssp(system)
    assert [c.name for c in ssp.components] == [
        "controller_uav1", "controller_uav2", "controller_uav3", "plant_uav1", "plant_uav2",
        "plant_uav3", "scenario"]
    assert (ssp.step_size_s, ssp.stop_time_s) == (0.001, 60.0)
    fed = {(c.end_element, c.end_connector): (c.start_element, c.start_connector)
           for c in ssp.connections}
    # the complete graph of three: each controller hears both others' plants
    assert fed["controller_uav1", "uav3_vx"] == ("plant_uav3", "vx")
    assert fed["controller_uav3", "uav2_z"] == ("plant_uav2", "z")
    assert fed["controller_uav2", "psi_dot"] == ("plant_uav2", "psi_dot")
    assert fed["plant_uav2", "torque_pitch"] == ("controller_uav2", "torque_pitch")
    assert fed["plant_uav3", "dist_x"] == ("scenario", "uav3_dist_x")
    assert fed["controller_uav1", "y_r"] == ("scenario", "uav1_y_r")
    assert len(ssp.connections) == 3 * (12 + 2 * 6 + 7 + 4 + 6)
    assert ssp.component("plant_uav2").parameters["x0"] == pytest.approx(0.1)
    with zipfile.ZipFile(system) as archive:
        for source in sorted({c.source for c in ssp.components}):
            path = tmp_path / Path(source).name
            path.write_bytes(archive.read(source))
            assert validate_fmu(str(path)) == [], source


def test_gauss_seidel_flies_the_in_process_run(system: Path, reference: np.ndarray) -> None:
    flight = fly_system(system, "gauss-seidel", substeps=1)
    deviation = np.abs(flight.result.states[:, :, :3] - reference[:, :, :3]).max()
    assert 0.0 < deviation <= GAUSS_SEIDEL_TOLERANCE_M, deviation
    # the ground is not in the system: the run never comes down to it
    assert reference[:, :, 2].min() > Ground(9.81).rest_depth_m
    # at the archive's own step (T_R / 10) the same bits: each command is flown the whole
    # period, and ten RK4 steps of 1 ms are ten RK4 steps of 1 ms
    fine = fly_system(system, "gauss-seidel", duration_s=2.0)
    assert np.array_equal(fine.result.states, flight.result.states[:40])


def test_libcosim_runs_the_archive_as_our_jacobi_master(system: Path, jacobi: np.ndarray,
                                                        reference: np.ndarray) -> None:
    theirs = fly_system(system, "jacobi", duration_s=JACOBI_S, engine="libcosim").step_states
    assert theirs.shape == jacobi.shape == (16001, 3, 12)
    assert np.array_equal(theirs[0], jacobi[0])  # the start, before libcosim's first step
    assert np.abs(theirs - jacobi).max() <= LIBCOSIM_TOLERANCE_M
    ticks = theirs[::50][:-1]  # and libcosim's flight is the run's within a few millimetres
    gap = np.linalg.norm(ticks[:, :, :3] - reference[:len(ticks), :, :3], axis=2)
    assert gap.max() <= JACOBI_BOUND_M


def test_jacobi_at_a_tenth_of_t_r_flies_within_a_few_millimetres(
        jacobi: np.ndarray, reference: np.ndarray) -> None:
    ticks = jacobi[::50][:-1]  # every TS tick (50 communication steps of 1 ms)
    deviation = np.linalg.norm(ticks[:, :, :3] - reference[:len(ticks), :, :3], axis=2)
    assert 0.0 < deviation.max() <= JACOBI_BOUND_M
    assert np.abs(jacobi[:, :, 9:11]).max() <= RATE_BOUND_RAD_S + 0.01


def test_jacobi_at_t_r_drives_the_attitude_loop_into_a_limit_cycle(system: Path) -> None:
    late = fly_system(system, "jacobi", duration_s=5.0, substeps=1).step_states
    on_time = fly_system(system, "gauss-seidel", duration_s=5.0, substeps=1).step_states
    assert np.abs(on_time[:, :, 9:11]).max() <= RATE_BOUND_RAD_S + 0.01
    # past the start: rates swing beyond twice their bound, and keep swinging
    for second in range(1, 5):
        window = late[100 * second:100 * (second + 1), :, 9:11]
        assert np.abs(window).max() > 2 * RATE_BOUND_RAD_S


def test_run_system_logs_the_flight_as_a_run(system: Path, tmp_path: Path,
                                            capsys: pytest.CaptureFixture[str]) -> None:
    ours, theirs = tmp_path / "system.mcap", tmp_path / "inprocess.mcap"
    assert main(["fmu", "run-system", str(system), "--substeps", "1", "--log", str(ours),
                 "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["completed"] is True
    # the C controllers of the FMUs commanded, tick by tick, what the library's controllers
    # command on the recorded states: every SET_ATTITUDE_TARGET frame the same bytes
    assert main(["replay", str(ours), "--verify"]) == 0
    assert "3600 identical, 0 different" in capsys.readouterr().out
    assert main(["run", "--inprocess", "--case", "2", "--uavs", "3", "--log", str(theirs),
                 "--json"]) == 0
    capsys.readouterr()
    infos = []
    for log in (ours, theirs):
        assert main(["info", str(log), "--json"]) == 0
        infos.append(json.loads(capsys.readouterr().out))
    assert infos[0]["flown"] == "sil fmu run-system: fmpy, gauss-seidel, 10 ms steps"
    assert infos[0]["completed"]
    for mine, run in zip(infos[0]["uavs_metrics"], infos[1]["uavs_metrics"], strict=True):
        assert mine["rms_tracking_m"] == pytest.approx(run["rms_tracking_m"], abs=1e-6)
        assert mine["rms_formation_m"] == pytest.approx(run["rms_formation_m"], abs=1e-6)
        assert mine["softened_ticks"] == run["softened_ticks"]
        assert mine["speed"] == pytest.approx(run["speed"], abs=1e-4)
        assert mine["qp_ticks"] is None  # the FMUs do not time themselves: not a 0


@pytest.mark.parametrize(("args", "message"), [
    (["fmu", "export-system", "--substeps", "0", "--out", "{tmp}/a.ssp"], "--substeps"),
    (["fmu", "export-system", "--substeps", "2000", "--out", "{tmp}/a.ssp"], "1..1000"),
    (["fmu", "export-system", "--duration", "100", "--out", "{tmp}/a.ssp"], "scenario's 60"),
    (["fmu", "export-system", "--controller", "smc", "--out", "{tmp}/a.ssp"], "does not export"),
    (["fmu", "export-system", "--out", "{tmp}/a.fmu"], "ends in .ssp"),
    (["fmu", "run-system", "{tmp}/none.ssp", "--log", "{tmp}/a.mcap"], "no such SSP archive"),
    (["fmu", "run-system", "{tmp}/text.ssp", "--log", "{tmp}/a.mcap"], "not an SSP archive"),
    (["fmu", "run-system", "{tmp}/foreign.ssp", "--log", "{tmp}/a.mcap"],
     "not a system of sil fmu export-system"),
])
def test_bad_input_is_one_line_and_exit_2(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                          args: list[str], message: str) -> None:
    (tmp_path / "text.ssp").write_text("no zip")
    with zipfile.ZipFile(tmp_path / "foreign.ssp", "w") as archive:
        archive.writestr("SystemStructure.ssd", "<x/>")
    try:
        status = main([a.format(tmp=tmp_path) for a in args])
    except SystemExit as exc:  # argparse's
        status = int(exc.code or 0)
    err = capsys.readouterr().err.strip()
    assert status == 2 and message in err and len(err.splitlines()) == 1, err
    assert not (tmp_path / "a.mcap").exists() and not (tmp_path / "a.ssp").exists()


def test_run_system_in_libcosim_logs_what_libcosim_flew(system: Path, tmp_path: Path,
                                                       capsys: pytest.CaptureFixture[str]) -> None:
    log = tmp_path / "libcosim.mcap"
    assert main(["fmu", "run-system", str(system), "--engine", "libcosim", "--order", "jacobi",
                 "--duration", "2", "--log", str(log), "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["completed"] is True
    assert main(["info", str(log), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["flown"] == "sil fmu run-system: libcosim, jacobi, 1 ms steps"
    assert info["duration_s"] == 2.0
    assert main(["replay", str(log), "--verify"]) == 0
    assert "120 identical, 0 different" in capsys.readouterr().out
    status = main(["fmu", "run-system", str(system), "--engine", "libcosim",
                   "--log", str(tmp_path / "gs.mcap")])
    assert status == 2 and "Jacobi" in capsys.readouterr().err


def test_ctrl_c_stops_run_system_with_a_readable_log(system: Path, tmp_path: Path) -> None:
    log = tmp_path / "interrupted.mcap"
    sil = Path(sys.executable).with_name("sil")
    flight = subprocess.Popen([str(sil), "fmu", "run-system", str(system), "--log", str(log)],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 60
    while time.monotonic() < deadline and (not log.exists() or log.stat().st_size < 100_000):
        time.sleep(0.2)  # until a few ticks are written (the 60 s flight takes about 20 s)
    flight.send_signal(signal.SIGINT)
    out, err = flight.communicate(timeout=60)
    assert flight.returncode == 130, err
    assert "stopped early" in out
    info = subprocess.run([str(sil), "info", str(log), "--json"], capture_output=True,
                          text=True, timeout=60)
    summary = json.loads(info.stdout)
    assert info.returncode == 0 and not summary["completed"] and 0 < summary["duration_s"] < 60
