"""An attacker on the run's Zenoh network, as a separate process (``python attacker.py``).

It joins the world's endpoint as any peer can, sniffs ``sil/<run>/uav/*/tick`` and
``sil/<run>/world``, and forges:

- commands for UAV 1 (zero thrust) for the sniffed tick and the next three, with the sniffed
  attachment (its tick and tags, valid for another payload), and with the old protocol's
  "tick + claim" attachment carrying what was sniffed in the tags' place;
- world bundles in which UAV 1 stands at z = 50 m, with the sniffed attachment and with none.

It prints ``listening`` once subscribed, and at the end one JSON line of what it sent.  It ends
when the world's liveliness token goes, or after ``--timeout`` seconds.
"""

from __future__ import annotations

import argparse
import json
import struct
import threading

import numpy as np
import zenoh

from bridge.attitude_target import AttitudeTargetCodec
from interfaces.types import AttitudeTarget
from sil.wire.messages import MavlinkFrame
from sil.wire.protocol import bundle_payload, decode_state_batch, split_bundle, state_batch_payload
from sil.wire.transport import Keys, open_session

MAX_THRUST_N = 11.23


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("endpoint")
    parser.add_argument("run_id")
    parser.add_argument("--timeout", type=float, default=60.0)
    args = parser.parse_args()
    keys = Keys(args.run_id)
    session = open_session("client", connect=[args.endpoint])
    commands = session.declare_publisher(keys.controller(1))
    world = session.declare_publisher(keys.world)
    codec = AttitudeTargetCodec(1, MAX_THRUST_N)
    zero = AttitudeTarget(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, MAX_THRUST_N)
    sent = {"commands": 0, "states": 0, "sniffed_commands": 0, "sniffed_states": 0}
    lock = threading.Lock()
    gone = threading.Event()

    def forge_command(tick: int, attachment: bytes) -> None:
        frame = codec.encode(zero, 1, tick * 50)
        part = MavlinkFrame(tick=tick, uav=1, frame=frame).SerializeToString()
        payload = bundle_payload([("uav/1/attitude_target", tick, part)])
        commands.put(payload, attachment=attachment)

    def on_command(sample: zenoh.Sample) -> None:
        if not str(sample.key_expr).endswith("/uav/1/tick") or sample.attachment is None:
            return
        try:
            if len(split_bundle(bytes(sample.payload))) < 2:
                return  # one of ours (a real bundle also carries diagnostics and timing)
        except Exception:
            return
        attachment = bytes(sample.attachment)
        tick = struct.unpack_from("<Q", attachment)[0]
        with lock:
            sent["sniffed_commands"] += 1
            for ahead in range(4):
                stamped = struct.pack("<Q", tick + ahead) + attachment[8:]
                forge_command(tick + ahead, stamped)  # the sniffed tags, another payload
                forge_command(tick + ahead, stamped[:24])  # "tick + claim"
                sent["commands"] += 2

    def on_world(sample: zenoh.Sample) -> None:
        if sample.attachment is None:
            return
        try:
            parts = split_bundle(bytes(sample.payload), nested=False)
        except Exception:
            return
        for topic, tick, payload in parts:
            if topic != "states":
                continue
            _, time_s, states, failsafe, _ = decode_state_batch(payload)
            if states[0, 2] == 50.0:
                return  # one of ours
            forged = np.array(states)
            forged[0, 2] = 50.0
            bundle = bundle_payload([("states", tick, state_batch_payload(tick, time_s, forged,
                                                                          failsafe))])
            with lock:
                sent["sniffed_states"] += 1
                world.put(bundle, attachment=bytes(sample.attachment))
                world.put(bundle, attachment=struct.pack("<Q", tick))
                sent["states"] += 2

    def on_alive(sample: zenoh.Sample) -> None:
        if sample.kind == zenoh.SampleKind.DELETE:
            gone.set()

    handles = [
        session.declare_subscriber(keys.all_controllers, on_command),
        session.declare_subscriber(keys.world, on_world),
        session.liveliness().declare_subscriber(keys.alive("world"), on_alive, history=True),
    ]
    print("listening", flush=True)
    gone.wait(args.timeout)
    for handle in handles:
        handle.undeclare()
    with lock:
        print(json.dumps(sent), flush=True)
    session.close()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
