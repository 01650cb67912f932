"""The study on real Dask processes: a ``dask scheduler`` and two ``dask worker`` processes on
localhost, a local cluster, one worker; a worker killed mid-study; a study stopped (Ctrl-C,
then killed) and resumed."""

from __future__ import annotations

import contextlib
import json
import os
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from sil.study.store import read_flights, read_rows

SIL = [sys.executable, "-m", "sil.cli"]
DASK = Path(sys.executable).parent / "dask"
#: A small study with every kind of uncertainty, 1 UAV, flights of 2 s.
STUDY = ["--case", "2", "--controllers", "impc,rmpc", "--samples", "6", "--seed", "3",
         "--uavs", "1", "--duration", "2", "--mismatch", "0.1",
         "--noise", "position_std_m=0.01", "--wind", "altitude_m=2", "--link-delay", "1",
         "--vary", "wind.w20_m_s=0:3", "--vary", "link.loss_probability=0:0.3"]
FLIGHTS = 12
#: How docs/robustness.md starts a remote worker: Dask's statistical profiler off.
PROFILER_OFF = {"DASK_DISTRIBUTED__WORKER__PROFILE__ENABLED": "False"}


def _free_port() -> int:
    with socket.socket() as probe:
        probe.bind(("127.0.0.1", 0))
        return probe.getsockname()[1]


class Started:
    """Processes started by these tests, each in its own session (killed as a group)."""

    def __init__(self, directory: Path) -> None:
        self.directory = directory
        self.processes: list[subprocess.Popen[bytes]] = []

    def start(self, name: str, command: list[str],
              env: dict[str, str] | None = None) -> subprocess.Popen[bytes]:
        out = (self.directory / f"{name}.out").open("wb")
        err = (self.directory / f"{name}.err").open("wb")
        process = subprocess.Popen(command, stdout=out, stderr=err, cwd=self.directory,
                                   start_new_session=True,
                                   env=None if env is None else {**os.environ, **env})
        out.close()
        err.close()
        self.processes.append(process)
        return process

    def stderr(self, name: str) -> str:
        return (self.directory / f"{name}.err").read_text(errors="replace")

    @staticmethod
    def kill(process: subprocess.Popen[bytes]) -> None:
        """SIGKILL the process and whatever it started (its session's group)."""
        with contextlib.suppress(ProcessLookupError):
            os.killpg(process.pid, signal.SIGKILL)
        process.wait(30)

    def stop_all(self) -> None:
        for process in self.processes:
            self.kill(process)


class Cluster:
    """A ``dask scheduler`` and ``dask worker`` processes on localhost."""

    def __init__(self, started: Started) -> None:
        self.started = started
        port = _free_port()
        self.address = f"tcp://127.0.0.1:{port}"
        self.scheduler = started.start("scheduler", [
            str(DASK), "scheduler", "--host", "127.0.0.1", "--port", str(port),
            "--no-dashboard"])
        self.workers: list[subprocess.Popen[bytes]] = []

    def add_worker(self) -> subprocess.Popen[bytes]:
        worker = self.started.start(f"worker{len(self.workers)}", [
            str(DASK), "worker", self.address, "--nworkers", "1", "--nthreads", "1",
            "--no-dashboard", "--name", f"w{len(self.workers)}"], PROFILER_OFF)
        self.workers.append(worker)
        return worker

    def wait_for_workers(self, count: int) -> None:
        from distributed import Client

        with Client(self.address, timeout=60) as client:
            client.wait_for_workers(count, timeout=60)


@pytest.fixture(scope="module")
def started(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Started]:
    processes = Started(tmp_path_factory.mktemp("study-processes"))
    try:
        yield processes
    finally:
        processes.stop_all()


@pytest.fixture(scope="module")
def cluster(started: Started) -> Cluster:
    dask = Cluster(started)
    for _ in range(2):
        dask.add_worker()
    dask.wait_for_workers(2)
    return dask


def study_command(*options: str) -> list[str]:
    return [*SIL, "study", "robustness", *STUDY, *options]


def fly(started: Started, name: str, *options: str, timeout_s: float = 120.0) -> int:
    begun = time.monotonic()
    process = started.start(name, study_command(*options))
    status = process.wait(timeout_s)
    print(f"{name}: {time.monotonic() - begun:.1f} s")
    return status


def table(directory: Path) -> str:
    """The table as text (NaN equal to NaN)."""
    return json.dumps(read_rows(directory))


def same_table(directory: Path, reference: Path) -> bool:
    """Whether the two tables are the same; if not, says where they first differ."""
    if table(directory) == table(reference):
        return True
    ours, theirs = read_rows(directory), read_rows(reference)
    keys = [(r["sample"], r["controller"]) for r in ours]
    assert keys == [(r["sample"], r["controller"]) for r in theirs], f"rows {keys}"
    for row, other in zip(ours, theirs, strict=True):
        differ = [k for k in row if json.dumps(row[k]) != json.dumps(other[k])]
        assert not differ, (f"sample {row['sample']} {row['controller']}: "
                            + ", ".join(f"{k} {row[k]!r} != {other[k]!r}" for k in differ))
    return False


