"""``sil replay``, ``sil info``, ``sil plot`` and ``sil compare``: working with flight logs.

A log that cannot be read (missing, corrupt, not from formation-sil) is a usage error: one line
on stderr, exit status 2.  A truncated log is read up to its last complete chunk, with a warning.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

from sil.cli.common import UsageError, bounded, run_id, working
from sil.logs.reader import LogContents, LogError, read_log
from sil.logs.report import add_timeliness, comparison_labels, print_comparison, print_info

__all__ = ["add_log_commands", "cmd_compare", "cmd_info", "cmd_plot", "cmd_replay"]


def add_log_commands(sub: Any) -> None:
    """Register the log sub-commands on ``sil``'s sub-parser action."""
    replay = sub.add_parser(
        "replay", help="publish a recorded flight back onto Zenoh, or --verify its commands"
    )
    replay.add_argument("log", type=Path, help="the MCAP flight log (required)")
    replay.add_argument("--verify", action="store_true",
                        help="re-run the controllers on the recorded states; every recorded "
                             "SET_ATTITUDE_TARGET must be reproduced bit for bit")
    pace = replay.add_mutually_exclusive_group()
    pace.add_argument("--speed", type=bounded("--speed"), default=1.0,
                      help="simulated seconds per wall-clock second (default: %(default)s)")
    pace.add_argument("--fast", action="store_true",
                      help="publish as fast as possible (default: paced by --speed)")
    replay.add_argument("--topics", action="append", default=[], metavar="GLOB",
                        help="replay only these raw topics, e.g. 'uav/1/*' (repeatable; "
                             "default: all)")
    where = replay.add_mutually_exclusive_group()
    where.add_argument("--listen", default=None, metavar="ENDPOINT",
                       help="Zenoh endpoint to listen on (default: tcp/127.0.0.1:7447)")
    where.add_argument("--connect", default=None, metavar="ENDPOINT",
                       help="Zenoh endpoint to connect to instead (default: listen)")
    replay.add_argument("--run-id", type=run_id, default=None, metavar="ID",
                        help="publish under this run id (default: the log's)")
    replay.add_argument("--wait", type=bounded("--wait"), default=10.0, metavar="S",
                        help="wall seconds to wait for a subscriber before playing "
                             "(default: %(default)g)")
    replay.add_argument("--zenoh-config", type=Path, default=None, metavar="FILE",
                        help="Zenoh JSON5 config: TLS, mTLS, user/password (default: none)")
    from sil.cli.run import add_gcs_arguments

    add_gcs_arguments(replay)

    info = sub.add_parser("info", help="what a flight log holds: run, channels, faults, metrics")
    info.add_argument("log", type=Path, help="the MCAP flight log (required)")
    info.add_argument("--json", action="store_true",
                      help="print one JSON object instead of the tables")
    info.add_argument("--scenario-of", type=Path, default=None, metavar="FLY.mcap",
                      help="with a sil world --autopilot-physics log: also the physics' truth "
                           "over the scenario phase of this sil fly log of the same vehicles "
                           "(tracking, formation, peak inputs and PWM; default: none)")

    plot = sub.add_parser("plot", help="PNG figures of a flight log (trajectories, tracking ...)")
    plot.add_argument("log", type=Path, help="the MCAP flight log (required)")
    plot.add_argument("--out", type=Path, default=None, metavar="DIR",
                      help="directory for the figures (default: logs/<log name>-plots)")

    compare = sub.add_parser("compare", help="one metrics table for several flight logs")
    compare.add_argument("logs", type=Path, nargs="+", help="MCAP flight logs (one or more)")
    compare.add_argument("--plot", type=Path, default=None, metavar="DIR",
                         help="also write overlaid figures into DIR (default: no figures)")
    compare.add_argument("--json", action="store_true",
                         help="print JSON instead of the table")
    compare.add_argument("--per-uav", action="store_true",
                         help="also print every UAV's response to every impulse (default: the "
                              "worst UAV)")
    compare.add_argument("--no-isolate", action="store_true",
                         help="skip the impulse isolation, which flies each lockstep log again "
                              "without each impulse (default: isolate)")


def _open(path: Path) -> LogContents:
    log = read_log(path)
    _warn(log)
    return log


def _usage(message: str) -> None:
    raise UsageError(message)


# ---------------------------------------------------------------------------------- replay
def cmd_replay(args: argparse.Namespace) -> int:
    """``sil replay``."""
    try:
        log = _open(args.log)
        if args.verify:
            return _verify(log)
        return _replay(log, args)
    except LogError as exc:
        _usage(str(exc))
    return 2  # pragma: no cover - _usage raises


