"""What one Zenoh round trip between two Python processes costs here: the floor under a tick.

A lockstep tick is at least one round trip world -> controller -> world.  This measures it with
nothing else in the way: two processes, sessions opened as the run opens them
(:func:`sil.wire.transport.open_session`: the hub a listening peer, the other a client), 300-byte
payloads, each side receiving in a Zenoh callback that hands the sample to its main thread
through a queue (as the world and the controllers do).

``python -m sil.bench.transport_floor`` prints the median round trip and the CPU one side
spends per round trip, with the two processes free to run on any core and with both pinned to
one core: the difference is what handing a message to another core costs (on the 2-vCPU
virtual machine here, far more than on bare metal: waking a thread on the other vCPU goes
through the hypervisor).

:func:`authentication_cost` is the before and after of :mod:`sil.wire.authentication` in one
run: the same round trip, plain and with the run's tags (the hub tags its message as the world
tags its states, the far side checks it and tags its answer twice as a controller does, the hub
checks that), in alternating blocks, so that the machine's drift falls on both alike.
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

from sil.processes.launcher import python_module

__all__ = ["authentication_cost", "describe", "describe_authentication", "round_trip",
           "tick_cost_us"]

_PAYLOAD = b"\x00" * 300
_END = b"end"
_BENCH_KEY = b"\x01" * 32  # the bench's own key: nothing here is secret
_RUN = "bench"


def _cpu_s() -> float:
    usage = resource.getrusage(resource.RUSAGE_SELF)
    return usage.ru_utime + usage.ru_stime


def _echo(port: int) -> int:
    """The far side: answer every ping with a pong until the end marker."""
    from sil.wire.transport import open_session

    session = open_session("client", connect=[f"tcp/127.0.0.1:{port}"])
    from sil.wire.authentication import tag, verify
    from sil.wire.transport import pack_header, unpack_header

    inbox: queue.SimpleQueue[tuple[bytes, bytes | None]] = queue.SimpleQueue()
    subscriber = session.declare_subscriber("floor/ping", lambda s: inbox.put(
        (bytes(s.payload), bytes(s.attachment) if s.attachment is not None else None)))
    publisher = session.declare_publisher("floor/pong")
    while (received := inbox.get())[0] != _END:
        message, attachment = received
        if attachment is None:
            publisher.put(message)
            continue
        tick, sequence, tags = unpack_header(attachment)  # as a controller takes the states
        if not tags:  # before authentication: the tick, and the claim in clear
            publisher.put(message, attachment=pack_header(tick, sequence, _BENCH_KEY[:16]))
            continue
        if not verify(tags, _BENCH_KEY, "state", _RUN, 0, tick, sequence, message):
            raise RuntimeError("the bench's state tag did not check")
        answer = tag(_BENCH_KEY, "command", _RUN, 1, tick, sequence, message) + tag(
            _BENCH_KEY, "report", _RUN, 1, tick, sequence, message)
        publisher.put(message, attachment=pack_header(tick, sequence, answer))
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
        return _round_trip(count, (None,))[None]
    finally:
        _pin_process(allowed)


def authentication_cost(count: int = 2000, blocks: int = 8) -> dict[str, Any]:
    """The round trip as before authentication (the tick and the claim in clear) and with the
    tags, ``count`` each, in ``blocks`` alternating blocks; medians [µs], their difference,
    and the time of one tag check [µs] (the world checks one per controller)."""
    import timeit

    from sil.wire.authentication import tag, verify

    figures = _round_trip(count, (False, True), blocks)
    stamp = tag(_BENCH_KEY, "command", _RUN, 1, 7, 8, _PAYLOAD)
    checks = 20000
    check_s = timeit.timeit(lambda: verify(stamp, _BENCH_KEY, "command", _RUN, 1, 7, 8,
                                           _PAYLOAD), number=checks) / checks
    plain, signed = figures[False]["round_trip_us"], figures[True]["round_trip_us"]
    return {"plain_us": plain, "authenticated_us": signed, "added_us": signed - plain,
            "check_us": 1e6 * check_s, "count": count}


def _pin_process(cpus: set[int]) -> None:
    """Every thread of this process (Zenoh's included) on ``cpus``."""
    for thread in os.listdir("/proc/self/task"):
        os.sched_setaffinity(int(thread), cpus)


def _round_trip(count: int, variants: tuple[bool | None, ...], blocks: int = 1
                ) -> dict[bool | None, dict[str, Any]]:
    """Per variant (None: no attachment; False: the tick and the claim in clear, as before
    authentication; True: the tags): median round trip and CPU, ``count`` round trips in
    ``blocks`` blocks taken in turn."""
    from sil.wire.authentication import tag, verify
    from sil.wire.transport import free_loopback_port, open_session, pack_header, unpack_header

    port = free_loopback_port()
    session = open_session("peer", listen=[f"tcp/127.0.0.1:{port}"])
    inbox: queue.SimpleQueue[tuple[bytes, bytes | None]] = queue.SimpleQueue()
    subscriber = session.declare_subscriber("floor/pong", lambda s: inbox.put(
        (bytes(s.payload), bytes(s.attachment) if s.attachment is not None else None)))
    publisher = session.declare_publisher("floor/ping")

    def once(tick: int, authenticated: bool | None) -> None:
        if authenticated is None:  # the bare floor: no attachment
            publisher.put(_PAYLOAD)
            inbox.get(timeout=5.0)
            return
        if not authenticated:  # the protocol before authentication: tick, tick + claim
            publisher.put(_PAYLOAD, attachment=pack_header(tick, tick + 1))
            message, attachment = inbox.get(timeout=5.0)
            unpack_header(attachment)
            return
        state_tag = tag(_BENCH_KEY, "state", _RUN, 0, tick, tick + 1, _PAYLOAD)  # as the world
        publisher.put(_PAYLOAD, attachment=pack_header(tick, tick + 1, state_tag))
        message, attachment = inbox.get(timeout=5.0)
        got, sequence, tags = unpack_header(attachment)
        if not verify(tags[:16], _BENCH_KEY, "command", _RUN, 1, got, sequence, message):
            raise RuntimeError("the bench's command tag did not check")

    echo = subprocess.Popen(python_module("sil.bench.transport_floor", "--echo", str(port)))
    try:
        deadline = time.monotonic() + 30.0
        while not publisher.matching_status.matching:  # the echo side subscribes
            if time.monotonic() > deadline or echo.poll() is not None:
                raise RuntimeError("the echo process did not connect")
            time.sleep(0.01)
        for k in range(100):  # warm up
            for variant in variants:
                once(k, variant)
        samples: dict[bool | None, list[float]] = {v: [] for v in variants}
        cpu = dict.fromkeys(variants, 0.0)
        per_block = max(1, count // blocks)
        tick = 0
        for _ in range(blocks):
            for variant in variants:
                used = _cpu_s()
                for _ in range(per_block):
                    tick += 1
                    started = time.perf_counter()
                    once(tick, variant)
                    samples[variant].append(time.perf_counter() - started)
                cpu[variant] += _cpu_s() - used
        publisher.put(_END)
        echo.wait(timeout=10)
    finally:
        if echo.poll() is None:
            echo.kill()
        subscriber.undeclare()
        session.close()
    return {v: {"round_trip_us": 1e6 * statistics.median(samples[v]),
                "cpu_us": 1e6 * cpu[v] / len(samples[v]), "count": len(samples[v])}
            for v in variants}


def main() -> int:
    """Print the figures (or be the echo side with ``--echo PORT``)."""
    if sys.argv[1:2] == ["--echo"]:
        return _echo(int(sys.argv[2]))
    for one_core in (False, True):
        print(describe(round_trip(one_core=one_core), one_core))
    print(describe_authentication(authentication_cost()))
    return 0


def describe_authentication(figures: dict[str, Any], tick_us: float | None = None,
                            n_uavs: int = 3) -> str:
    """One line: the round trip plain and authenticated, and (with ``tick_us``) the tick's
    share: the added round trip plus the world's further ``n_uavs - 1`` checks."""
    text = (f"authentication: round trip {figures['plain_us']:.0f} µs plain, "
            f"{figures['authenticated_us']:.0f} µs with tags (+{figures['added_us']:.1f} µs; "
            f"one check {figures['check_us']:.2f} µs)")
    if tick_us:
        text += f", {100 * tick_cost_us(figures, n_uavs) / tick_us:.1f} % of a {n_uavs}-UAV " \
                f"tick of {tick_us:.0f} µs"
    return text


def tick_cost_us(figures: dict[str, Any], n_uavs: int) -> float:
    """What authentication adds to a lockstep tick of ``n_uavs`` controllers [µs]."""
    return max(0.0, figures["added_us"]) + (n_uavs - 1) * figures["check_us"]


def describe(figures: dict[str, Any], one_core: bool) -> str:
    """One line of figures."""
    where = "both on one core" if one_core else "on any core"
    return (f"Zenoh round trip between two processes {where}: median "
            f"{figures['round_trip_us']:.0f} µs, {figures['cpu_us']:.0f} µs of CPU per round trip "
            "on one side")


if __name__ == "__main__":
    raise SystemExit(main())
