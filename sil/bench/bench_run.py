"""Benchmark of the main job: ``sil run`` distributed and in one process, and its scaling.

Measured in one run, on this machine:

- wall time of ``sil run --uavs 3 --case 2`` (lockstep, 60 s of flight), split into start-up
  (launch until the world's first tick) and flight (first to last tick), seen by a Zenoh
  subscriber of the run's clock;
- the same flight in one process (``fly_in_process``) logged as ``sil run --inprocess`` logs
  it (by a writer process of its own, :mod:`sil.logs.log_process`), and bare (no log): what
  the log costs the flight;
- the real-time factor (simulated / wall flight time), and the distributed/in-process ratio;
- what a lockstep tick waits for, in one process without logging: the world's step and one
  controller's tick (medians);
- the CPU each process of the distributed run spends per tick (from ``/proc``): what the two
  cores have to fit into one tick;
- a scaling table for N = 3, 6, 12, 24 UAVs: time per tick and resident memory per controller
  process;
- what bounds a tick on this machine: a bare Zenoh round trip between two processes (on any
  core, and both on one core: :mod:`sil.bench.transport_floor`), and the lockstep loop alone
  (world and 1 or 3 controllers, no recorder, no supervisor);
- what authentication costs (:func:`sil.bench.transport_floor.authentication_cost`): the round
  trip before it (the claim in clear) and with the tags, alternating, and the world's checks of
  the further controllers, as a share of the distributed run's tick.

Targets (2-core machine): Case 2 with 3 UAVs at >= 50x real time excluding start-up, distributed
within 3x of in-process, start-up <= 3 s, 24 UAVs at >= 5x real time, authentication <= 5 % of
a 3-UAV tick, the logged in-process flight within 1.5x of the bare one.
"""

from __future__ import annotations

import argparse
import os
import socket
import subprocess
import tempfile
import threading
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from sil.bench import transport_floor
from sil.processes.launcher import python_module

TARGET_REALTIME_FACTOR = 50.0
TARGET_DISTRIBUTED_RATIO = 3.0
TARGET_STARTUP_S = 3.0
TARGET_REALTIME_FACTOR_24 = 5.0
#: Authenticating commands and states (issue 15) may cost this share of a 3-UAV tick.
TARGET_AUTHENTICATION_SHARE = 0.05
#: The in-process flight fully logged may take this many times the bare flight (issue 25).
TARGET_LOG_RATIO = 1.5


def _rss_kib(pid: int) -> int:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    except OSError:
        pass
    return 0


