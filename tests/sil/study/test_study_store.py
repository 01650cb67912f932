"""A study's rows on disk: typed back, a line cut by a kill, Parquet parts, foreign files."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from sil.study.robustness_spec import StudyError, StudySpec, study_from_options
from sil.study.sample_flight import columns, error_row
from sil.study.store import StudyStore, read_flights, read_rows

SPEC = study_from_options("2", ("impc", "rmpc"), 4, 5, 1, 1.0, "default", {},
                          ["link.delay_ticks=0:3", "link.loss_probability=0:0.2"])


def a_row(sample: int, controller: str, study: StudySpec = SPEC) -> dict:
    """A row of every column type (an error row, then metrics of each type filled in)."""
    row = error_row(study, sample, controller, RuntimeError("line one\nline, two \"quoted\""))
    row.update(completed=True, crashed=1, rms_tracking_m=0.1 + sample, max_tracking_m=math.inf,
               softened_ticks=3, success=True)
    return row


def stored(directory: Path, keys: list[tuple[int, str]], row_format: str = "csv") -> None:
    store = StudyStore.open(directory, SPEC, row_format)
    for sample, controller in keys:
        store.add(a_row(sample, controller), 0.5, "tcp://worker:1", 100.0)
    store.close()


def same(left: list[dict], right: list[dict]) -> bool:
    """Equal rows, NaN equal to NaN."""
    def key(row: dict) -> list:
        return [("nan" if isinstance(v, float) and math.isnan(v) else v) for v in row.values()]
    return [key(r) for r in left] == [key(r) for r in right]


@pytest.mark.parametrize("row_format", ["csv", "parquet"])
def test_rows_come_back_typed_and_sorted(tmp_path: Path, row_format: str) -> None:
    stored(tmp_path, [(2, "rmpc"), (0, "rmpc"), (2, "impc"), (0, "impc")], row_format)
    rows = read_rows(tmp_path)
    assert [(r["sample"], r["controller"]) for r in rows] == [
        (0, "impc"), (0, "rmpc"), (2, "impc"), (2, "rmpc")]
    assert same(rows, [a_row(s, c) for s, c in ((0, "impc"), (0, "rmpc"), (2, "impc"),
                                                 (2, "rmpc"))])
    kinds = columns(SPEC)
    for name, value in rows[0].items():
        assert type(value) is kinds[name], name
    assert type(rows[0]["vary.link.delay_ticks"]) is int
    assert rows[0]["stop_reason"] == 'error: RuntimeError: line one line, two "quoted"'
    assert [(f["sample"], f["controller"]) for f in read_flights(tmp_path)] == [
        (2, "rmpc"), (0, "rmpc"), (2, "impc"), (0, "impc")]
    again = StudyStore.open(tmp_path, SPEC, row_format)  # resumed: what is stored is done
    assert again.done == {(0, "impc"), (0, "rmpc"), (2, "impc"), (2, "rmpc")}
    again.close()


def test_a_row_cut_by_a_kill_is_not_a_row_and_the_resumed_study_writes_it_whole(
        tmp_path: Path) -> None:
    stored(tmp_path, [(0, "impc"), (1, "impc")])
    rows_csv = tmp_path / "rows.csv"
    whole = rows_csv.read_bytes()
    lines = whole.splitlines(keepends=True)
    rows_csv.write_bytes(b"".join(lines[:2]) + lines[2][:40])  # the second row cut mid-line
    assert [r["sample"] for r in read_rows(tmp_path)] == [0]
    store = StudyStore.open(tmp_path, SPEC, "csv")
    assert store.done == {(0, "impc")}
    store.add(a_row(1, "impc"), 0.5, "w", 1.0)
    store.close()
    assert rows_csv.read_bytes() == whole
    assert same(read_rows(tmp_path), [a_row(0, "impc"), a_row(1, "impc")])


def test_parquet_parts_are_whole_a_partial_one_is_ignored(tmp_path: Path) -> None:
    stored(tmp_path, [(0, "impc")], "parquet")
    stored(tmp_path, [(1, "impc")], "parquet")
    assert sorted(p.name for p in (tmp_path / "rows").iterdir()) == [
        "part-00000.parquet", "part-00001.parquet"]
    (tmp_path / "rows" / ".part-00002.parquet.partial").write_bytes(b"PAR1 cut")
    assert [r["sample"] for r in read_rows(tmp_path)] == [0, 1]


def test_a_directory_that_is_not_ours_is_refused_in_one_line(tmp_path: Path) -> None:
    (tmp_path / "notes.txt").write_text("mine")
    with pytest.raises(StudyError, match="not a study directory") as caught:
        StudyStore.open(tmp_path, SPEC, "csv")
    assert "\n" not in str(caught.value)
    with pytest.raises(StudyError, match="not a study directory"):
        read_rows(tmp_path / "absent")


@pytest.mark.parametrize(("name", "content", "named"), [
    ("rows.csv", "a,b,c\n1,2,3\n", "its columns are not the study's"),
    ("flights.csv", "when,who\n", "its columns are not the study's"),
    ("rows.csv", None, "fields, expected"),
])
def test_a_file_of_the_study_that_is_not_ours_is_refused(tmp_path: Path, name: str,
                                                         content: str | None,
                                                         named: str) -> None:
    stored(tmp_path, [(0, "impc")])
    path = tmp_path / name
    path.write_text(content if content is not None else path.read_text() + "1,impc\n")
    with pytest.raises(StudyError, match=named):
        StudyStore.open(tmp_path, SPEC, "csv")


def test_a_foreign_part_file_and_a_row_stored_twice_are_refused(tmp_path: Path) -> None:
    stored(tmp_path, [(0, "impc")], "parquet")
    (tmp_path / "rows" / "part-00007.parquet").write_bytes(b"not parquet")
    with pytest.raises(StudyError, match="not a Parquet file of this study"):
        read_rows(tmp_path)
    (tmp_path / "rows" / "part-00007.parquet").unlink()
    (tmp_path / "rows" / "data.bin").write_bytes(b"")
    with pytest.raises(StudyError, match="not a part of this study's rows"):
        read_rows(tmp_path)
    other = tmp_path / "csv"
    stored(other, [(0, "impc")])
    rows_csv = other / "rows.csv"
    rows_csv.write_text(rows_csv.read_text() + rows_csv.read_text().splitlines()[1] + "\n")
    with pytest.raises(StudyError, match="stored twice"):
        read_rows(other)


def test_one_study_writes_a_directory_at_a_time(tmp_path: Path) -> None:
    first = StudyStore.open(tmp_path, SPEC, "csv")
    try:
        with pytest.raises(StudyError, match="another study is writing it now"):
            StudyStore.open(tmp_path, SPEC, "csv")
    finally:
        first.close()
    StudyStore.open(tmp_path, SPEC, "csv").close()
