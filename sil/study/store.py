"""A study's directory: its configuration, its rows written as flights finish, its flights.

Layout of ``DIR``:

- ``study.json``: the study (:mod:`sil.study.robustness_spec`), written first, checked on resume;
- the rows, one per (sample, controller), the table of :func:`read_rows`:
  ``rows.csv`` (CSV, the default: a header, then one line per row, appended and flushed as
  each flight finishes), or ``rows/part-NNNNN.parquet`` (Parquet: one file per finished batch,
  written beside and renamed into place, so a part is whole or absent);
- ``flights.csv``: one line per flight whose row was stored (``sample, controller, wall_s,
  worker, rss_mib``: the flight's wall seconds, the worker that flew it and its resident memory
  after it), what differs from run to run and so is not in the table.  A sample in it twice
  was flown twice.

A CSV row cut by a kill in the middle of its line is not a row: :func:`read_rows` reads up to
the last whole line, and reopening the study cuts the file there, so the cut flight is flown
again.  A Parquet batch not yet written when the study was killed is flown again likewise.
What is not ours (a non-empty directory without ``study.json``, a header or a part file of
other columns) is refused in one line.
"""

from __future__ import annotations

import contextlib
import csv
import fcntl
import io
import os
import re
from collections.abc import Iterable
from pathlib import Path
from typing import IO, Any

from sil.study.robustness_spec import (
    STUDY_FILE,
    StudyError,
    StudySpec,
    check_saved,
    load_study,
    save_study,
)
from sil.study.sample_flight import columns

__all__ = ["FLIGHTS_CSV", "FLIGHT_COLUMNS", "FORMATS", "PARTS_DIR", "ROWS_CSV", "StudyStore",
           "read_flights", "read_rows"]

ROWS_CSV = "rows.csv"
FLIGHTS_CSV = "flights.csv"
PARTS_DIR = "rows"
_LOCK = ".lock"
#: The columns of ``flights.csv``, with their types.
FLIGHT_COLUMNS: dict[str, type] = {"sample": int, "controller": str, "wall_s": float,
                                   "worker": str, "rss_mib": float}
_PART = re.compile(r"part-(\d{5,})\.parquet")
FORMATS = ("csv", "parquet")


def _cell(value: Any) -> str:
    return repr(value) if isinstance(value, float) else str(value)


def _typed(kind: type, text: str, where: str) -> Any:
    try:
        if kind is bool:
            if text not in ("True", "False"):
                raise ValueError(text)
            return text == "True"
        return kind(text)
    except ValueError:
        raise StudyError(f"{where}: {text[:40]!r} is not a {kind.__name__}") from None


def _whole_lines(path: Path) -> tuple[bytes, int]:
    """The file's bytes up to its last newline, and how many bytes follow it (a cut line)."""
    data = path.read_bytes()
    end = data.rfind(b"\n") + 1
    return data[:end], len(data) - end


def _read_csv(path: Path, kinds: dict[str, type]) -> list[dict[str, Any]]:
    """The whole lines of a CSV file of ours, typed (``StudyError`` when it is not ours)."""
    data, _ = _whole_lines(path)
    try:
        lines = list(csv.reader(io.StringIO(data.decode())))
    except (UnicodeDecodeError, csv.Error) as exc:
        raise StudyError(f"{path}: not a file of this study ({exc})") from None
    if not lines:
        return []
    if lines[0] != list(kinds):
        raise StudyError(f"{path}: not a file of this study (its columns are not the study's)")
    out = []
    for number, line in enumerate(lines[1:], start=2):
        if len(line) != len(kinds):
            raise StudyError(f"{path}, line {number}: {len(line)} fields, expected {len(kinds)}")
        out.append({name: _typed(kind, text, f"{path}, line {number}, {name}")
                    for (name, kind), text in zip(kinds.items(), line, strict=True)})
    return out


