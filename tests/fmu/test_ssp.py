"""The SSP archive (:mod:`fmu.ssp`): what it writes is what it reads back, in the literal
prefixes OSP libcosim's parser needs, and a bad archive is one line of error."""

from __future__ import annotations

import zipfile
from pathlib import Path

import pytest

from fmu.ssp import (
    SSD_NAME,
    Component,
    Connection,
    Connector,
    SspError,
    SystemStructure,
    read_ssp,
    system_structure_xml,
    write_ssp,
)


def _system(**changes: object) -> SystemStructure:
    source = Component("source", "resources/a.fmu", (Connector("y", "output"),
                                                     Connector("flag", "output", "Integer")))
    sink = Component("sink", "resources/b.fmu", (Connector("u", "input"),
                                                 Connector("flag", "input", "Integer")),
                     {"gain": 2.5, "x0": -0.1})
    fields = dict(name="demo", description="two FMUs", components=(source, sink),
                  connections=(Connection("source", "y", "sink", "u"),
                               Connection("source", "flag", "sink", "flag")),
                  step_size_s=0.01, stop_time_s=1.5)
    fields.update(changes)
    return SystemStructure(**fields)  # type: ignore[arg-type]


def _resources(tmp_path: Path) -> dict[str, Path]:
    out = {}
    for name in ("a", "b"):
        path = tmp_path / f"{name}.fmu"
        path.write_bytes(name.encode() * 10)
        out[f"resources/{name}.fmu"] = path
    return out


def test_what_is_written_is_read_back(tmp_path: Path) -> None:
    system = _system()
    path = write_ssp(system, _resources(tmp_path), tmp_path / "demo.ssp")
    assert read_ssp(path) == system
    with zipfile.ZipFile(path) as archive:
        names = set(archive.namelist())
        assert archive.read("resources/b.fmu") == b"b" * 10
    assert names == {SSD_NAME, "parameters/sink.ssv", "resources/a.fmu", "resources/b.fmu"}


def test_the_description_uses_the_prefixes_libcosim_reads() -> None:
    text = system_structure_xml(_system()).decode()
    for tag in ("<ssd:SystemStructureDescription", "<ssd:Component", "<ssd:Connector",
                "<ssc:Real", "<ssc:Integer", "<ssd:ParameterBinding", "<ssd:Connection",
                "<ssd:DefaultExperiment", "<ssc:Annotation", "<osp:FixedStepAlgorithm"):
        assert tag in text, tag
    assert 'baseStepSize="0.01"' in text and 'stopTime="1.5"' in text


@pytest.mark.parametrize(("changes", "message"), [
    ({"connections": (Connection("sink", "u", "source", "y"),)}, "is not an output feeding"),
    ({"connections": (Connection("source", "flag", "sink", "u"),)}, "is not an output feeding"),
    ({"connections": (Connection("source", "y", "sink", "u"),) * 2}, "is fed twice"),
    ({"connections": (Connection("nobody", "y", "sink", "u"),)}, "no component 'nobody'"),
    ({"connections": (Connection("source", "z", "sink", "u"),)}, "no connector 'z'"),
    ({"step_size_s": 0.0}, "must be positive and finite"),
    ({"stop_time_s": float("inf")}, "must be positive and finite"),
])
def test_an_inconsistent_system_is_refused(tmp_path: Path, changes: dict, message: str) -> None:
    with pytest.raises(SspError, match=message):
        write_ssp(_system(**changes), _resources(tmp_path), tmp_path / "bad.ssp")
    assert not (tmp_path / "bad.ssp").exists()


def test_a_missing_fmu_is_refused(tmp_path: Path) -> None:
    resources = _resources(tmp_path)
    del resources["resources/b.fmu"]
    with pytest.raises(SspError, match=r"no FMU given for resources/b\.fmu"):
        write_ssp(_system(), resources, tmp_path / "demo.ssp")
    assert list(tmp_path.glob("*.ssp*")) == []  # no partial file left


def _zip(path: Path, files: dict[str, bytes]) -> Path:
    with zipfile.ZipFile(path, "w") as archive:
        for name, data in files.items():
            archive.writestr(name, data)
    return path


def test_bad_archives_are_one_line_errors(tmp_path: Path) -> None:
    good = write_ssp(_system(), _resources(tmp_path), tmp_path / "demo.ssp")
    with zipfile.ZipFile(good) as archive:
        files = {name: archive.read(name) for name in archive.namelist()}
    (tmp_path / "text.ssp").write_text("not a zip")
    cases = {
        tmp_path / "text.ssp": "not an SSP archive",
        _zip(tmp_path / "empty.ssp", {}): f"no {SSD_NAME}",
        _zip(tmp_path / "notxml.ssp", {SSD_NAME: b"<ssd:"}): "is not XML",
        _zip(tmp_path / "nofmu.ssp", {k: v for k, v in files.items()
                                      if k != "resources/a.fmu"}): "is not in the archive",
        _zip(tmp_path / "noset.ssp", {k: v for k, v in files.items()
                                      if not k.endswith(".ssv")}): "not a readable parameter",
        _zip(tmp_path / "nan.ssp", {**files, "parameters/sink.ssv": files[
            "parameters/sink.ssv"].replace(b'"2.5"', b'"two"')}): "is not a number",
    }
    for path, message in cases.items():
        with pytest.raises(SspError, match=message) as error:
            read_ssp(path)
        assert "\n" not in str(error.value)
