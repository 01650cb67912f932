"""Benchmark of the robustness study's engine (``sil bench study``), beside the study it measures.

Measured in one run, on this machine, with the study of :func:`bench_study` (Case 2, 3 UAVs,
IMPC, every kind of uncertainty):

- one flight of the study in this process, metrics only (no log), after one to warm up: its
  real-time factor (simulated / wall seconds);
- the throughput of the engine on a local cluster of 2 workers against 1 (flights per second
  once the workers have flown their first flight, which imports the flight's modules);
- the engine's overhead per sample on 1 worker: the wall time per flight through Dask (first
  flight excluded) minus the flight's own (timed on the worker, ``flights.csv``), as a share of
  the flight's;
- the resident memory of the worker after each of ``--samples`` flights: first, last, and the
  slope of a least-squares line through them.

Targets: one flight >= 100x real time; 2 workers >= 1.8x the throughput of 1; overhead
<= 2 % of a flight; memory flat, a slope <= 1 MiB per 100 flights (a flight's own arrays
are about 1 MiB: one kept per flight would be 100 MiB per 100).
"""

from __future__ import annotations

import argparse
import io
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

TARGET_REALTIME_FACTOR = 100.0
TARGET_SCALING = 1.8
TARGET_OVERHEAD_SHARE = 0.02
TARGET_RSS_SLOPE_MIB_PER_100 = 1.0
#: The uncertainty of the benchmark's study (a little of every kind).
UNCERTAINTY: dict[str, Any] = {
    "mismatch": {"mass": 0.1, "inertia": 0.1}, "noise": {"position_std_m": 0.01},
    "wind": {"mean_m_s": [1.0, 0.0, 0.0], "w20_m_s": 3.0, "altitude_m": 2.0},
    "link": {"delay_ticks": 1, "loss_probability": 0.1},
}


def bench_study(samples: int, duration_s: float | None,
                uncertainty: dict[str, Any] | None = None) -> Any:
    """The benchmark's study: Case 2, 3 UAVs, IMPC, seed 1, ``uncertainty`` (default:
    :data:`UNCERTAINTY`; ``{}``: none)."""
    from sil.study.robustness_spec import study_from_options

    return study_from_options("2", ("impc",), samples, 1, 3, duration_s, "default",
                              UNCERTAINTY if uncertainty is None else uncertainty, [])


def one_flight(duration_s: float | None,
               uncertainty: dict[str, Any] | None = None) -> dict[str, float]:
    """Sample 1 of the study (of ``uncertainty``, :func:`bench_study`) flown in this process
    (after sample 0, to warm up)."""
    from sil.study.sample_flight import fly_sample

    study = bench_study(2, duration_s, uncertainty)
    fly_sample(study, 0, "impc")
    started = time.perf_counter()
    row = fly_sample(study, 1, "impc")
    wall = time.perf_counter() - started
    if row["stop_reason"].startswith("error:"):
        raise RuntimeError(f"the benchmark's flight failed: {row['stop_reason']}")
    return {"wall_s": wall, "flown_s": row["flown_s"], "realtime_factor": row["flown_s"] / wall}


def engine_run(samples: int, duration_s: float | None, workers: int) -> dict[str, Any]:
    """The study of ``samples`` flights on a local cluster of ``workers``: rates and memory."""
    from sil.study.engine import run_study
    from sil.study.store import read_flights

    with tempfile.TemporaryDirectory(prefix="sil-bench-study-") as tmp:
        run = run_study(bench_study(samples, duration_s), Path(tmp) / "study", workers=workers,
                        out=io.StringIO(), terminal=False)
        flights = read_flights(Path(tmp) / "study")
    if run.flown != samples:
        raise RuntimeError(f"the study flew {run.flown} of {samples} flights")
    steady = max(run.flying_s - run.first_row_s, 1e-9)
    own = [f["wall_s"] for f in flights[1:]] or [f["wall_s"] for f in flights]
    by_worker: dict[str, list[float]] = {}
    for f in flights:
        by_worker.setdefault(f["worker"], []).append(f["rss_mib"])
    return {"workers": workers, "flights": run.flown, "flying_s": run.flying_s,
            "rate": (run.flown - 1) / steady if run.flown > 1 else run.flown / run.flying_s,
            "per_flight_s": steady / max(run.flown - 1, 1), "own_s": float(np.mean(own)),
            "rss": by_worker}


def rss_slope(rss: Sequence[float]) -> float:
    """Least-squares slope of the RSS over the flights [MiB per 100 flights]."""
    if len(rss) < 2:
        return 0.0
    return 100.0 * float(np.polyfit(np.arange(len(rss)), np.asarray(rss), 1)[0])