def _arrow_schema(kinds: dict[str, type]) -> Any:
    import pyarrow as pa

    types = {int: pa.int64(), float: pa.float64(), bool: pa.bool_(), str: pa.string()}
    return pa.schema([(name, types[kind]) for name, kind in kinds.items()])


def _parts(directory: Path) -> list[Path]:
    """The part files of ``directory/rows``, in order (a foreign file there: ``StudyError``)."""
    parts_dir = directory / PARTS_DIR
    if not parts_dir.is_dir():
        return []
    parts = []
    for path in parts_dir.iterdir():
        if path.name.startswith(".") and path.name.endswith(".partial"):
            continue  # a part being written when the study was killed: not a part
        if not _PART.fullmatch(path.name) or not path.is_file():
            raise StudyError(f"{path}: not a part of this study's rows")
        parts.append(path)
    return sorted(parts)


def _read_parts(directory: Path, kinds: dict[str, type]) -> list[dict[str, Any]]:
    import pyarrow as pa
    import pyarrow.parquet as pq

    schema = _arrow_schema(kinds)
    rows: list[dict[str, Any]] = []
    for path in _parts(directory):
        try:
            table = pq.read_table(path)
        except (OSError, pa.ArrowException) as exc:
            raise StudyError(f"{path}: not a Parquet file of this study ({exc})") from None
        if not table.schema.equals(schema):
            raise StudyError(f"{path}: not a file of this study (its columns are not the "
                             "study's)")
        rows.extend(table.to_pylist())
    return rows


def _key(row: dict[str, Any]) -> tuple[int, str]:
    return row["sample"], row["controller"]


def read_rows(directory: Path) -> list[dict[str, Any]]:
    """The table of a study: every stored row, typed (int, float, bool, str), sorted by
    ``(sample, controller)``.

    Raises
    ------
    StudyError
        Not a study directory, a file that is not ours, or a row stored twice.
    """
    study, row_format = load_study(directory)
    kinds = columns(study)
    if row_format == "csv":
        path = directory / ROWS_CSV
        rows = _read_csv(path, kinds) if path.is_file() else []
    else:
        rows = _read_parts(directory, kinds)
    seen: set[tuple[int, str]] = set()
    for row in rows:
        if _key(row) in seen:
            raise StudyError(f"{directory}: sample {row['sample']} {row['controller']} is "
                             "stored twice")
        seen.add(_key(row))
    return sorted(rows, key=_key)


def read_flights(directory: Path) -> list[dict[str, Any]]:
    """The lines of ``flights.csv`` (one per flight whose row was stored), in finishing order."""
    path = directory / FLIGHTS_CSV
    return _read_csv(path, FLIGHT_COLUMNS) if path.is_file() else []


