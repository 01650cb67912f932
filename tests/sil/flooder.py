"""A peer flooding a run's Zenoh network with garbage, as a separate process (``python
flooder.py ENDPOINT RUN``): small messages on ``sil/<run>/world``, ``sil/<run>/uav/1/tick``
(with and without a well-formed attachment) and a key nobody subscribes to, as fast as it can
up to ``--rate`` messages per second, until the world's liveliness token goes.  It prints
``flooding`` once started, and at the end one JSON line with the count sent.
"""

from __future__ import annotations

import argparse
import json
import os
import struct
import threading
import time

import zenoh

from sil.wire.transport import Keys, open_session


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("endpoint")
    parser.add_argument("run_id")
    parser.add_argument("--rate", type=float, default=50_000.0)
    parser.add_argument("--timeout", type=float, default=300.0)
    args = parser.parse_args()
    keys = Keys(args.run_id)
    session = open_session("client", connect=[args.endpoint])
    publishers = [session.declare_publisher(key) for key in
                  (keys.world, keys.controller(1), f"{keys.root}/garbage")]
    garbage = os.urandom(64)
    attachments = [None, struct.pack("<QQ", 7, 8) + os.urandom(32), os.urandom(5)]
    gone, seen = threading.Event(), threading.Event()

    def on_alive(sample: zenoh.Sample) -> None:
        if sample.kind == zenoh.SampleKind.DELETE:
            gone.set()
        else:
            seen.set()

    watch = session.liveliness().declare_subscriber(keys.alive("world"), on_alive,
                                                    history=True)
    seen.wait(30)
    print("flooding", flush=True)
    sent, started = 0, time.monotonic()
    deadline = started + args.timeout
    while not gone.is_set() and time.monotonic() < deadline:
        for publisher in publishers:
            for attachment in attachments:
                publisher.put(garbage, attachment=attachment)
                sent += 1
        ahead = sent / args.rate - (time.monotonic() - started)
        if ahead > 0:
            time.sleep(ahead)
    watch.undeclare()
    print(json.dumps({"sent": sent, "seconds": time.monotonic() - started}), flush=True)
    session.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