def _verify(log: LogContents) -> int:
    from interfaces.numerics import math_profile
    from sil.logs.verify import describe, verify_log

    recorded_kernels = log.metadata.get("versions", {}).get("math_kernels", "unknown")
    if recorded_kernels != math_profile():
        print(f"warning: the log was flown with {recorded_kernels!r} floating-point kernels, "
              f"this process uses {math_profile()!r}: last-bit differences are possible",
              file=sys.stderr)
    report = verify_log(log)
    for line in describe(report, log.path):
        print(line)
    return 0 if report.ok else 1


def _replay(log: LogContents, args: argparse.Namespace) -> int:
    from sil.cli.run import gcs_options
    from sil.processes.gcs_follower import open_gcs_bridge
    from sil.processes.replay import Replayer
    from sil.processes.stop_signals import StopRequest, request_stop_on, restore_handlers
    from sil.wire.transport import TransportError, open_session

    try:
        if args.connect:
            session = open_session("client", connect=[args.connect],
                                   config_file=args.zenoh_config)
            where = f"connected to {args.connect}"
        else:
            listen = args.listen or "tcp/127.0.0.1:7447"
            session = open_session("peer", listen=[listen], config_file=args.zenoh_config)
            where = f"listening on {listen}"
    except TransportError as exc:
        _usage(str(exc))
    stop = StopRequest()
    previous = request_stop_on(stop)
    try:
        replayer = Replayer(log, session, args.run_id, args.topics,
                            None if args.fast else args.speed)
        print(f"sil replay: {log.path} as run {replayer.spec.run_id}, {where}", file=sys.stderr,
              flush=True)
        options = gcs_options(args)
        gcs = None if options is None else open_gcs_bridge(options, replayer.spec)
        if gcs is None and not replayer.wait_for_subscriber(args.wait, stop) \
                and not stop.is_set():
            print(f"sil replay: no subscriber within {args.wait:g} s; playing anyway",
                  file=sys.stderr)
        try:
            stats = replayer.serve(stop, tap=None if gcs is None else gcs.feed)
        finally:
            replayer.close()
            if gcs is not None:
                gcs.close()
    finally:
        restore_handlers(previous)
        session.close()
    state = "interrupted" if stats.interrupted else "done"
    print(f"sil replay: {state}: {stats.messages} messages in {stats.bundles} bundles over "
          f"{stats.ticks} ticks, up to t = {stats.last_time_s:.2f} s")
    return 130 if stats.interrupted else 0


# ------------------------------------------------------------------------------------ info
def cmd_info(args: argparse.Namespace) -> int:
    """``sil info``."""
    summary = _summary(args.log, "sil info")
    info = _info_dict(summary)
    if args.scenario_of is not None:
        info["scenario_truth"] = _scenario_truth(summary, args.scenario_of)
    if args.json:
        print(json.dumps(info, default=_json_number))
        return 0
    print_info(summary, info)
    return 0


def _scenario_truth(summary: Any, fly_path: Path) -> list[dict[str, Any]]:
    from sil.logs.motors import scenario_truth

    if not any(topic.endswith("/motors") for topic in summary.log.channels):
        _usage(f"{summary.log.path} is not a sil world --autopilot-physics log")
    try:
        fly = read_log(fly_path)
    except LogError as exc:
        _usage(str(exc))
    if fly.metadata.get("run", {}).get("flown_by") != "sil fly":
        _usage(f"--scenario-of: {fly_path} is not a sil fly log")
    rows = scenario_truth(summary.log, fly)
    if not rows:
        _usage(f"--scenario-of: {fly_path} has no scenario phase found in {summary.log.path}")
    return rows


def _summary(path: Path, command: str, warn: bool = True) -> Any:
    from sil.logs.info import summarize_log

    try:
        with working(command, f"reading {path}"):
            summary = summarize_log(path)
    except LogError as exc:
        _usage(str(exc))
    if warn:
        _warn(summary.log)
    return summary


def _warn(log: LogContents) -> None:
    for warning in log.warnings:
        print(f"warning: {warning}", file=sys.stderr)


