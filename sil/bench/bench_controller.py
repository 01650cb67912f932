"""Per-tick cost of the TS and RS controllers of one UAV on a recorded Case 2 flight.

A Case 2 closed loop (3 UAVs, default solver) is flown once per controller kind and tuning with
:func:`sil.simulation.closed_loop.fly_in_process`; the exact arguments of every
``TranslationalController.step`` (state, reference, consensus force) and
``AttitudeController.step`` (state at the attitude rate, target) call of UAV 1 are recorded.
Fresh controllers (IMPC or RMPC) are then driven along that sequence and each call is timed
with ``time.perf_counter_ns``: the native active-set solver and OSQP over the whole flight,
Hildreth (whose infeasible QPs take up to 5000 sweeps) on a random sample of ticks. Run with
``sil bench controller``; the exit status is 0 when TS + RS median is within the target for the
default tuning with the default (active-set) solver.
"""

from __future__ import annotations

import argparse
import copy
import functools
import gc
import time
import tomllib
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any
from unittest import mock

import numpy as np

import controller.registry
from controller.attitude import AttitudeController, AttitudeControllerBank
from controller.mpc import MpcSolution
from controller.qp_problem import SolverName
from controller.translational import TranslationalController
from controller.tunings import Tuning, get_tuning
from interfaces.types import AttitudeTarget, ReferenceSample
from sil.experiment.scenario import Scenario
from sil.experiment.scenario_files import SCENARIO_DIR
from sil.simulation.closed_loop import fly_in_process
from sil.simulation.companion import translational_limits

TARGET_MEDIAN_US = 50.0
#: Table 1 of the paper: TS and RS periods [ms] of IMPC and RMPC.
PAPER_PERIODS_MS: dict[str, tuple[float, float]] = {"impc": (5.2, 8.6), "rmpc": (10.4, 12.1)}
CASE2_PATH = SCENARIO_DIR / "case2.toml"
_WARMUP_TICKS = 50
_UNCONSTRAINED = "unconstrained"


@dataclass
class Recording:
    """The controller inputs of UAV 1 over one closed-loop flight.

    Attributes
    ----------
    tuning : Tuning
        The tuning flown.
    kind : str
        ``"impc"`` or ``"rmpc"``.
    ts_calls : list of tuple
        ``(state, reference, consensus_force_n, yaw_rad)`` per TS tick.
    rs_calls : list of tuple
        ``(state, target)`` per attitude-loop step.
    completed : bool
        Whether the flight ran to the end.
    """

    tuning: Tuning
    kind: str
    ts_calls: list[tuple[np.ndarray, ReferenceSample, np.ndarray, float]]
    rs_calls: list[tuple[np.ndarray, AttitudeTarget]]
    completed: bool


def load_case2(path: Path = CASE2_PATH) -> Scenario:
    """The Case 2 scenario.

    Parameters
    ----------
    path
        Scenario TOML file.

    Returns
    -------
    Scenario
        The parsed scenario.
    """
    with path.open("rb") as f:
        return Scenario.from_mapping(tomllib.load(f))


def record(scenario: Scenario, tuning: Tuning, kind: str, n_uavs: int = 3) -> Recording:
    """Fly the scenario in process and record the controller calls of UAV 1.

    Parameters
    ----------
    scenario
        The scenario to fly.
    tuning
        The tuning.
    kind
        ``"impc"`` or ``"rmpc"``.
    n_uavs
        Formation size.

    Returns
    -------
    Recording
        Inputs of the first TS and the first RS controller created (those of UAV 1).
    """
    ts_logs: list[list[tuple[np.ndarray, ReferenceSample, np.ndarray, float]]] = []
    rs_logs: list[list[tuple[np.ndarray, AttitudeTarget]]] = []

    class RecordingTranslational(TranslationalController):
        def __init__(self, *args: Any, **kwargs: Any) -> None:
            super().__init__(*args, **kwargs)
            self._log: list[tuple[np.ndarray, ReferenceSample, np.ndarray, float]] = []
            ts_logs.append(self._log)

        def step(
            self,
            state: np.ndarray,
            reference: ReferenceSample,
            consensus_force_n: np.ndarray,
            yaw_rad: float = 0.0,
        ) -> tuple[AttitudeTarget, MpcSolution]:
            u_c = np.array(consensus_force_n, dtype=float)
            self._log.append((np.array(state, dtype=float), reference, u_c, yaw_rad))
            return super().step(state, reference, consensus_force_n, yaw_rad)

    class RecordingAttitudeBank(AttitudeControllerBank):
        """The world steps all attitude loops together; keep UAV 1's inputs."""

        def __init__(self, *args: Any, **kwargs: Any) -> None:
            super().__init__(*args, **kwargs)
            self._log: list[tuple[np.ndarray, AttitudeTarget]] = []
            rs_logs.append(self._log)

        def step(
            self, states: np.ndarray, targets: list[AttitudeTarget]
        ) -> tuple[np.ndarray, np.ndarray]:
            self._log.append((np.array(states[0], dtype=float), targets[0]))
            return super().step(states, targets)

    with (
        mock.patch.object(controller.registry, "TranslationalController",
                          RecordingTranslational),
        mock.patch.object(controller.registry, "AttitudeControllerBank", RecordingAttitudeBank),
    ):
        flight = fly_in_process(scenario, tuning, n_uavs=n_uavs, controller=kind)  # type: ignore[arg-type]
    return Recording(tuning, kind, ts_logs[0], rs_logs[0], flight.completed)


