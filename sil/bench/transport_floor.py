"""What one Zenoh round trip between two Python processes costs here: the floor under a tick.

A lockstep tick is at least one round trip world -> controller -> world.  This measures it with
nothing else in the way: two processes, sessions opened as the run opens them
(:func:`sil.run.transport.open_session`: the hub a listening peer, the other a client), 300-byte
payloads, each side receiving in a Zenoh callback that hands the sample to its main thread
through a queue (as the world and the controllers do).

``python -m sil.bench.transport_floor`` prints the median round trip and the CPU one side
spends per round trip, with the two processes free to run on any core and with both pinned to
one core: the difference is what handing a message to another core costs (on the 2-vCPU
virtual machine here, far more than on bare metal: waking a thread on the other vCPU goes
through the hypervisor).
"""

from __future__ import annotations

import os
import queue
import resource
import statistics
import subprocess
import sys
import time
from typing import Any

__all__ = ["describe", "round_trip"]

_PAYLOAD = b"\x00" * 300
_END = b"end"


def _cpu_s() -> float:
    usage = resource.getrusage(resource.RUSAGE_SELF)
    return usage.ru_utime + usage.ru_stime


def _echo(port: int) -> int:
    """The far side: answer every ping with a pong until the end marker."""
    from sil.run.transport import open_session

    session = open_session("client", connect=[f"tcp/127.0.0.1:{port}"])
    inbox: queue.SimpleQueue[bytes] = queue.SimpleQueue()
    subscriber = session.declare_subscriber("floor/ping", lambda s: inbox.put(bytes(s.payload)))
    publisher = session.declare_publisher("floor/pong")
    while (message := inbox.get()) != _END:
        publisher.put(message)
    subscriber.undeclare()
    session.close()
    return 0


def round_trip(count: int = 2000, one_core: bool = False) -> dict[str, Any]:
    """Median round trip [µs] and this side's CPU per round trip [µs] over ``count`` pings.

    With ``one_core`` both processes run on the first core this process may use.
    """
    allowed = os.sched_getaffinity(0)
    if one_core:
        _pin_process({min(allowed)})  # the echo process inherits it
    try:
        return _round_trip(count)
    finally:
        _pin_process(allowed)


def _pin_process(cpus: set[int]) -> None:
    """Every thread of this process (Zenoh's included) on ``cpus``."""
    for thread in os.listdir("/proc/self/task"):
        os.sched_setaffinity(int(thread), cpus)


def _round_trip(count: int) -> dict[str, Any]:
    from sil.run.transport import free_loopback_port, open_session

    port = free_loopback_port()
    session = open_session("peer", listen=[f"tcp/127.0.0.1:{port}"])
    inbox: queue.SimpleQueue[bytes] = queue.SimpleQueue()
    subscriber = session.declare_subscriber("floor/pong", lambda s: inbox.put(bytes(s.payload)))
    publisher = session.declare_publisher("floor/ping")
    echo = subprocess.Popen([sys.executable, "-m", "sil.bench.transport_floor", "--echo",
                             str(port)])
    try:
        deadline = time.monotonic() + 30.0
        while not publisher.matching_status.matching:  # the echo side subscribes
            if time.monotonic() > deadline or echo.poll() is not None:
                raise RuntimeError("the echo process did not connect")
            time.sleep(0.01)
        for _ in range(100):  # warm up
            publisher.put(_PAYLOAD)
            inbox.get(timeout=5.0)
        samples = []
        cpu = _cpu_s()
        for _ in range(count):
            started = time.perf_counter()
            publisher.put(_PAYLOAD)
            inbox.get(timeout=5.0)
            samples.append(time.perf_counter() - started)
        cpu = _cpu_s() - cpu
        publisher.put(_END)
        echo.wait(timeout=10)
    finally:
        if echo.poll() is None:
            echo.kill()
        subscriber.undeclare()
        session.close()
    return {"round_trip_us": 1e6 * statistics.median(samples), "cpu_us": 1e6 * cpu / count,
            "count": count}


def main() -> int:
    """Print the figures (or be the echo side with ``--echo PORT``)."""
    if sys.argv[1:2] == ["--echo"]:
        return _echo(int(sys.argv[2]))
    for one_core in (False, True):
        print(describe(round_trip(one_core=one_core), one_core))
    return 0


def describe(figures: dict[str, Any], one_core: bool) -> str:
    """One line of figures."""
    where = "both on one core" if one_core else "on any core"
    return (f"Zenoh round trip between two processes {where}: median "
            f"{figures['round_trip_us']:.0f} µs, {figures['cpu_us']:.0f} µs of CPU per round trip "
            "on one side")


if __name__ == "__main__":
    raise SystemExit(main())
