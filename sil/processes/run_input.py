"""The one error a run's composition raises for what it was given (an endpoint that does not
parse, a port taken, a run not found, a formation this machine cannot hold): the command line
says it in one line, exit status 2.

:func:`check_capacity` refuses, before anything starts, a run this machine cannot start or
hold: a controller process per UAV costs memory and start-up CPU (measured on the 2-core
reference machine, issue 22, 8), and the run's summary holds its log in memory.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path

__all__ = [
    "CONTROLLER_MEMORY_BYTES",
    "CONTROLLER_START_CPU_S",
    "FLIGHT_BYTES_PER_UAV_SECOND",
    "WORLD_STARTUP_TIMEOUT_S",
    "Machine",
    "RunInputError",
    "capacity_problem",
    "check_capacity",
]

#: Wall seconds the world waits for every controller and the recorder (``sil world
#: --startup-timeout``; ``sil run``'s world has this default).
WORLD_STARTUP_TIMEOUT_S = 120.0
#: Memory one ``sil controller`` process takes: its proportional set size flying (measured
#: 48-51 MiB, and MemAvailable fell 43-52 MiB per controller for 24 and 48 controllers; its
#: resident set is 86-105 MiB with the shared libraries counted in full).
CONTROLLER_MEMORY_BYTES = 50 * 2**20
#: CPU seconds (user + system) one ``sil controller`` spends from its start until it has joined
#: the run: the imports, the FMU-free controller set-up, the Zenoh session (measured 0.74-0.82 s).
CONTROLLER_START_CPU_S = 0.75
#: Memory per UAV and simulated second of the process that flies in-process or summarises the
#: log at the end (measured: 36 kB in-process, 28 kB reading a distributed run's log back).
FLIGHT_BYTES_PER_UAV_SECOND = 40_000
#: The world, the recorder and ``sil run`` itself, each about this much (measured 80-92 MiB).
_PROCESS_BYTES = 100 * 2**20
#: Share of the memory available a run may plan to take (the rest: the page cache, the others).
_MEMORY_SHARE = 0.8
#: Share of the world's start-up timeout the controllers' starts may plan to take, every core
#: busy with them: the world and the recorder work while they join, and other work shares the
#: machine (193 controllers joined in 120 s on 2 cores in issue 22, 260 would at the CPU cost).
_START_SHARE = 0.5


class RunInputError(Exception):
    """What a run was given cannot be flown or served; the message is the whole reason."""


@dataclass(frozen=True)
class Machine:
    """What this machine offers a run.

    Attributes
    ----------
    cores : float
        CPUs this process may use (its affinity, within a cgroup's CPU quota).
    available_bytes : int or None
        Memory available without swapping (``MemAvailable``, within a cgroup's limit);
        ``None`` where it cannot be read (no check then).
    """

    cores: float
    available_bytes: int | None

    @classmethod
    def here(cls) -> Machine:
        """This machine, as this process sees it (Linux ``/proc``, cgroup v2 or v1 files)."""
        cores: float = float(len(os.sched_getaffinity(0)))
        group = _cgroup_dir()
        v1 = Path("/sys/fs/cgroup")
        quota = _numbers(group / "cpu.max") if group else None
        quota = quota or _numbers(v1 / "cpu" / "cpu.cfs_quota_us", v1 / "cpu" / "cpu.cfs_period_us")
        if quota and len(quota) == 2 and quota[0] > 0 and quota[1] > 0:
            cores = min(cores, max(1.0, quota[0] / quota[1]))
        available = None
        meminfo = _words(Path("/proc/meminfo"))
        for i, word in enumerate(meminfo[:-1]):
            if word == "MemAvailable:" and meminfo[i + 1].isdigit():
                available = int(meminfo[i + 1]) * 1024
        memory = _numbers(group / "memory.max", group / "memory.current") if group else None
        memory = memory or _numbers(v1 / "memory" / "memory.limit_in_bytes",
                                    v1 / "memory" / "memory.usage_in_bytes")
        if memory and len(memory) == 2 and memory[0] < 2**60:  # 2**63 - page: no limit
            room = max(0, memory[0] - memory[1])
            available = room if available is None else min(available, room)
        return cls(cores, available)


def _words(path: Path) -> list[str]:
    try:
        return path.read_text().split()
    except (OSError, ValueError):
        return []


def _numbers(*paths: Path) -> list[int] | None:
    """The first word of each file as an integer (cgroup v2's ``cpu.max`` gives both of its
    words); ``None`` when one is missing or not a number (``max``: no limit)."""
    words = [word for path in paths for word in _words(path)[:2 if len(paths) == 1 else 1]]
    if not words or not all(word.lstrip("-").isdigit() for word in words):
        return None
    return [int(word) for word in words]


def _cgroup_dir() -> Path | None:
    """This process's cgroup v2 directory, if there is one."""
    try:
        lines = Path("/proc/self/cgroup").read_text().splitlines()
    except OSError:
        return None
    for line in lines:
        if line.startswith("0::"):
            directory = Path("/sys/fs/cgroup") / line[3:].lstrip("/")
            return directory if directory.is_dir() else None
    return None


def _gib(n_bytes: float) -> str:
    return f"{n_bytes / 2**30:.1f} GiB"


def capacity_problem(n_uavs: int, controllers: int, flight_s: float, machine: Machine,
                     startup_timeout_s: float = WORLD_STARTUP_TIMEOUT_S) -> str:
    """Why this machine cannot start or hold the run, in one line ("" when it can).

    Parameters
    ----------
    n_uavs : int
        Formation size.
    controllers : int
        Controller processes the run starts (``n_uavs`` distributed, 0 in-process or with
        MAVLink vehicles).
    flight_s : float
        Simulated seconds to fly (``inf``: on the wall clock until stopped, not weighed).
    machine : Machine
        What the machine offers (:meth:`Machine.here`).
    startup_timeout_s : float
        The world's wait for every controller.

    Returns
    -------
    str
        The reason, naming the numbers, or "".
    """
    per_core_s = CONTROLLER_START_CPU_S / machine.cores
    budget_s = _START_SHARE * startup_timeout_s
    if controllers * per_core_s > budget_s:
        fit = math.floor(budget_s / per_core_s)
        return (f"{controllers} controller processes cannot start in time here: at "
                f"{CONTROLLER_START_CPU_S:g} CPU s each they need about "
                f"{controllers * per_core_s:.0f} s of this machine's {machine.cores:g} "
                f"core(s), more than half the world's {startup_timeout_s:g} s start-up "
                f"timeout (at most {fit} fit); --inprocess flies them in one process")
    if machine.available_bytes is None:
        return ""
    allowed = _MEMORY_SHARE * machine.available_bytes
    base = _PROCESS_BYTES * (3 if controllers else 1)
    need = base + controllers * CONTROLLER_MEMORY_BYTES
    if controllers and need > allowed:
        fit = max(0, math.floor((allowed - base) / CONTROLLER_MEMORY_BYTES))
        return (f"{controllers} controller processes need about {_gib(need)} "
                f"({CONTROLLER_MEMORY_BYTES // 2**20} MiB each), more than "
                f"{_MEMORY_SHARE:.0%} of the {_gib(machine.available_bytes)} available "
                f"(at most {fit} fit); --inprocess flies them in one process")
    if math.isfinite(flight_s):
        need += n_uavs * flight_s * FLIGHT_BYTES_PER_UAV_SECOND
        if need > allowed:
            return (f"{n_uavs} UAV(s) x {flight_s:g} s need about {_gib(need)} to fly and "
                    f"summarise ({FLIGHT_BYTES_PER_UAV_SECOND // 1000} kB per UAV-second"
                    + (f", {controllers} controller processes" if controllers else "")
                    + f"), more than {_MEMORY_SHARE:.0%} of the "
                    f"{_gib(machine.available_bytes)} available: shorten --duration or fly "
                    "fewer UAVs")
    return ""


def check_capacity(n_uavs: int, controllers: int, flight_s: float,
                   startup_timeout_s: float = WORLD_STARTUP_TIMEOUT_S) -> None:
    """Refuse, before anything starts, a run this machine cannot start or hold.

    Raises
    ------
    RunInputError
        :func:`capacity_problem`'s reason, for this machine.
    """
    problem = capacity_problem(n_uavs, controllers, flight_s, Machine.here(), startup_timeout_s)
    if problem:
        raise RunInputError(problem)