def _replay(
    make: Callable[[], Any], calls: Sequence[tuple[Any, ...]], repeats: int
) -> tuple[np.ndarray, np.ndarray]:
    """Time ``make().step(*call)`` along the whole of ``calls``, in order.

    Each repeat uses a fresh controller; the per-call minimum over the repeats is kept.

    Returns
    -------
    times_ns : ndarray of int64
        Per-call cost.
    needs_qp : ndarray of bool
        Whether the call's status was not ``"unconstrained"`` (first repeat).
    """
    warm = make()
    for call in calls[:_WARMUP_TICKS]:
        warm.step(*call)
    clock = time.perf_counter_ns
    n_calls = len(calls)
    best = np.full(n_calls, np.iinfo(np.int64).max, dtype=np.int64)
    needs_qp = np.zeros(n_calls, dtype=bool)
    samples = np.empty(n_calls, dtype=np.int64)
    gc.collect()
    gc.disable()
    try:
        for rep in range(max(repeats, 1)):
            step = make().step
            for k in range(n_calls):
                call = calls[k]
                t0 = clock()
                _, solution = step(*call)
                samples[k] = clock() - t0
                if rep == 0:
                    needs_qp[k] = solution.status != _UNCONSTRAINED
            np.minimum(best, samples, out=best)
    finally:
        gc.enable()
    return best, needs_qp


def _snapshot(controller: Any) -> dict[str, Any]:
    """Deep copy of a controller's per-tick memory (every attribute but its ``mpc``)."""
    return copy.deepcopy({k: v for k, v in vars(controller).items() if k != "mpc"})


def _replay_sampled(
    make_carrier: Callable[[], Any],
    make: Callable[[], Any],
    calls: Sequence[tuple[Any, ...]],
    budget_s: float,
    seed: int = 0,
) -> tuple[np.ndarray, np.ndarray]:
    """Time ``make().step`` on a random sample of the ticks of ``calls``.

    For a solver too slow to replay a whole flight within the budget: a carrier controller
    (OSQP) is driven along every call; before each sampled tick, the carrier's memory at that
    tick (previous state, reference, accumulated input, ...) is copied into the measured
    controller, which is then timed on that tick's call. Ticks are drawn in random order until
    ``budget_s`` is spent (the tick that crosses it is kept).

    Returns
    -------
    times_ns, needs_qp : ndarray
        As for :func:`_replay`, for the sampled ticks only.
    """
    carrier = make_carrier()
    snapshots = []
    for call in calls:
        snapshots.append(_snapshot(carrier))
        carrier.step(*call)
    order = np.random.default_rng(seed).permutation(len(calls))
    measured = make()
    clock = time.perf_counter_ns
    times: list[int] = []
    needs_qp: list[bool] = []
    deadline = clock() + int(budget_s * 1e9)
    gc.collect()
    gc.disable()
    try:
        for k in order:
            vars(measured).update(copy.deepcopy(snapshots[k]))
            call = calls[k]
            t0 = clock()
            _, solution = measured.step(*call)
            t1 = clock()
            times.append(t1 - t0)
            needs_qp.append(solution.status != _UNCONSTRAINED)
            if t1 > deadline:
                break
    finally:
        gc.enable()
    return np.array(times, dtype=np.int64), np.array(needs_qp, dtype=bool)


