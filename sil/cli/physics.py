"""``sil world --autopilot-physics ardupilot``: the plant FMUs as ArduPilot SITL's physics.

The command checks its input, its log path included, before any UDP port is opened (a busy
port then leaves no log: checking creates nothing but the log's directory), and hands the rest
to :func:`sil.processes.physics_server.serve_autopilot_physics`.
"""

from __future__ import annotations

import argparse
import sys

from sil.cli.common import UsageError, check_log_path, default_log_path, ensure_plant
from sil.wire.runspec import RunSpec

__all__ = ["cmd_world_physics"]


def cmd_world_physics(args: argparse.Namespace, spec: RunSpec, duration_s: float | None) -> int:
    """Serve the physics of ``spec`` (``sil world``'s run) until every vehicle has flown
    ``duration_s`` physics seconds (``None``: forever), or a signal.

    Returns
    -------
    int
        0 when every vehicle flew ``--duration``, 130 when stopped by Ctrl-C or SIGTERM.
    """
    from sil.logs.metadata import run_metadata
    from sil.processes.physics_server import PhysicsOptions, serve_autopilot_physics

    if args.mavlink is not None:
        raise UsageError("--autopilot-physics and --mavlink exclude each other (SITL speaks "
                         "MAVLink itself)")
    if args.first_instance < 0:
        raise UsageError(f"--first-instance must be >= 0, got {args.first_instance}")
    log_path = default_log_path(args.log, spec.run_id)
    check_log_path(log_path, args.force)
    ensure_plant("sil world")
    metadata = run_metadata(["sil", *sys.argv[1:]] if args.argv is None else args.argv)
    options = PhysicsOptions(frame=args.frame, first_instance=args.first_instance,
                             duration_s=duration_s)
    return serve_autopilot_physics(spec, log_path, metadata, options)
