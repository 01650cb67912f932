"""A client of a run holding one role's credentials, as a separate process
(``python acl_client.py ENDPOINT RUN_ID CONFIG ...``), for ``test_acl.py``.

- ``--put KEY`` (repeatable, relative to ``sil/<run>/``): publishes on KEY every 50 ms, with
  ``session.put`` (no declared publisher, so no write-side filtering: the message leaves this
  process whether or not the world told it of a subscriber), a payload ``acl-attack:<MARK>``
  and an attachment of the right size (a tick and two tags of zeros) that fails
  authentication.
- ``--queryable KEY`` (repeatable): declares a queryable on KEY and counts the queries it is
  given, without answering them (the world's answers still reach whoever asked).
- ``--watch``: subscribes to ``sil/<run>/uav/*/tick`` too (not only to ``sil/<run>/world``),
  and to the controllers' liveliness tokens: prints ``alive controller/<i>`` for each.

It counts what arrives, the attacks (by their mark) apart from the run's own messages, and
prints ``ready`` once everything is declared, ``started`` at the run's first world bundle, and
at the end one JSON line:
``{"sent": {key: n}, "queries": {key: n}, "attacks": {"MARK key": n}, "genuine": {key: n}}``.
It ends at the run's end event (read from the world's bundles, which it may receive), when the
world's liveliness token goes, or after ``--timeout`` seconds.  Not later: after the end event
the recorder drains what is still arriving until 0.3 s pass without a message, so a flood that
reaches it (without the ACL) would hold the end of the run for the world's 30 s.
"""

from __future__ import annotations

import argparse
import json
import threading
import time
from collections import Counter
from pathlib import Path

import zenoh

from sil.wire.messages import RunEvent
from sil.wire.protocol import split_bundle
from sil.wire.transport import Keys, open_session, pack_header

PREFIX = b"acl-attack:"
PERIOD_S = 0.05


def is_end(payload: bytes) -> bool:
    """Whether a world bundle carries the run's end event."""
    try:
        parts = split_bundle(payload)
    except Exception:  # not a bundle (protobuf raises DecodeError)
        return False
    return any(topic == "event" and RunEvent.FromString(part).kind == "end"
               for topic, _, part in parts)


def main() -> int:
    """Run the client; 0 at the end (whichever comes first of the three)."""
    parser = argparse.ArgumentParser()
    parser.add_argument("endpoint")
    parser.add_argument("run_id")
    parser.add_argument("config", type=Path)
    parser.add_argument("--put", action="append", default=[], metavar="KEY")
    parser.add_argument("--queryable", action="append", default=[], metavar="KEY")
    parser.add_argument("--mark", default="attacker")
    parser.add_argument("--watch", action="store_true")
    parser.add_argument("--timeout", type=float, default=90.0)
    args = parser.parse_args()
    keys = Keys(args.run_id)
    session = open_session("client", connect=[args.endpoint], config_file=args.config)
    attacks: Counter[str] = Counter()
    genuine: Counter[str] = Counter()
    queries: Counter[str] = Counter()
    lock = threading.Lock()
    seen_world, gone, ended = threading.Event(), threading.Event(), threading.Event()

    def on_sample(sample: zenoh.Sample) -> None:
        key = keys.relative(str(sample.key_expr))
        payload = bytes(sample.payload)
        with lock:
            if payload.startswith(PREFIX):
                attacks[f"{payload[len(PREFIX):].decode()} {key}"] += 1
            else:
                if key == "world" and not genuine[key]:
                    print("started", flush=True)
                genuine[key] += 1
        if key == "world" and not payload.startswith(PREFIX) and is_end(payload):
            print("ended", flush=True)
            ended.set()

    def on_query(query: zenoh.Query) -> None:
        with lock:
            queries[keys.relative(str(query.key_expr))] += 1

    def on_controller(sample: zenoh.Sample) -> None:
        if sample.kind == zenoh.SampleKind.PUT:
            print(keys.relative(str(sample.key_expr)).replace("alive/", "alive ", 1), flush=True)

    def on_world(sample: zenoh.Sample) -> None:
        if sample.kind == zenoh.SampleKind.PUT:
            seen_world.set()
        elif seen_world.is_set():
            gone.set()

    handles = [session.liveliness().declare_subscriber(keys.alive("world"), on_world,
                                                       history=True)]
    handles.append(session.declare_subscriber(keys.world, on_sample))
    if args.watch:
        handles += [session.declare_subscriber(keys.all_controllers, on_sample),
                    session.liveliness().declare_subscriber(keys.alive("controller/*"),
                                                            on_controller, history=True)]
    handles += [session.declare_queryable(f"{keys.root}/{key}", on_query)
                for key in args.queryable]
    targets = [f"{keys.root}/{key}" for key in args.put]
    payload = PREFIX + args.mark.encode()
    sent: Counter[str] = Counter()
    print("ready", flush=True)
    deadline = time.monotonic() + args.timeout
    tick = 0
    while not (gone.is_set() or ended.is_set()) and time.monotonic() < deadline:
        for key in targets:
            session.put(key, payload, attachment=pack_header(tick, tick + 1, bytes(32)))
            sent[keys.relative(key)] += 1
        tick += 1
        gone.wait(PERIOD_S)
    time.sleep(0.2)  # what is in flight arrives
    for handle in handles:
        handle.undeclare()
    session.close()
    with lock:
        report = {"sent": dict(sent), "queries": dict(queries), "attacks": dict(attacks),
                  "genuine": dict(genuine)}
    print(json.dumps(report), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
