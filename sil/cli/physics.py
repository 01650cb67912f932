"""``sil world --autopilot-physics ardupilot``: the plant FMUs as ArduPilot SITL's physics.

The world then has no controllers and no Zenoh hub: each UAV answers one ArduCopter SITL
instance's JSON frames (:mod:`sil.processes.json_physics`), and the world writes the flight's log
itself (``--log``), the physics' truth: states, peak inputs, PWM, rotor speeds, frame counts.
"""

from __future__ import annotations

import argparse
import math
import signal
import sys
import threading
from dataclasses import asdict
from pathlib import Path

from sil.cli.common import UsageError, check_log_path, ensure_plant
from sil.wire.runspec import RunSpec

__all__ = ["serve_autopilot_physics"]


def serve_autopilot_physics(args: argparse.Namespace, spec: RunSpec,
                            duration_s: float | None) -> int:
    """Serve the physics of ``spec`` until every vehicle has flown ``duration_s`` physics
    seconds (``None``: forever), or a signal.

    Returns
    -------
    int
        0 when every vehicle flew ``--duration``, 130 when stopped by Ctrl-C or SIGTERM.
    """
    from fmu.motors import Airframe
    from sil.logs.metadata import run_metadata
    from sil.processes.json_physics import AutopilotPhysicsServer, PhysicsError
    from sil.processes.recorder_node import open_run_log

    if args.mavlink is not None:
        raise UsageError("--autopilot-physics and --mavlink exclude each other (SITL speaks "
                         "MAVLink itself)")
    if args.first_instance < 0:
        raise UsageError(f"--first-instance must be >= 0, got {args.first_instance}")
    duration = duration_s or math.inf
    log_path = args.log if args.log is not None else Path("logs") / f"{spec.run_id}.mcap"
    ensure_plant("sil world")
    scenario = spec.scenario()
    airframe = Airframe(frame=args.frame, arm_length_m=scenario.plant.arm_length_m,
                        max_thrust_n=scenario.plant.max_thrust_n)
    metadata = run_metadata(["sil", *sys.argv[1:]] if args.argv is None else args.argv)
    metadata["run"]["flown_by"] = "ArduPilot SITL on sil world --autopilot-physics ardupilot"
    metadata["airframe"] = {key: str(value) for key, value in asdict(airframe).items()}
    period = spec.tuning_object().translational_period_s
    log = None

    def sink(tick: int, publications: list) -> None:
        assert log is not None
        for pub in publications:
            log.add(tick, pub.topic, pub.payload)
            if pub.topic == "clock":
                log.flush_before(tick - 40)  # the vehicles' clocks drift apart: 2 s of margin

    def say(text: str) -> None:
        print(f"sil world: {text}", file=sys.stderr, flush=True)

    stop = threading.Event()
    previous = {sig: signal.signal(sig, lambda *_: stop.set())
                for sig in (signal.SIGINT, signal.SIGTERM)}
    server = None
    try:
        try:
            server = AutopilotPhysicsServer(
                scenario, spec.n_uavs, period, sink, airframe,
                first_instance=args.first_instance, duration_s=duration, say=say,
            )
        except PhysicsError as exc:
            raise UsageError(str(exc)) from None
        check_log_path(log_path, args.force)  # after the ports: a busy one leaves no log
        log = open_run_log(log_path, spec, metadata)
        print(f"ready udp/127.0.0.1:{server.ports[0]} {spec.run_id}", flush=True)
        for uav, port in enumerate(server.ports, start=1):
            say(f"UAV {uav}: ArduPilot JSON physics on udp/127.0.0.1:{port} (arducopter "
                f"--model JSON:127.0.0.1 --instance {args.first_instance + uav - 1}), "
                f"{args.frame} frame")
        server.serve(stop.is_set)
        interrupted = stop.is_set()
        server.end("interrupted" if interrupted else "completed")
        for vehicle in server.vehicles:
            say(f"UAV {vehicle.uav}: {vehicle.counts()}")
    finally:
        if server is not None:
            server.close()
        if log is not None:
            log.close()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    say(f"wrote {log_path}")
    return 130 if interrupted else 0