def _info_dict(summary: Any) -> dict[str, Any]:
    from sil.logs.motors import motor_summary
    from sil.logs.uncertainty_report import flight_draws

    log, spec = summary.log, summary.spec
    timeliness = summary.timeliness
    motors = motor_summary(log, spec.tuning_object().translational_period_s)
    controlled = summary.controlled
    rows = add_timeliness(summary.uav_metrics(), timeliness)
    if not controlled:  # the plant's truth only: over the flights of a physics log, or the log
        rows = [] if motors else [{**{k: r[k] for k in _PLANT_KEYS},
                                   "bound_samples": PHYSICS_SAMPLES} for r in rows]
    return {
        "log": str(log.path),
        "truncated": log.truncated,
        "run_id": spec.run_id,
        "scenario": summary.flight.scenario.name,
        "controller": spec.controller if controlled else None,
        "tuning": spec.tuning if controlled else None,
        "solver": spec.solver if controlled else None,
        "uavs": spec.n_uavs,
        "duration_s": summary.duration_s,
        "completed": summary.flight.completed,
        "stop_reason": summary.flight.stop_reason,
        "realtime_factor": spec.realtime_factor,
        "flown": summary.flown,
        "command_line": log.metadata.get("run", {}).get("command_line", ""),
        "git_revision": log.metadata.get("run", {}).get("git_revision", ""),
        "versions": log.metadata.get("versions", {}),
        "channels": [
            {"topic": c.topic, "schema": c.schema_name, "encoding": c.message_encoding,
             "count": c.count}
            for c in sorted(log.channels.values(), key=lambda c: c.topic)
        ],
        "faults": [
            {"time_s": e.time_s, "kind": e.kind, "uav": e.uav, "text": e.text}
            for e in summary.faults
        ],
        "uavs_metrics": rows,
        "world_overruns": (None if timeliness is None or timeliness.world is None
                           else timeliness.world.as_dict()),
        "motors": motors,
        "uncertainty": flight_draws(
            summary.flight.scenario, spec.n_uavs, len(summary.flight.time_s),
            spec.tuning_object().attitude_steps_per_tick,
            spec.tuning_object().attitude_period_s),
    }


#: What ``sil info`` keeps of a UAV's metrics in a log without a controller: the plant's.
#: The samples of a physics log's bound figures: its frames, at the rate SITL steps them.
PHYSICS_SAMPLES = "the physics' frames (as SITL asked for them)"
_PLANT_KEYS = ("uav", "peak_roll_rad", "peak_pitch_rad", "peak_thrust_n", "peak_u2", "peak_u3",
               "peak_u4", "speed", "roll_pitch_rate", "commands")


def _json_number(value: object) -> object:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if hasattr(value, "item"):
        return value.item()  # type: ignore[union-attr]
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")


# ------------------------------------------------------------------------------------ plot
def cmd_plot(args: argparse.Namespace) -> int:
    """``sil plot``."""
    from sil.logs.plots import plot_flight

    summary = _summary(args.log, "sil plot")
    if not summary.controlled:
        print(f"warning: {args.log} has no controller (no uav/<i>/diag channels): its tracking, "
              "formation and command figures show none", file=sys.stderr)
    out = args.out if args.out is not None else Path("logs") / f"{args.log.stem}-plots"
    try:
        with working("sil plot", f"drawing the figures into {out}"):
            paths = plot_flight(summary, out)
    except OSError as exc:
        _usage(f"cannot write the figures into {out}: {exc.strerror or exc}")
    for path in paths:
        print(path)
    print(f"sil plot: wrote {len(paths)} figures into {out}", file=sys.stderr)
    return 0


# --------------------------------------------------------------------------------- compare
def cmd_compare(args: argparse.Namespace) -> int:
    """``sil compare``."""
    from sil.logs.info import run_metrics

    # Every log read before any warning: a refusal of one stays the only line.
    summaries = [_summary(path, "sil compare", warn=False) for path in args.logs]
    for summary in summaries:
        if not summary.controlled:
            _usage(f"{summary.log.path} has no controller (no uav/<i>/diag channels): nothing "
                   "to compare; sil info shows what it holds")
    for summary in summaries:
        _warn(summary.log)
    rows = []
    for summary in summaries:
        with working("sil compare", f"isolating the impulses of {summary.log.path} (flying it "
                                    "again without each)"):
            rows.append(run_metrics(summary, isolate=not args.no_isolate))
    if args.plot is not None:
        from sil.logs.plots import plot_comparison

        labels = comparison_labels(rows)
        try:
            with working("sil compare", f"drawing the figures into {args.plot}"):
                paths = plot_comparison(list(zip(labels, summaries, strict=True)), args.plot)
        except OSError as exc:
            _usage(f"cannot write the figures into {args.plot}: {exc.strerror or exc}")
    if args.json:
        print(json.dumps(rows, default=_json_number))
    else:
        print_comparison(rows, per_uav=args.per_uav)
    if args.plot is not None:
        for path in paths:
            print(path)
        print(f"sil compare: wrote {len(paths)} figures into {args.plot}", file=sys.stderr)
    return 0