def _run_pids(run_id: str) -> dict[str, list[int]]:
    """The processes of run ``run_id`` by role (``world``, ``record``, ``controller``)."""
    roles: dict[str, list[int]] = {"world": [], "record": [], "controller": []}
    for entry in Path("/proc").iterdir():
        if not entry.name.isdigit():
            continue
        try:
            cmdline = (entry / "cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        if run_id.encode() not in cmdline or b"sil.cli" not in cmdline:
            continue
        for role, pids in roles.items():
            if role.encode() in cmdline:
                pids.append(int(entry.name))
    return roles


def _controller_pids(run_id: str) -> list[int]:
    return _run_pids(run_id)["controller"]


def _cpu_s(pid: int) -> float:
    """User + system CPU seconds of process ``pid`` so far (0 when it is gone)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return 0.0
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _cpu_by_role(pids: dict[str, list[int]]) -> dict[str, float]:
    return {role: sum(_cpu_s(pid) for pid in group) for role, group in pids.items()}


def _clock_watch(
    port: int, run_id: str, running: Callable[[], bool], clock_times: list[tuple[float, float]]
) -> tuple[Any, Any] | None:
    """Once the world listens on ``port``: a session appending (arrival, simulated time) of each
    of run ``run_id``'s ticks to ``clock_times``; ``(session, subscriber)``, or None if
    ``running()`` turned false first."""
    from sil.wire.messages import Clock
    from sil.wire.protocol import split_bundle
    from sil.wire.transport import Keys, open_session

    session = None
    while running() and session is None:
        try:  # wait until the world listens, then connect (a Zenoh connect would block)
            socket.create_connection(("127.0.0.1", port), timeout=0.2).close()
            session = open_session("client", connect=[f"tcp/127.0.0.1:{port}"])
        except Exception:
            time.sleep(0.01)
    if session is None:
        return None

    def on_world(sample: Any) -> None:
        arrived = time.perf_counter()
        for topic, _, payload in split_bundle(bytes(sample.payload), nested=False):
            if topic == "clock":
                clock_times.append((arrived, Clock.FromString(payload).time_s))

    return session, session.declare_subscriber(Keys(run_id).world, on_world)


def _flight(clock_times: list[tuple[float, float]]) -> dict[str, float]:
    """Flight time, ticks, time per tick and real-time factor from the ticks' arrival times."""
    (first_wall, first_sim), (last_wall, last_sim) = clock_times[0], clock_times[-1]
    flight, ticks = last_wall - first_wall, len(clock_times)
    return {
        "flight_s": flight,
        "simulated_s": last_sim - first_sim,
        "ticks": ticks,
        "tick_ms": 1e3 * flight / max(ticks - 1, 1),
        "realtime_factor": (last_sim - first_sim) / flight if flight > 0 else float("inf"),
    }


def distributed(n_uavs: int, case: int, duration_s: float | None, log_dir: Path) -> dict[str, Any]:
    """Time one ``sil run`` through its clock channel."""
    from sil.wire.transport import free_loopback_port

    port = free_loopback_port()
    run_id = f"bench-{n_uavs}-{os.getpid()}-{port}"
    command = python_module(
        "sil.cli", "run", "--uavs", str(n_uavs), "--case", str(case),
        "--listen", f"tcp/127.0.0.1:{port}", "--run-id", run_id,
        "--log", str(log_dir / f"{run_id}.mcap"), "--json",
    )
    if duration_s is not None:
        command += ["--duration", repr(duration_s)]
    clock_times: list[tuple[float, float]] = []
    memory: list[int] = []
    # (ticks seen, CPU seconds by role) when the processes were found and at the newest tick
    cpu: dict[str, tuple[int, dict[str, float]]] = {}
    started = time.perf_counter()
    process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)

    def watch() -> None:
        watching = _clock_watch(port, run_id, lambda: process.poll() is None, clock_times)
        if watching is None:
            return
        session, subscriber = watching
        pids: dict[str, list[int]] = {}
        while process.poll() is None:
            if clock_times and not memory:
                found = _run_pids(run_id)
                if len(found["controller"]) >= n_uavs:
                    pids = found
                    cpu["first"] = (len(clock_times), _cpu_by_role(pids))
                    time.sleep(0.3)
                    memory.extend(_rss_kib(pid) for pid in pids["controller"])
            elif pids and len(clock_times) > cpu.get("last", cpu["first"])[0]:
                cpu["last"] = (len(clock_times), _cpu_by_role(pids))
            time.sleep(0.02)
        subscriber.undeclare()
        session.close()

    watcher = threading.Thread(target=watch, daemon=True)
    watcher.start()
    _, err = process.communicate(timeout=1800)
    total = time.perf_counter() - started
    watcher.join(5)
    if process.returncode != 0 or len(clock_times) < 2:
        raise RuntimeError(f"sil run failed ({process.returncode}): {err.strip()[-300:]}")
    flight = _flight(clock_times)
    first_wall, first_sim = clock_times[0]
    # The watcher may connect after the first ticks: extrapolate back to tick 0 at the
    # measured rate, so that start-up is not overstated by the ticks it missed.
    seconds_per_sim_second = (
        flight["flight_s"] / flight["simulated_s"] if flight["simulated_s"] > 0 else 0.0
    )
    return {
        "n_uavs": n_uavs,
        "total_s": total,
        "startup_s": first_wall - started - first_sim * seconds_per_sim_second,
        **flight,
        "controller_rss_mib": (sum(memory) / len(memory) / 1024.0) if memory else float("nan"),
        "cpu_ms_per_tick": _cpu_per_tick(cpu),
    }