def _stats(times_ns: np.ndarray, needs_qp: np.ndarray) -> dict[str, float]:
    us = times_ns / 1e3
    qp = us[needs_qp]
    return {
        "ticks": int(us.size),
        "median_us": float(np.median(us)),
        "p99_us": float(np.percentile(us, 99)),
        "qp_fraction": float(needs_qp.mean()),
        "qp_median_us": float(np.median(qp)) if qp.size else float("nan"),
        "qp_p99_us": float(np.percentile(qp, 99)) if qp.size else float("nan"),
    }


def run(
    tunings: Sequence[str] = ("default", "paper"),
    kinds: Sequence[str] = ("impc", "rmpc"),
    solvers: Sequence[SolverName] = ("active-set", "osqp", "hildreth"),
    repeats: int = 3,
    budget_s: float = 5.0,
    hildreth_tunings: Sequence[str] = ("default",),
) -> list[dict[str, Any]]:
    """Measure the TS and RS per-tick cost for each tuning, controller kind and QP solver.

    Active-set and OSQP controllers are replayed along the whole recorded flight (``repeats``
    times, per-tick minimum kept). Hildreth controllers are timed on a random sample of ticks,
    with the per-tick memory taken from an OSQP replay (see :func:`_replay_sampled`), within
    ``budget_s`` per subsystem: an infeasible QP costs Hildreth up to 5000 sweeps.

    Parameters
    ----------
    tunings
        Tuning names (``"default"``, ``"paper"``).
    kinds
        Controller kinds (``"impc"``, ``"rmpc"``).
    solvers
        QP backends (``"active-set"``, ``"osqp"``, ``"hildreth"``).
    repeats
        Active-set and OSQP replays per configuration.
    budget_s
        Wall-clock budget of each sampled (Hildreth) measurement, per subsystem.
    hildreth_tunings
        Tunings for which Hildreth is measured (the others get OSQP rows only).

    Returns
    -------
    list of dict
        One row per (tuning, kind, solver) with ``ts_*`` and ``rs_*`` statistics (``ticks``,
        ``median_us``, ``p99_us``, ``qp_fraction``, ``qp_median_us``), ``ts_total``,
        ``rs_total`` (calls recorded), ``sum_median_us`` (TS + RS medians), the paper's
        ``paper_ts_ms`` / ``paper_rs_ms``, ``gated`` (the row counts for the target) and ``ok``.
    """
    scenario = load_case2()
    results: list[dict[str, Any]] = []
    for tuning_name in tunings:
        tuning = get_tuning(tuning_name)
        ts_limits = translational_limits(scenario, tuning)
        rs_limits = scenario.limits.attitude_limits()
        for kind in kinds:
            rec = record(scenario, tuning, kind)
            ts_tuning = tuning.translational(kind)  # type: ignore[arg-type]
            rs_tuning = tuning.rotational(kind)  # type: ignore[arg-type]
            for solver in solvers:
                if solver == "hildreth" and tuning_name not in hildreth_tunings:
                    continue
                make_ts = functools.partial(
                    TranslationalController, scenario.nominal, ts_tuning, ts_limits, solver
                )
                make_rs = functools.partial(
                    AttitudeController, scenario.nominal, rs_tuning, rs_limits, solver
                )
                if solver != "hildreth":
                    ts = _stats(*_replay(make_ts, rec.ts_calls, repeats))
                    rs = _stats(*_replay(make_rs, rec.rs_calls, repeats))
                else:
                    carrier_ts = functools.partial(
                        TranslationalController, scenario.nominal, ts_tuning, ts_limits, "osqp"
                    )
                    carrier_rs = functools.partial(
                        AttitudeController, scenario.nominal, rs_tuning, rs_limits, "osqp"
                    )
                    ts = _stats(*_replay_sampled(carrier_ts, make_ts, rec.ts_calls, budget_s))
                    rs = _stats(*_replay_sampled(carrier_rs, make_rs, rec.rs_calls, budget_s))
                paper_ts, paper_rs = PAPER_PERIODS_MS[kind]
                total = ts["median_us"] + rs["median_us"]
                row: dict[str, Any] = {
                    "tuning": tuning_name,
                    "kind": kind,
                    "solver": solver,
                    "flight_completed": rec.completed,
                    "ts_total": len(rec.ts_calls),
                    "rs_total": len(rec.rs_calls),
                    **{f"ts_{k}": v for k, v in ts.items()},
                    **{f"rs_{k}": v for k, v in rs.items()},
                    "sum_median_us": total,
                    "paper_ts_ms": paper_ts,
                    "paper_rs_ms": paper_rs,
                    "target_median_us": TARGET_MEDIAN_US,
                    "gated": tuning_name == "default" and solver == "active-set",
                    "ok": total <= TARGET_MEDIAN_US,
                }
                results.append(row)
    return results


