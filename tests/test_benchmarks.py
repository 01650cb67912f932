"""The benchmarks still run (their figures are checked by the benchmarks, not here)."""

from __future__ import annotations

import math
import os
from pathlib import Path

from sil.bench import bench_controller, bench_fmu, bench_run


def test_fmu_benchmark_measures_ticks() -> None:
    rows = bench_fmu.run((1, 2), ticks=200)
    assert [row["n_uavs"] for row in rows] == [1, 2]
    assert all(0.0 < row["median_us"] <= row["p99_us"] for row in rows)


def test_controller_benchmark_replays_a_real_flight() -> None:
    rows = bench_controller.run(
        tunings=("default",), kinds=("impc",), solvers=("active-set", "osqp"), repeats=1
    )
    assert [row["solver"] for row in rows] == ["active-set", "osqp"]
    for row in rows:
        assert row["ts_total"] > 0 and row["rs_total"] > 0
        assert row["ts_median_us"] > 0.0 and row["rs_median_us"] > 0.0
        assert 0.0 < row["ts_qp_fraction"] < 1.0
    assert [row["gated"] for row in rows] == [True, False]  # the default solver is the gated one


def test_run_benchmark_times_a_short_distributed_flight(tmp_path: Path) -> None:
    row = bench_run.distributed(3, 1, 10.0, tmp_path)
    assert row["ticks"] >= 2 and row["flight_s"] > 0.0
    assert math.isfinite(row["realtime_factor"]) and row["realtime_factor"] > 0.0
    assert row["controller_rss_mib"] > 0.0
    cpu = row["cpu_ms_per_tick"]
    assert set(cpu) == {"world", "record", "controller"}
    assert cpu["world"] > 0.0 and cpu["controller"] > 0.0  # 3 controllers, found and measured


def test_run_benchmark_splits_the_compute_of_a_tick() -> None:
    row = bench_run.compute_per_tick(2, 1, 2.0)
    assert row["world_step_ms"] > 0.0 and row["controller_ms"] > 0.0


def test_run_benchmark_times_the_lockstep_loop_without_a_recorder() -> None:
    row = bench_run.lockstep_floor(1, 1, 5.0)
    assert row["n_uavs"] == 1
    assert row["ticks"] >= 90  # 100 ticks of 50 ms; the watcher may miss the first few
    assert row["tick_ms"] > 0.0 and math.isfinite(row["realtime_factor"])


def test_transport_floor_times_real_round_trips_on_any_core_and_on_one() -> None:
    from sil.bench import transport_floor

    before = os.sched_getaffinity(0)
    for one_core in (False, True):
        row = transport_floor.round_trip(count=200, one_core=one_core)
        assert row["count"] == 200 and 0.0 < row["round_trip_us"] < 1e6 and row["cpu_us"] > 0.0
    assert os.sched_getaffinity(0) == before  # the pin is undone


def test_authentication_cost_times_the_round_trip_before_and_with_tags() -> None:
    """Both variants really cross a process boundary (the far side checks the tags and would
    exit on a bad one, so the authenticated variant cannot silently skip them)."""
    from sil.bench import transport_floor

    figures = transport_floor.authentication_cost(count=200, blocks=2)
    assert figures["count"] == 200
    assert 0.0 < figures["plain_us"] < 1e6 and 0.0 < figures["authenticated_us"] < 1e6
    assert figures["added_us"] == figures["authenticated_us"] - figures["plain_us"]
    assert 0.0 < figures["check_us"] < 1e3
    share = transport_floor.tick_cost_us(figures, 3)
    assert share >= 2 * figures["check_us"]
    line = transport_floor.describe_authentication(figures, 2000.0, 3)
    assert "with tags" in line and "% of a 3-UAV tick of 2000 µs" in line
