"""Per-tick cost of the Quadrotor FMU seen from Python.

One tick per UAV = set 4 inputs through one ``InputPort`` (one ``fmi2SetReal``),
``step(0.01)`` (one ``fmi2DoStep``, 10 internal RK4 steps) and read the 12 outputs (one
``fmi2GetReal``). For a fleet, each tick of all UAVs is timed and divided by the number
of UAVs. Run with ``python -m sil.bench.bench_fmu``.
"""

from __future__ import annotations

import argparse
import math
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from fmu.build import ensure_fmu
from fmu.plant import open_fleet

TARGET_MEDIAN_US = 20.0
DT = 0.01
_INPUTS = ("thrust", "torque_roll", "torque_pitch", "torque_yaw")
_WARMUP_TICKS = 200


def _input_table(ticks: int) -> np.ndarray:
    """Precomputed (ticks, 4) inputs: hover thrust with small sinusoidal excitation."""
    t = np.arange(ticks) * DT
    hover = 0.65 * 9.81
    return np.column_stack(
        [
            hover * (1.0 + 0.02 * np.sin(2 * math.pi * 0.5 * t)),
            1e-3 * np.sin(2 * math.pi * 0.7 * t),
            1e-3 * np.cos(2 * math.pi * 0.3 * t),
            1e-4 * np.sin(t),
        ]
    )


def run(
    n_uavs_list: Sequence[int] = (1, 24), ticks: int = 5000, fmu_path: Path | None = None
) -> list[dict[str, Any]]:
    """Measure the per-UAV per-tick cost for each fleet size.

    Parameters
    ----------
    n_uavs_list
        Fleet sizes to measure.
    ticks
        Number of timed ticks per fleet size (after a short warm-up).
    fmu_path
        FMU to use; None builds or reuses the cached one.

    Returns
    -------
    list of dict
        One row per fleet size with ``n_uavs``, ``ticks``, ``median_us``, ``p99_us``,
        ``mean_us`` (all in microseconds per UAV per tick), ``target_median_us`` and
        ``ok`` (median within target).
    """
    path = ensure_fmu() if fmu_path is None else fmu_path
    table = _input_table(ticks + _WARMUP_TICKS)
    results: list[dict[str, Any]] = []
    for n in n_uavs_list:
        fleet = open_fleet(n, path, parameters={"z0": 10.0})
        try:
            lanes = [(p.bind_inputs(_INPUTS), p, np.empty(12)) for p in fleet]
            for k in range(_WARMUP_TICKS):
                u = table[k]
                for port, plant, out in lanes:
                    port.set(u)
                    plant.step(DT)
                    plant.read_outputs(out)
            samples = np.empty(ticks, dtype=np.int64)
            clock = time.perf_counter_ns
            for k in range(ticks):
                u = table[_WARMUP_TICKS + k]
                t0 = clock()
                for port, plant, out in lanes:
                    port.set(u)
                    plant.step(DT)
                    plant.read_outputs(out)
                samples[k] = clock() - t0
        finally:
            for plant in fleet:
                plant.close()
        per_uav_us = samples / n / 1e3
        median = float(np.median(per_uav_us))
        results.append(
            {
                "n_uavs": n,
                "ticks": ticks,
                "median_us": median,
                "p99_us": float(np.percentile(per_uav_us, 99)),
                "mean_us": float(np.mean(per_uav_us)),
                "target_median_us": TARGET_MEDIAN_US,
                "ok": median <= TARGET_MEDIAN_US,
            }
        )
    return results


def format_table(results: Sequence[dict[str, Any]]) -> str:
    """Render benchmark rows as a plain-text table.

    Parameters
    ----------
    results
        Rows returned by :func:`run`.

    Returns
    -------
    str
        The table.
    """
    header = (
        f"{'UAVs':>5} {'ticks':>7} {'median us':>10} {'p99 us':>8} {'mean us':>8} "
        f"{'target':>7}  result"
    )
    lines = [header, "-" * len(header)]
    for r in results:
        lines.append(
            f"{r['n_uavs']:>5} {r['ticks']:>7} {r['median_us']:>10.2f} {r['p99_us']:>8.2f} "
            f"{r['mean_us']:>8.2f} {r['target_median_us']:>7.1f}  {'OK' if r['ok'] else 'FAIL'}"
        )
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the benchmark and print a table.

    Parameters
    ----------
    argv
        Command-line arguments (``--uavs 1 24 --ticks 5000``).

    Returns
    -------
    int
        0 if every median is within the target, 1 otherwise.
    """
    parser = argparse.ArgumentParser(prog="sil bench fmu", description=__doc__.splitlines()[0])
    parser.add_argument("--uavs", type=int, nargs="+", default=[1, 24])
    parser.add_argument("--ticks", type=int, default=5000)
    args = parser.parse_args(argv)
    results = run(tuple(args.uavs), args.ticks)
    print("Quadrotor FMU per-tick cost (set 4 inputs, step 10 ms, read 12 outputs), per UAV")
    print(format_table(results))
    return 0 if all(r["ok"] for r in results) else 1


if __name__ == "__main__":
    raise SystemExit(main())
