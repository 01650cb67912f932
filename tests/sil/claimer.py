"""A local process that takes a run's UAV and recorder role if it can (``python claimer.py
ENDPOINT RUN``): it reads both from ``sil run``'s command line, as any user can, and claims
``claim/1`` and ``claim/recorder`` every 10 ms from before the world listens until it is gone.
It prints one JSON line: how many claims were answered, granted and refused, and the reasons.
"""

from __future__ import annotations

import argparse
import json
import socket
import time
from collections import Counter

from sil.wire.authentication import parse_reply
from sil.wire.transport import Keys, open_session


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("endpoint")
    parser.add_argument("run_id")
    parser.add_argument("--timeout", type=float, default=120.0)
    args = parser.parse_args()
    keys = Keys(args.run_id)
    deadline = time.monotonic() + args.timeout
    host, port = args.endpoint.removeprefix("tcp/").rsplit(":", 1)
    while time.monotonic() < deadline:  # the moment the world listens
        try:
            socket.create_connection((host, int(port)), timeout=0.05).close()
            break
        except OSError:
            time.sleep(0.005)
    session = open_session("client", connect=[args.endpoint])
    print("connected", flush=True)
    counts: Counter[str] = Counter()
    reasons: Counter[str] = Counter()
    alive = session.liveliness()
    seen_world = False
    while time.monotonic() < deadline:
        for what in ("1", "recorder"):
            for reply in session.get(f"{keys.root}/claim/{what}", timeout=1.0):
                if reply.ok is None:
                    continue
                answer = parse_reply(bytes(reply.ok.payload))
                counts["granted" if answer.get("granted") else "refused"] += 1
                reasons[str(answer.get("reason"))] += 1
        world = list(alive.get(keys.alive("world"), timeout=1.0))
        seen_world = seen_world or bool(world)
        if seen_world and not world:
            break
        time.sleep(0.01)
    print(json.dumps({**counts, "reasons": dict(reasons)}), flush=True)
    session.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
