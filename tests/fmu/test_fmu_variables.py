"""The FMU's variables come from one table, the ModelVariables of modelDescription.xml.

``fmu/build.py`` generates ``variables.h`` from it; a table the C glue cannot serve is refused
before compiling (value references out of order, causalities mixed, a start missing, ...), and
one whose outputs or inputs are not in the model's order (model.h) fails the compile.
"""

from __future__ import annotations

import re
import shutil
import xml.etree.ElementTree as ET
import zipfile
from collections.abc import Callable
from pathlib import Path

import pytest

from fmu import build
from fmu.build import FmuBuildError, build_fmu, fmu_sources_dir, variables_header
from fmu.validation import validate_fmu

Variables = list[ET.Element]


def edited_description(tmp_path: Path, edit: Callable[[Variables], None]) -> Path:
    """A copy of the FMU's modelDescription.xml whose ScalarVariables ``edit`` changed."""
    tree = ET.parse(fmu_sources_dir() / "modelDescription.xml")
    table = tree.getroot().find("ModelVariables")
    assert table is not None
    variables = list(table)
    edit(variables)
    for v in list(table):
        table.remove(v)
    table.extend(variables)
    path = tmp_path / "modelDescription.xml"
    tree.write(path, encoding="UTF-8", xml_declaration=True)
    return path


def by_name(variables: Variables, name: str) -> ET.Element:
    return next(v for v in variables if v.get("name") == name)


def test_the_header_is_the_table() -> None:
    header = variables_header(fmu_sources_dir() / "modelDescription.xml")
    names = re.findall(r'^    "(\w+)",$', header, re.M)
    assert names[:3] == ["x", "y", "z"] and names[12] == "thrust" and names[-1] == "h_internal"
    assert re.findall(r"^#define (VR_\w+) (\d+)u", header, re.M) == [
        ("VR_STATE0", "0"), ("VR_INPUT0", "12"), ("VR_PARAM0", "23")]
    assert "    0.0075, /* Ixx */" in header and "    6e-05, /* Jr */" in header
    assert header == variables_header(fmu_sources_dir() / "modelDescription.xml")


def renumber(variables: Variables) -> None:
    by_name(variables, "mass").set("valueReference", "40")


def parameter_first(variables: Variables) -> None:
    variables.insert(0, variables.pop(-1))
    for index, v in enumerate(variables):
        v.set("valueReference", str(index))


def no_start(variables: Variables) -> None:
    real = by_name(variables, "g").find("Real")
    assert real is not None
    del real.attrib["start"]


def an_integer(variables: Variables) -> None:
    real = by_name(variables, "vz").find("Real")
    assert real is not None
    real.tag = "Integer"


def same_c_name(variables: Variables) -> None:
    by_name(variables, "Iyy").set("name", "ixx")


def local_variable(variables: Variables) -> None:
    by_name(variables, "dist_z").set("causality", "local")


@pytest.mark.parametrize(("edit", "why"), [
    (renumber, "mass has value reference 40, expected 23"),
    (parameter_first, "x (output) comes after a parameter"),
    (no_start, "g (parameter) needs a finite start value"),
    (an_integer, "vz is of type Integer"),
    (same_c_name, "ixx and Ixx are one VR_ name in C"),
    (local_variable, "dist_z has causality local"),
])
def test_a_table_the_glue_cannot_serve_is_refused(
    tmp_path: Path, edit: Callable[[Variables], None], why: str
) -> None:
    with pytest.raises(FmuBuildError, match="the ModelVariables cannot be served") as error:
        variables_header(edited_description(tmp_path, edit))
    assert why in str(error.value)


def test_an_unreadable_description_is_a_build_error(tmp_path: Path) -> None:
    path = tmp_path / "modelDescription.xml"
    path.write_text("<fmiModelDescription")
    with pytest.raises(FmuBuildError, match="Cannot read"):
        variables_header(path)


def test_inputs_out_of_the_model_order_fail_the_compile(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """dist_x and dist_y swapped in the table: fmi2DoStep would feed one as the other."""
    sources = tmp_path / "quadrotor"
    shutil.copytree(fmu_sources_dir(), sources)

    def swap(variables: Variables) -> None:
        by_name(variables, "dist_x").set("name", "dist_tmp")
        by_name(variables, "dist_y").set("name", "dist_x")
        by_name(variables, "dist_tmp").set("name", "dist_y")

    edited_description(sources, swap)
    monkeypatch.setattr(build, "fmu_sources_dir", lambda: sources)
    with pytest.raises(FmuBuildError, match="Compiling the FMU failed") as error:
        build_fmu(cache_dir=tmp_path / "cache")
    assert "inputs_are_the_model_inputs" in str(error.value)


def test_validation_refuses_a_shipped_header_of_another_table(fmu_path: Path,
                                                              tmp_path: Path) -> None:
    altered = tmp_path / "Quadrotor.fmu"
    with zipfile.ZipFile(fmu_path) as source, zipfile.ZipFile(altered, "w") as target:
        for item in source.infolist():
            data = source.read(item)
            if item.filename == "sources/variables.h":
                data = data.replace(b"VR_MASS =", b"VR_MASS_KG =")
            target.writestr(item, data)
    assert validate_fmu(altered, simulate=False) == [
        "sources/variables.h is not the one modelDescription.xml generates"]
