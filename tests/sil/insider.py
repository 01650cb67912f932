"""UAV 1's controller gone rogue, as a separate process (``python insider.py ENDPOINT RUN``).

It claims UAV 1 as any controller does (it holds ``K_1`` and ``P_1``, under the documented ACL
too) and flies it with the real controller, one honest bundle per tick.  Before each honest
bundle it sends, with valid tags, bundles holding what UAV 1's controller may not say:
UAV 2's state at z = 50 m and a zero-thrust frame as UAV 2's command, a run event, a part
naming ``uav/9/state`` (no such UAV), a part of another tick, and at tick 10 a fake ``end``.
It prints ``claimed`` once it holds the UAV, and at the end one JSON line of what it sent.
"""

from __future__ import annotations

import argparse
import json
import queue

import numpy as np
import zenoh

from bridge.attitude_target import AttitudeTargetCodec
from interfaces.types import AttitudeTarget
from sil.simulation.controller_core import ControllerCore
from sil.wire.admission import Receiver
from sil.wire.authentication import ControllerGrant, parse_reply, tag
from sil.wire.messages import MavlinkFrame, RunEvent
from sil.wire.protocol import bundle_payload, decode_state_batch, event_payload, state_payload
from sil.wire.runspec import RunSpec
from sil.wire.transport import Keys, open_session, pack_header, unpack_header


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("endpoint")
    parser.add_argument("run_id")
    args = parser.parse_args()
    keys, run = Keys(args.run_id), args.run_id
    session = open_session("client", connect=[args.endpoint])
    answer = {}
    for reply in session.get(keys.claim(1), timeout=10.0):
        answer = parse_reply(bytes(reply.ok.payload)) if reply.ok is not None else {}
    grant, spec = ControllerGrant.from_reply(answer), RunSpec.from_json(answer["spec"])
    core = ControllerCore(1, spec.n_uavs, spec.scenario(), spec.tuning_object(),
                          spec.controller, spec.solver)
    codec = AttitudeTargetCodec(2, 11.23)
    zero = AttitudeTarget(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 11.23)
    receiver = Receiver(run, spec.n_uavs, grant.world_key, nested=False)
    inbox: queue.SimpleQueue[tuple[str, bytes]] = queue.SimpleQueue()

    def on_world(sample: zenoh.Sample) -> None:
        tick, sequence, tags = unpack_header(bytes(sample.attachment) if sample.attachment
                                             else None)
        found = receiver.admit("world", tick, sequence, tags, bytes(sample.payload))
        if not isinstance(found, str):
            for topic, _, payload in found.parts:
                if topic in ("states", "event"):
                    inbox.put((topic, payload))

    subscriber = session.declare_subscriber(keys.world, on_world)
    publisher = session.declare_publisher(keys.controller(1))
    token = session.liveliness().declare_token(keys.alive("controller/1"))
    sequence = 0
    sent = {"foreign": 0, "honest": 0}

    def send(tick: int, parts: list[tuple[str, int, bytes]]) -> None:
        nonlocal sequence
        sequence += 1
        payload = bundle_payload(parts)
        tags = (tag(grant.command_key, "command", run, 1, tick, sequence, payload)
                + tag(grant.report_key, "report", run, 1, tick, sequence, payload))
        publisher.put(payload, attachment=pack_header(tick, sequence, tags))

    print("claimed", flush=True)
    while True:
        kind, payload = inbox.get(timeout=60.0)
        if kind == "event":
            if RunEvent.FromString(payload).kind == "end":
                break
            continue
        tick, time_s, states, _, crashed = decode_state_batch(payload)
        honest = [(p.topic, tick, p.payload) for p in core.on_state_batch(tick, states, crashed)]
        high = np.array(states[1])
        high[2] = 50.0
        frame = MavlinkFrame(tick=tick, uav=2, frame=codec.encode(zero, 2, tick * 50))
        for foreign in (
            [("uav/2/state", tick, state_payload(tick, time_s, 2, high, False))],
            [("uav/2/attitude_target", tick, frame.SerializeToString())],
            [("event", tick, event_payload(time_s, "insider", "an event from UAV 1"))],
            [("uav/9/state", tick, state_payload(tick, time_s, 9, high, False))],
            [(honest[0][0], tick + 5, honest[0][2])],  # its own topic, another tick
            *([[("event", tick, event_payload(time_s, "end", "completed"))]] if tick == 10
              else []),
        ):
            send(tick, honest + foreign)
            sent["foreign"] += 1
        send(tick, honest)
        sent["honest"] += 1
    token.undeclare()
    subscriber.undeclare()
    print(json.dumps(sent), flush=True)
    session.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
