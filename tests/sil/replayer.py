"""A replayer on the run's Zenoh network, as a separate process (``python replayer.py ENDPOINT
RUN``): it holds no key, and re-sends what it hears, byte for byte (payload and attachment).

Every world bundle is sent again once, right after it was heard; UAV 1's newest bundle is sent
again every 20 ms, for as long as the run lasts (as if to keep a paused controller's last
command fresh).  It prints ``listening`` once subscribed, and at the end one JSON line of what
it re-sent.  It ends when the world's liveliness token goes, or after ``--timeout`` seconds.
"""

from __future__ import annotations

import argparse
import json
import threading
import time

import zenoh

from sil.wire.transport import Keys, open_session


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("endpoint")
    parser.add_argument("run_id")
    parser.add_argument("--timeout", type=float, default=120.0)
    args = parser.parse_args()
    keys = Keys(args.run_id)
    session = open_session("client", connect=[args.endpoint])
    world = session.declare_publisher(keys.world)
    controller = session.declare_publisher(keys.controller(1))
    sent = {"world": 0, "uav1": 0}
    newest: list[tuple[bytes, bytes]] = []
    lock = threading.Lock()
    gone = threading.Event()

    seen: set[bytes] = set()  # our own copies come back to us: each is re-sent once

    def on_world(sample: zenoh.Sample) -> None:
        if sample.attachment is None:
            return
        attachment = bytes(sample.attachment)
        with lock:
            if attachment in seen:
                return
            seen.add(attachment)
            sent["world"] += 1
        world.put(bytes(sample.payload), attachment=attachment)

    def on_command(sample: zenoh.Sample) -> None:
        if sample.attachment is not None:
            with lock:
                newest[:] = [(bytes(sample.payload), bytes(sample.attachment))]

    def on_alive(sample: zenoh.Sample) -> None:
        if sample.kind == zenoh.SampleKind.DELETE:
            gone.set()

    handles = [
        session.declare_subscriber(keys.world, on_world),
        session.declare_subscriber(keys.controller(1), on_command),
        session.liveliness().declare_subscriber(keys.alive("world"), on_alive, history=True),
    ]
    print("listening", flush=True)
    deadline = time.monotonic() + args.timeout
    while not gone.wait(0.02) and time.monotonic() < deadline:
        with lock:
            last = list(newest)
        for payload, attachment in last:
            controller.put(payload, attachment=attachment)
            sent["uav1"] += 1
    for handle in handles:
        handle.undeclare()
    with lock:
        print(json.dumps(sent), flush=True)
    session.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