def rows_stored(directory: Path) -> int:
    path = directory / "rows.csv"
    return max(0, path.read_bytes().count(b"\n") - 1) if path.is_file() else 0


def wait_rows(directory: Path, count: int, process: subprocess.Popen[bytes],
              timeout_s: float = 90.0) -> int:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline and process.poll() is None:
        if (stored := rows_stored(directory)) >= count:
            return stored
        time.sleep(0.01)
    raise AssertionError(f"{directory}: {rows_stored(directory)} rows, waited for {count}")


@pytest.fixture(scope="module")
def tables(cluster: Cluster, started: Started,
           tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    """The same study on the two dask workers, on a local cluster, on one local worker."""
    base = tmp_path_factory.mktemp("studies")
    out = {"cluster": base / "on-cluster", "local": base / "local", "one": base / "one-worker"}
    assert fly(started, "on-cluster", "--scheduler", cluster.address,
               "--out", str(out["cluster"])) == 0, started.stderr("on-cluster")
    assert fly(started, "local", "--out", str(out["local"])) == 0, started.stderr("local")
    assert fly(started, "one", "--workers", "1", "--out", str(out["one"])) == 0, \
        started.stderr("one")
    return out


def test_the_table_is_the_same_on_a_cluster_a_local_cluster_and_one_worker(
        tables: dict[str, Path]) -> None:
    assert same_table(tables["cluster"], tables["one"])
    assert same_table(tables["local"], tables["one"])
    rows = read_rows(tables["one"])
    assert len(rows) == FLIGHTS and all(r["completed"] for r in rows)
    assert len({r["seed"] for r in rows}) == 6  # a draw per sample, common to both controllers
    assert len({r["rms_tracking_whole_m"] for r in rows}) == FLIGHTS  # each flight its own
    workers = {f["worker"] for f in read_flights(tables["cluster"])}
    assert len(workers) == 2  # both dask workers flew
    assert len({f["worker"] for f in read_flights(tables["one"])}) == 1


def test_a_worker_killed_mid_study_loses_nothing(cluster: Cluster, started: Started,
                                                 tables: dict[str, Path],
                                                 tmp_path: Path) -> None:
    out = tmp_path / "study"
    study = started.start("killed-worker", study_command("--scheduler", cluster.address,
                                                         "--out", str(out)))
    wait_rows(out, 2, study)
    victim = cluster.workers[0]
    Started.kill(victim)
    assert study.wait(120) == 0, started.stderr("killed-worker")
    assert same_table(out, tables["one"])  # every sample, flown as anywhere else


def test_a_study_stopped_and_killed_resumes_to_the_same_table_no_flight_twice(
        cluster: Cluster, started: Started, tables: dict[str, Path], tmp_path: Path) -> None:
    out = tmp_path / "study"
    options = ("--scheduler", cluster.address, "--out", str(out))
    first = started.start("first", study_command(*options))
    wait_rows(out, 2, first)
    first.send_signal(signal.SIGINT)  # Ctrl-C
    assert first.wait(60) == 130
    said = started.stderr("first").strip().splitlines()[-1]
    assert "interrupted" in said and "the same command resumes it" in said
    kept = rows_stored(out)
    assert 2 <= kept < FLIGHTS
    second = started.start("second", study_command(*options))
    wait_rows(out, kept + 2, second)
    Started.kill(second)  # no clean stop this time
    assert rows_stored(out) < FLIGHTS
    assert fly(started, "third", *options) == 0, started.stderr("third")
    assert same_table(out, tables["one"])
    flights = [(f["sample"], f["controller"]) for f in read_flights(out)]
    assert len(flights) == FLIGHTS and len(set(flights)) == FLIGHTS  # none flown twice


def test_no_worker_runs_the_statistical_profiler(cluster: Cluster) -> None:
    """It kept a call tree of every stack it sampled: a worker grew 14 MiB per 100 flights."""
    from distributed import Client

    def _profiling(dask_worker: object) -> tuple[bool, bool]:  # nested: pickled by value
        import dask

        return (bool(dask.config.get("distributed.worker.profile.enabled")),
                "profile" in dask_worker.periodic_callbacks)  # type: ignore[attr-defined]

    from sil.study.engine import _close, _start_client

    client, local = _start_client(None, 1)
    try:
        assert list(client.run(_profiling).values()) == [(False, False)]
    finally:
        _close(client, local)
    with Client(cluster.address, timeout=60) as remote:  # the workers an earlier test left
        remote_workers = list(remote.run(_profiling).values())
    assert remote_workers and all(w == (False, False) for w in remote_workers), remote_workers