def lockstep_floor(n_uavs: int, case: int, duration_s: float | None) -> dict[str, Any]:
    """The lockstep loop alone: ``sil world --no-recorder`` and ``n_uavs`` ``sil controller``,
    no log, no supervisor; timed through the clock channel as :func:`distributed`."""
    from sil.wire.transport import free_loopback_port

    port = free_loopback_port()
    run_id = f"bench-floor-{n_uavs}-{os.getpid()}-{port}"
    endpoint = f"tcp/127.0.0.1:{port}"
    cli = python_module("sil.cli")
    world_args = ["world", "--listen", endpoint, "--run-id", run_id, "--uavs", str(n_uavs),
                  "--case", str(case), "--no-recorder"]
    if duration_s is not None:
        world_args += ["--duration", repr(duration_s)]
    quiet = {"stdout": subprocess.DEVNULL, "stderr": subprocess.DEVNULL}
    world = subprocess.Popen([*cli, *world_args], **quiet)  # type: ignore[call-overload]
    controllers: list[subprocess.Popen] = []
    clock_times: list[tuple[float, float]] = []
    try:
        watching = _clock_watch(port, run_id, lambda: world.poll() is None, clock_times)
        controllers = [
            subprocess.Popen(  # type: ignore[call-overload]
                [*cli, "controller", "--uav", str(i), "--connect", endpoint, "--run", run_id],
                **quiet,
            )
            for i in range(1, n_uavs + 1)
        ]
        world.wait(timeout=1800)
        if watching is not None:
            watching[1].undeclare()
            watching[0].close()
    finally:
        for process in (world, *controllers):
            if process.poll() is None:
                process.kill()
            process.wait()
    if world.returncode != 0 or len(clock_times) < 2:
        raise RuntimeError(f"sil world failed ({world.returncode})")
    return {"n_uavs": n_uavs, **_flight(clock_times)}


def _cpu_per_tick(cpu: dict[str, tuple[int, dict[str, float]]]) -> dict[str, float]:
    """CPU milliseconds per tick of each role (all its processes) between two samples."""
    if "first" not in cpu or "last" not in cpu:
        return {}
    (n0, first), (n1, last) = cpu["first"], cpu["last"]
    return {role: 1e3 * (last[role] - first[role]) / (n1 - n0) for role in first}


def in_process(n_uavs: int, case: int, duration_s: float | None, log_dir: Path | None,
               name: str = "inprocess") -> dict[str, Any]:
    """Time the same flight in this process: logged to ``log_dir`` as ``sil run --inprocess``
    logs it (the run's log written by a process of its own, :class:`sil.logs.log_process.
    LogProcess`), or bare (``log_dir`` None: no sink at all).  The time runs from opening the
    log to its end on disk."""
    from sil.logs.log_process import LogProcess
    from sil.processes.recorder_node import open_run_log
    from sil.simulation.closed_loop import fly_in_process
    from sil.wire.runspec import RunSpec

    spec = RunSpec.create(case=case, n_uavs=n_uavs, controller="impc", tuning="default",
                          solver="active-set", run_id=f"bench-inprocess-{n_uavs}",
                          duration_s=duration_s)
    scenario, tuning = spec.scenario(), spec.tuning_object()
    started = time.perf_counter()
    log = None
    if log_dir is not None:
        log = LogProcess(open_run_log(log_dir / f"{name}-{n_uavs}.mcap", spec, {}))

    def sink(tick: int, publications: list) -> None:
        assert log is not None
        for pub in publications:
            log.add(tick, pub.topic, pub.payload)
        log.flush_before(tick + 1)

    result = fly_in_process(scenario, tuning, n_uavs, "impc", duration_s=duration_s,
                            sink=None if log is None else sink)
    if log is not None:
        log.close()
    flight = time.perf_counter() - started
    ticks = len(result.time_s)
    return {
        "n_uavs": n_uavs,
        "flight_s": flight,
        "ticks": ticks,
        "tick_ms": 1e3 * flight / ticks,
        "realtime_factor": ticks * tuning.translational_period_s / flight,
        "writer_cpu_ms_per_tick": 0.0 if log is None else 1e3 * log.writer_cpu_s / ticks,
    }