def run(samples: int = 200, duration_s: float | None = None,
        scaling_samples: int | None = None) -> dict[str, Any]:
    """Measure everything; the figures and the target checks (module docstring)."""
    from fmu.build import ensure_fmu

    ensure_fmu()
    flight = one_flight(duration_s)
    calm = one_flight(duration_s, {})
    one = engine_run(samples, duration_s, 1)
    two = engine_run(scaling_samples or max(4, samples // 5), duration_s, 2)
    scaling = two["rate"] / one["rate"]
    overhead = (one["per_flight_s"] - one["own_s"]) / one["own_s"]
    rss = next(iter(one["rss"].values()))
    slope = rss_slope(rss)
    checks = {
        f"one flight >= {TARGET_REALTIME_FACTOR:g}x real time":
            flight["realtime_factor"] >= TARGET_REALTIME_FACTOR,
        f"2 workers >= {TARGET_SCALING:g}x the throughput of 1": scaling >= TARGET_SCALING,
        f"engine overhead <= {100 * TARGET_OVERHEAD_SHARE:g} % of a flight":
            overhead <= TARGET_OVERHEAD_SHARE,
        f"worker memory flat: slope <= {TARGET_RSS_SLOPE_MIB_PER_100:g} MiB per 100 flights":
            slope <= TARGET_RSS_SLOPE_MIB_PER_100,
    }
    return {"flight": flight, "calm": calm, "one": one, "two": two, "scaling": scaling,
            "overhead": overhead, "rss": rss, "slope": slope, "checks": checks}


def main(argv: Sequence[str] | None = None) -> int:
    """Print the figures beside their targets; 0 when every target is met, 1 otherwise."""
    parser = argparse.ArgumentParser(prog="sil bench study", description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=200, metavar="N",
                        help="flights of the 1-worker run, whose memory is followed "
                             "(default: %(default)s)")
    parser.add_argument("--scaling-samples", type=int, default=None, metavar="N",
                        help="flights of the 2-worker run (default: a fifth of --samples, at "
                             "least 4)")
    parser.add_argument("--duration", type=float, default=None, metavar="S",
                        help="simulated seconds of each flight (default: Case 2's 60)")
    args = parser.parse_args(argv)
    if args.samples < 2 or (args.scaling_samples is not None and args.scaling_samples < 2):
        parser.error("--samples and --scaling-samples need at least 2 flights")
    if args.duration is not None and not 0.0 < args.duration <= 86_400.0:
        parser.error("--duration must be > 0 and <= 86400 s")
    figures = run(args.samples, args.duration, args.scaling_samples)
    flight, one, two = figures["flight"], figures["one"], figures["two"]
    ok = {name: "OK  " if met else "MISS" for name, met in figures["checks"].items()}
    names = list(ok)
    flown = flight["flown_s"]
    print(f"sil bench study (Case 2, 3 UAVs, IMPC, {flown:g} s flights, mismatch + wind + "
          "noise + link delay/loss)")
    print(f"  {ok[names[0]]} one flight, one process, metrics only: {flight['wall_s']:.3f} s "
          f"wall, {flight['realtime_factor']:.1f}x real time (target >= "
          f"{TARGET_REALTIME_FACTOR:g}x)")
    calm = figures["calm"]
    print(f"       the same flight without uncertainty: {calm['wall_s']:.3f} s wall, "
          f"{calm['realtime_factor']:.1f}x real time (for scale: no target)")
    print(f"  {ok[names[1]]} throughput: 1 worker {one['rate']:.2f} flights/s "
          f"({one['flights']} flights), 2 workers {two['rate']:.2f} flights/s "
          f"({two['flights']} flights): {figures['scaling']:.2f}x (target >= "
          f"{TARGET_SCALING:g}x)")
    print(f"  {ok[names[2]]} engine overhead per sample: {1e3 * one['per_flight_s']:.1f} ms "
          f"per flight through Dask, {1e3 * one['own_s']:.1f} ms of flight: "
          f"{100 * figures['overhead']:.2f} % (target <= {100 * TARGET_OVERHEAD_SHARE:g} %)")
    rss = figures["rss"]
    print(f"  {ok[names[3]]} worker RSS over {len(rss)} flights: {rss[0]:.1f} -> {rss[-1]:.1f} "
          f"MiB, slope {figures['slope']:.2f} MiB per 100 flights (target <= "
          f"{TARGET_RSS_SLOPE_MIB_PER_100:g})")
    return 0 if all(figures["checks"].values()) else 1


if __name__ == "__main__":
    raise SystemExit(main())