class StudyStore:
    """The open directory of a running study (one writer: a lock file holds it).

    Use :meth:`open`; :attr:`done` holds what the rows already have (not to be flown again).
    """

    def __init__(self, directory: Path, study: StudySpec, row_format: str, lock: IO[str],
                 done: set[tuple[int, str]]) -> None:
        self.directory, self.study, self.row_format = directory, study, row_format
        self.done = done
        self._lock = lock
        self._kinds = columns(study)
        self._batch: list[dict[str, Any]] = []
        self._batch_flights: list[list[str]] = []
        self._rows = _appender(directory / ROWS_CSV, self._kinds) if row_format == "csv" else None
        self._flights = _appender(directory / FLIGHTS_CSV, FLIGHT_COLUMNS)

    @classmethod
    def open(cls, directory: Path, study: StudySpec, row_format: str) -> StudyStore:
        """Create the study's directory, or reopen it to resume the same study.

        Raises
        ------
        StudyError
            A directory that is not ours, holds another study, or is being written by another
            study now.
        """
        if row_format not in FORMATS:
            raise StudyError(f"--format: must be csv or parquet, got {row_format!r}")
        if directory.exists() and not directory.is_dir():
            raise StudyError(f"--out {directory}: not a directory")
        if (directory.is_dir() and not (directory / STUDY_FILE).exists()
                and any(directory.iterdir())):
            raise StudyError(f"--out {directory}: not a study directory (it holds files but no "
                             f"{STUDY_FILE}): give a new or empty directory")
        try:
            directory.mkdir(parents=True, exist_ok=True)
            lock = (directory / _LOCK).open("a")
        except OSError as exc:
            raise StudyError(f"--out {directory}: {exc.strerror or exc}") from None
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            lock.close()
            raise StudyError(f"--out {directory}: another study is writing it now") from None
        try:
            if (directory / STUDY_FILE).exists():
                check_saved(directory, study, row_format)
            else:
                save_study(directory, study, row_format)
            for name in (ROWS_CSV, FLIGHTS_CSV):
                _cut_partial_line(directory / name)
            done = {_key(row) for row in read_rows(directory)}
            read_flights(directory)  # a foreign flights.csv is refused here, not later
        except BaseException:
            lock.close()
            raise
        return cls(directory, study, row_format, lock, done)

    def add(self, row: dict[str, Any], wall_s: float, worker: str, rss_mib: float) -> None:
        """Store a finished flight's row (CSV: now, flushed; Parquet: with its batch) and its
        line of ``flights.csv`` (after its row)."""
        if list(row) != list(self._kinds):
            raise ValueError("a row of other columns than the study's")
        flight = [str(row["sample"]), row["controller"], repr(float(wall_s)), worker,
                  repr(float(rss_mib))]
        self.done.add(_key(row))
        if self._rows is not None:
            _write_line(self._rows, [_cell(row[name]) for name in self._kinds])
            _write_line(self._flights, flight)
        else:
            self._batch.append(row)
            self._batch_flights.append(flight)

    def end_batch(self) -> None:
        """Parquet: write the batch's rows as the next part file (then their flights)."""
        if not self._batch:
            return
        import pyarrow as pa
        import pyarrow.parquet as pq

        parts_dir = self.directory / PARTS_DIR
        parts_dir.mkdir(exist_ok=True)
        existing = [int(_PART.fullmatch(p.name).group(1)) for p in _parts(self.directory)]  # type: ignore[union-attr]
        name = f"part-{max(existing, default=-1) + 1:05d}.parquet"
        table = pa.Table.from_pylist(self._batch, schema=_arrow_schema(self._kinds))
        partial = parts_dir / f".{name}.partial"
        pq.write_table(table, partial)
        with partial.open("rb") as handle:
            os.fsync(handle.fileno())
        partial.replace(parts_dir / name)
        for flight in self._batch_flights:
            _write_line(self._flights, flight)
        self._batch.clear()
        self._batch_flights.clear()

    def close(self) -> None:
        """Write what is pending and release the directory."""
        with contextlib.suppress(ValueError):  # already closed
            self.end_batch()
            for handle in (self._rows, self._flights):
                if handle is not None:
                    handle.close()
        self._lock.close()


def _cut_partial_line(path: Path) -> None:
    """Cut a file of ours after its last whole line (a line cut by a kill is not a row)."""
    if not path.is_file():
        return
    data, cut = _whole_lines(path)
    if cut:
        with path.open("r+b") as handle:
            handle.truncate(len(data))


def _appender(path: Path, kinds: dict[str, type]) -> IO[str]:
    """``path`` open for appending lines, its header written first when it is new."""
    new = not path.is_file() or path.stat().st_size == 0
    handle = path.open("a", newline="")
    if new:
        _write_line(handle, list(kinds))
    return handle


def _write_line(handle: IO[str], cells: Iterable[str]) -> None:
    """One CSV line, in one write, flushed (a text cell holds no line break)."""
    buffer = io.StringIO()
    csv.writer(buffer, lineterminator="\n").writerow(
        [" ".join(c.split()) if "\n" in c or "\r" in c else c for c in cells])
    handle.write(buffer.getvalue())
    handle.flush()
