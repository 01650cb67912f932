"""The `sil` command line, run as a real subprocess (the installed console script's module)."""

from __future__ import annotations

import json
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest
from sil_processes import WORK_DIR

ROOT = Path(__file__).resolve().parents[3]


def sil(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "sil.cli", *args],
        capture_output=True, text=True, timeout=300, cwd=cwd or WORK_DIR,
    )


def test_help_lists_every_command() -> None:
    out = sil("--help")
    assert out.returncode == 0
    for command in ("fmu", "analyze", "run", "bench"):
        assert command in out.stdout
    for command in ("run", "analyze", "fmu", "bench"):
        sub = sil(command, "--help")
        assert sub.returncode == 0 and "usage: sil" in sub.stdout


def test_fmu_build_prints_path_last_and_validates(tmp_path: Path) -> None:
    out = sil("fmu", "build")
    assert out.returncode == 0
    path = Path(out.stdout.strip().splitlines()[-1])
    assert path.suffix == ".fmu" and path.is_file()
    with zipfile.ZipFile(path) as archive:
        names = archive.namelist()
    assert "binaries/linux64/Quadrotor.so" in names
    assert any(n.startswith("sources/") for n in names)
    valid = sil("fmu", "validate", str(path))
    assert valid.returncode == 0, valid.stdout + valid.stderr
    info = sil("fmu", "info", str(path))
    assert info.returncode == 0
    for name in ("thrust", "torque_roll", "dist_z", "psi_dot", "h_internal"):
        assert name in info.stdout


def test_fmu_validate_rejects_a_non_fmu(tmp_path: Path) -> None:
    bogus = tmp_path / "bogus.fmu"
    bogus.write_bytes(b"not a zip")
    out = sil("fmu", "validate", str(bogus))
    assert out.returncode != 0


def test_analyze_json_has_table_1_shape(tmp_path: Path) -> None:
    plot = tmp_path / "poles.png"
    out = sil("analyze", "--tuning", "paper", "--json", "--plot", str(plot))
    assert out.returncode == 0, out.stderr
    report = json.loads(out.stdout)
    assert report["tuning"] == "paper"
    for sub in ("ts", "rs"):
        for kind in ("rmpc", "impc"):
            entry = report[sub][kind]
            assert entry["condition_number"] >= 1.0
            assert 0.0 < entry["spectral_radius"] < 1.0
        assert report[sub]["impc"]["dlqr_sigma_spectral_radius"] < report[sub]["impc"]["beta"]
    assert report["paper"]["ts"]["rmpc"]["condition_number"] == pytest.approx(3462.9)
    assert plot.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_run_inprocess_reports_metrics() -> None:
    out = sil("run", "--uavs", "3", "--case", "1", "--inprocess", "--duration", "5", "--json")
    assert out.returncode == 0, out.stderr
    summary = json.loads(out.stdout)
    assert summary["completed"] is True
    assert [row["uav"] for row in summary["uavs"]] == [1, 2, 3]
    assert all(row["peak_thrust_n"] <= 11.23 for row in summary["uavs"])


@pytest.mark.parametrize(
    "args",
    [
        ("run", "--uavs", "0"),
        ("run", "--uavs", "three"),
        ("run", "--case", "7"),
        ("run", "--scenario", "/nonexistent/scenario.toml"),
        ("run", "--controller", "pid"),
        ("run", "--duration", "-1"),
        ("run", "--bogus"),
        ("analyze", "--tuning", "fast"),
        ("fmu", "validate", "/nonexistent.fmu"),
        ("frobnicate",),
        # Issue 15: a home that is not on Earth was accepted (and NaN sent to ground stations).
        ("run", "--inprocess", "--duration", "0.2", "--home", "1,2"),
        ("run", "--inprocess", "--duration", "0.2", "--home", "nan,nan,nan"),
        ("run", "--inprocess", "--duration", "0.2", "--home", "100,0,0"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(args: tuple[str, ...]) -> None:
    out = sil(*args)
    assert out.returncode == 2, (out.returncode, out.stderr)
    lines = [line for line in out.stderr.splitlines() if line.strip()]
    assert len(lines) == 1, out.stderr
    assert "Traceback" not in out.stderr


def test_bad_scenario_names_the_key(tmp_path: Path) -> None:
    text = (ROOT / "sil/experiment/scenarios/case1.toml").read_text()
    bad = tmp_path / "bad.toml"
    bad.write_text(text.replace("velocity_max_m_s = 1.5", "velocity_max_m_s = -1.5"))
    out = sil("run", "--scenario", str(bad), "--inprocess")
    assert out.returncode == 2
    assert "limits.velocity_max_m_s" in out.stderr
    broken = tmp_path / "broken.toml"
    broken.write_text("[scenario\n")
    out = sil("run", "--scenario", str(broken), "--inprocess")
    assert out.returncode == 2 and "not valid TOML" in out.stderr


def test_unwritable_plot_path_is_refused(tmp_path: Path) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("x")
    out = sil("analyze", "--plot", str(blocker / "poles.png"))
    assert out.returncode == 2
    assert len(out.stderr.strip().splitlines()) == 1


def _run_id_of(log: Path) -> str:
    from sil.logs.reader import read_log
    from sil.wire.runspec import RunSpec

    return RunSpec.from_json(read_log(log).metadata["spec"]["json"]).run_id


def _run_id_of_bytes(data: bytes, directory: Path) -> str:
    copy = directory / "copy.mcap"
    copy.write_bytes(data)
    return _run_id_of(copy)


def test_an_existing_log_is_never_overwritten_unless_asked(tmp_path: Path) -> None:
    """Issue 15, 6: the second run to the same --log is refused with one line and leaves the
    first log as it was; --force overwrites it.  A log that cannot be written is refused
    before anything starts."""
    log = tmp_path / "once.mcap"
    first = sil("run", "--inprocess", "--duration", "0.5", "--log", str(log))
    assert first.returncode == 0, first.stderr
    written = log.read_bytes()
    again = sil("run", "--inprocess", "--duration", "0.5", "--log", str(log))
    assert again.returncode == 2
    assert again.stderr.strip() == (f"sil run: error: the log {log} exists: give another --log, "
                                    "or --force to overwrite it")
    assert log.read_bytes() == written
    forced = sil("run", "--inprocess", "--duration", "0.5", "--log", str(log), "--force")
    assert forced.returncode == 0, forced.stderr
    # The distributed run's recorder overwrites it too (it refused: sil run exited 3).
    distributed = sil("run", "--duration", "0.5", "--log", str(log), "--force")
    assert distributed.returncode == 0, distributed.stderr
    assert _run_id_of(log) != _run_id_of_bytes(written, tmp_path)
    blocked = tmp_path / "a-file"
    blocked.write_text("not a directory")
    refused = sil("run", "--inprocess", "--duration", "0.5", "--log", str(blocked / "x.mcap"))
    assert refused.returncode == 2
    assert refused.stderr.startswith(f"sil run: error: cannot write the log {blocked / 'x.mcap'}")
    assert refused.stderr.count("\n") == 1