def logged_and_bare(n_uavs: int, case: int, duration_s: float | None, log_dir: Path,
                    repeats: int = 3) -> tuple[dict[str, Any], dict[str, Any]]:
    """The logged in-process flight and the bare one, flown alternately ``repeats`` times each
    (the machine's load drifts); the flight of median time of each."""
    logged, bare = [], []
    for repeat in range(repeats):
        bare.append(in_process(n_uavs, case, duration_s, None))
        logged.append(in_process(n_uavs, case, duration_s, log_dir, f"inprocess{repeat}"))

    def median(rows: list[dict[str, Any]]) -> dict[str, Any]:
        return sorted(rows, key=lambda row: row["flight_s"])[len(rows) // 2]

    return median(logged), median(bare)


def compute_per_tick(n_uavs: int, case: int, duration_s: float | None) -> dict[str, float]:
    """Medians [ms] of the two computations a lockstep tick waits for, in one process and
    without logging: the world's step (attitude loops and FMUs) and one controller's tick."""
    import numpy as np

    from controller.tunings import get_tuning
    from sil.experiment.scenario_files import load_case
    from sil.simulation.controller_core import ControllerCore
    from sil.simulation.world_core import WorldCore
    from sil.wire.protocol import decode_state_batch

    scenario, tuning = load_case(case), get_tuning("default")
    world = WorldCore(scenario, tuning, n_uavs, "impc", "active-set", None, 3.0, duration_s)
    try:
        cores = [ControllerCore(i + 1, n_uavs, scenario, tuning, "impc") for i in range(n_uavs)]
        step_s: list[float] = []
        controller_s: list[float] = []
        while not world.finished:
            k = world.tick
            _, _, states, _, _ = decode_state_batch(world.state_batch())
            commands = {}
            for core in cores:
                started = time.perf_counter()
                out = core.on_state_batch(k, states)
                controller_s.append(time.perf_counter() - started)
                commands[core.uav] = out[-1].payload
            started = time.perf_counter()
            world.step(commands)
            step_s.append(time.perf_counter() - started)
    finally:
        world.close()
    return {"world_step_ms": 1e3 * float(np.median(step_s)),
            "controller_ms": 1e3 * float(np.median(controller_s))}


def run(scaling: Sequence[int] = (3, 6, 12, 24), scaling_duration_s: float = 20.0,
        duration_s: float | None = None) -> dict:
    """Measure everything; returns the figures and the target checks.

    ``duration_s`` shortens the main flight (Case 2's 60 s by default); ``scaling_duration_s``
    is the flight of the scaling runs."""
    from fmu.build import ensure_fmu

    ensure_fmu()
    with tempfile.TemporaryDirectory() as tmp:
        log_dir = Path(tmp)
        main = distributed(3, 2, duration_s, log_dir)
        reference, bare = logged_and_bare(3, 2, duration_s, log_dir)
        compute = compute_per_tick(3, 2, duration_s)
        floor = {
            "transport": [transport_floor.round_trip(one_core=one) for one in (False, True)],
            "lockstep": [lockstep_floor(n, 2, duration_s) for n in (1, 3)],
            "authentication": transport_floor.authentication_cost(),
        }
        table = [main] + [distributed(n, 2, scaling_duration_s, log_dir) for n in scaling if n != 3]
    ratio = main["flight_s"] / reference["flight_s"]
    log_ratio = reference["flight_s"] / bare["flight_s"]
    largest = max(table, key=lambda row: row["n_uavs"])
    authentication = transport_floor.tick_cost_us(floor["authentication"], 3) / (
        1e3 * main["tick_ms"])
    checks = {
        f"3 UAVs >= {TARGET_REALTIME_FACTOR:g}x real time": main["realtime_factor"]
        >= TARGET_REALTIME_FACTOR,
        f"distributed <= {TARGET_DISTRIBUTED_RATIO:g}x in-process": ratio
        <= TARGET_DISTRIBUTED_RATIO,
        f"start-up <= {TARGET_STARTUP_S:g} s": main["startup_s"] <= TARGET_STARTUP_S,
        f"{largest['n_uavs']} UAVs >= {TARGET_REALTIME_FACTOR_24:g}x real time": largest[
            "realtime_factor"
        ] >= TARGET_REALTIME_FACTOR_24,
        f"authentication <= {100 * TARGET_AUTHENTICATION_SHARE:g} % of a 3-UAV tick":
        authentication <= TARGET_AUTHENTICATION_SHARE,
        f"logged in-process flight <= {TARGET_LOG_RATIO:g}x the bare one": log_ratio
        <= TARGET_LOG_RATIO,
    }
    return {"main": main, "in_process": reference, "bare": bare, "log_ratio": log_ratio,
            "compute": compute, "floor": floor, "ratio": ratio, "table": table,
            "checks": checks}


def main(argv: Sequence[str] | None = None) -> int:
    """Print the figures; 0 when every target is met, 1 otherwise."""
    parser = argparse.ArgumentParser(prog="sil bench run", description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=None, metavar="S",
                        help="simulated seconds of the main flight (default: Case 2's 60)")
    parser.add_argument("--scaling", type=int, nargs="*", default=[3, 6, 12, 24], metavar="N",
                        help="formation sizes of the scaling table (default: 3 6 12 24)")
    parser.add_argument("--scaling-duration", type=float, default=None, metavar="S",
                        help="simulated seconds of the scaling runs (default: 20, or --duration "
                             "when it is shorter)")
    args = parser.parse_args(argv)
    if args.scaling_duration is None:
        args.scaling_duration = min(20.0, args.duration) if args.duration else 20.0
    figures = run(args.scaling, args.scaling_duration, args.duration)
    m, r = figures["main"], figures["in_process"]
    flown = args.duration if args.duration is not None else 60.0
    print(f"sil run --uavs 3 --case 2 (lockstep, {flown:g} s of flight)")
    print(f"  distributed: total {m['total_s']:.2f} s = start-up {m['startup_s']:.2f} s "
          f"+ flight {m['flight_s']:.2f} s + shutdown/summary; "
          f"{m['realtime_factor']:.1f}x real time, {m['tick_ms']:.3f} ms per tick")
    b = figures["bare"]
    print(f"  in-process:  flight {r['flight_s']:.2f} s, {r['realtime_factor']:.1f}x real time, "
          f"{r['tick_ms']:.3f} ms per tick, logged (its writer process: "
          f"{r['writer_cpu_ms_per_tick']:.3f} ms of CPU per tick)")
    print(f"  in-process, bare (no log): flight {b['flight_s']:.2f} s, "
          f"{b['realtime_factor']:.1f}x real time, {b['tick_ms']:.3f} ms per tick")
    print(f"  logged / bare in-process flight time: {figures['log_ratio']:.2f} "
          f"(target <= {TARGET_LOG_RATIO:g}; medians of 3 flights each, alternated)")
    print(f"  distributed / in-process flight time: {figures['ratio']:.2f}")
    c = figures["compute"]
    print(f"  compute per tick (one process, no log, medians): world step "
          f"{c['world_step_ms']:.3f} ms, one controller {c['controller_ms']:.3f} ms")
    if m["cpu_ms_per_tick"]:
        roles = m["cpu_ms_per_tick"]
        print(f"  CPU per tick of the distributed run (2 cores): world {roles['world']:.2f} ms, "
              f"recorder {roles['record']:.2f} ms, controllers {roles['controller']:.2f} ms "
              f"({roles['controller'] / m['n_uavs']:.2f} each)")
    print("  what bounds a tick here:")
    for one_core, row in zip((False, True), figures["floor"]["transport"], strict=True):
        print(f"    {transport_floor.describe(row, one_core)}")
    for row in figures["floor"]["lockstep"]:
        print(f"    world + {row['n_uavs']} controller(s), no recorder: {row['tick_ms']:.3f} ms "
              f"per tick, {row['realtime_factor']:.1f}x real time")
    print("    " + transport_floor.describe_authentication(figures["floor"]["authentication"],
                                                         1e3 * m["tick_ms"], m["n_uavs"]))
    print()
    print(f" UAVs  ticks  ms/tick  x real time  controller RSS MiB  "
          f"CPU ms/tick: world  recorder  per controller   (flight {args.scaling_duration:g} s "
          "for N != 3)")
    for row in figures["table"]:
        cpu = row["cpu_ms_per_tick"]
        each = cpu["controller"] / row["n_uavs"] if cpu else 0.0
        shares = (
            f"{cpu['world']:>18.2f} {cpu['record']:>9.2f} {each:>15.2f}"
            if cpu else f"{'(not sampled)':>18}"
        )
        print(f" {row['n_uavs']:>4} {row['ticks']:>6} {row['tick_ms']:>8.3f} "
              f"{row['realtime_factor']:>12.1f} {row['controller_rss_mib']:>18.1f} {shares}")
    print()
    for name, ok in figures["checks"].items():
        print(f"  {'OK  ' if ok else 'MISS'} {name}")
    return 0 if all(figures["checks"].values()) else 1


if __name__ == "__main__":
    raise SystemExit(main())