def _ticks(r: dict[str, Any], part: str) -> str:
    n, total = r[f"{part}_ticks"], r[f"{part}_total"]
    return f"{n}" if n == total else f"{n}/{total}"


def format_table(results: Sequence[dict[str, Any]]) -> str:
    """Render benchmark rows as two plain-text tables (costs; comparison with the paper).

    Parameters
    ----------
    results
        Rows returned by :func:`run`.

    Returns
    -------
    str
        The tables.
    """
    header = (
        f"{'tuning':<8}{'kind':<5}{'solver':<11}{'part':<5}{'ticks':>8}{'med us':>9}"
        f"{'p99 us':>9}{'QP %':>7}{'QP med us':>11}{'QP p99 us':>11}"
    )
    lines = [header, "-" * len(header)]
    for r in results:
        for part in ("ts", "rs"):
            lead = f"{r['tuning']:<8}{r['kind']:<5}{r['solver']:<11}" if part == "ts" else " " * 24
            lines.append(
                f"{lead}{part.upper():<5}{_ticks(r, part):>8}{r[f'{part}_median_us']:>9.1f}"
                f"{r[f'{part}_p99_us']:>9.1f}{100 * r[f'{part}_qp_fraction']:>7.1f}"
                f"{r[f'{part}_qp_median_us']:>11.1f}{r[f'{part}_qp_p99_us']:>11.1f}"
            )
    header2 = (
        f"{'tuning':<8}{'kind':<5}{'solver':<11}{'TS+RS med us':>13}{'paper TS ms':>12}"
        f"{'paper RS ms':>12}{'TS ratio':>10}{'RS ratio':>10}{'target':>8}  result"
    )
    lines += ["", header2, "-" * len(header2)]
    for r in results:
        verdict = ("OK" if r["ok"] else "FAIL") if r["gated"] else "-"
        lines.append(
            f"{r['tuning']:<8}{r['kind']:<5}{r['solver']:<11}{r['sum_median_us']:>13.1f}"
            f"{r['paper_ts_ms']:>12.1f}{r['paper_rs_ms']:>12.1f}"
            f"{1e3 * r['paper_ts_ms'] / r['ts_median_us']:>10.0f}"
            f"{1e3 * r['paper_rs_ms'] / r['rs_median_us']:>10.0f}"
            f"{r['target_median_us']:>8.1f}  {verdict}"
        )
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    """Run the benchmark and print the tables.

    Parameters
    ----------
    argv
        Command-line arguments (``--tunings default paper --solvers active-set osqp hildreth``).

    Returns
    -------
    int
        0 if TS + RS median is within the target for the default tuning with the default
        solver (active-set; every controller kind measured), 1 otherwise.
    """
    parser = argparse.ArgumentParser(prog="sil bench controller",
                                     description=__doc__.splitlines()[0])
    parser.add_argument("--tunings", nargs="+", default=["default", "paper"])
    parser.add_argument("--kinds", nargs="+", default=["impc", "rmpc"])
    parser.add_argument("--solvers", nargs="+", default=["active-set", "osqp", "hildreth"])
    parser.add_argument("--repeats", type=int, default=3, help="active-set and OSQP replays")
    parser.add_argument("--budget", type=float, default=5.0, help="s per Hildreth sample")
    parser.add_argument("--hildreth-tunings", nargs="+", default=["default"])
    args = parser.parse_args(argv)
    t0 = time.perf_counter()
    results = run(
        args.tunings, args.kinds, args.solvers, args.repeats, args.budget, args.hildreth_tunings
    )
    print(
        "TS / RS per-tick cost of UAV 1 along a recorded Case 2 flight. active-set, OSQP: "
        "whole flight, "
        f"per-tick min of {args.repeats} replays;\nHildreth: random ticks (n/N) within "
        f"{args.budget:.0f} s, state from the OSQP replay. QP % = ticks with status != "
        "unconstrained."
    )
    print(format_table(results))
    incomplete = sorted(
        {f"{r['tuning']}/{r['kind']}" for r in results if not r["flight_completed"]}
    )
    if incomplete:
        print(f"flights stopped early: {', '.join(incomplete)}")
    print(
        f"ratio = paper period / our median; target: TS + RS median <= {TARGET_MEDIAN_US:.0f} us "
        f"(default, active-set); {time.perf_counter() - t0:.1f} s"
    )
    gated = [r for r in results if r["gated"]]
    return 0 if gated and all(r["ok"] for r in gated) else 1


if __name__ == "__main__":
    raise SystemExit(main())
