"""``sil replay``, ``sil info``, ``sil plot`` and ``sil compare``: working with flight logs.

A log that cannot be read (missing, corrupt, not from formation-sil) is a usage error: one line
on stderr, exit status 2.  A truncated log is read up to its last complete chunk, with a warning.
"""

from __future__ import annotations

import argparse
import json
import math
import signal
import sys
import threading
from collections.abc import Callable
from pathlib import Path
from typing import Any

from sil.logs.reader import LogContents, LogError, read_log
from sil.logs.report import format_number

__all__ = ["add_log_commands", "cmd_compare", "cmd_info", "cmd_plot", "cmd_replay"]


def add_log_commands(sub: Any, positive_float: Callable[[str], float]) -> None:
    """Register the log sub-commands on ``sil``'s sub-parser action."""
    replay = sub.add_parser(
        "replay", help="publish a recorded flight back onto Zenoh, or --verify its commands"
    )
    replay.add_argument("log", type=Path, help="the MCAP flight log")
    replay.add_argument("--verify", action="store_true",
                        help="re-run the controllers on the recorded states; every recorded "
                             "SET_ATTITUDE_TARGET must be reproduced bit for bit")
    pace = replay.add_mutually_exclusive_group()
    pace.add_argument("--speed", type=positive_float, default=1.0,
                      help="simulated seconds per wall-clock second (default: %(default)s)")
    pace.add_argument("--fast", action="store_true", help="publish as fast as possible")
    replay.add_argument("--topics", action="append", default=[], metavar="GLOB",
                        help="replay only these raw topics, e.g. 'uav/1/*' (repeatable)")
    where = replay.add_mutually_exclusive_group()
    where.add_argument("--listen", default=None,
                       help="Zenoh endpoint to listen on (default: tcp/127.0.0.1:7447)")
    where.add_argument("--connect", default=None, help="Zenoh endpoint to connect to instead")
    replay.add_argument("--run-id", default=None, help="publish under this run id")
    replay.add_argument("--wait", type=positive_float, default=10.0, metavar="S",
                        help="seconds to wait for a subscriber before playing (default: 10)")
    replay.add_argument("--zenoh-config", type=Path, default=None, help="Zenoh JSON5 config")
    from sil.cli.run import add_gcs_arguments

    add_gcs_arguments(replay, positive_float)

    info = sub.add_parser("info", help="what a flight log holds: run, channels, faults, metrics")
    info.add_argument("log", type=Path, help="the MCAP flight log")
    info.add_argument("--json", action="store_true", help="print one JSON object instead")

    plot = sub.add_parser("plot", help="PNG figures of a flight log (trajectories, tracking ...)")
    plot.add_argument("log", type=Path, help="the MCAP flight log")
    plot.add_argument("--out", type=Path, default=None,
                      help="directory for the figures (default: logs/<log name>-plots)")

    compare = sub.add_parser("compare", help="one metrics table for several flight logs")
    compare.add_argument("logs", type=Path, nargs="+", help="MCAP flight logs")
    compare.add_argument("--plot", type=Path, default=None, metavar="DIR",
                         help="also write overlaid figures into DIR")
    compare.add_argument("--json", action="store_true", help="print JSON instead")


def _open(path: Path) -> LogContents:
    log = read_log(path)
    for warning in log.warnings:
        print(f"warning: {warning}", file=sys.stderr)
    return log


def _usage(message: str) -> None:
    from sil.cli.run import UsageError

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
    from sil.logs.replay import Replayer
    from sil.run.transport import TransportError, open_session

    if args.run_id is not None:
        from sil.run.transport import RUN_ID_PATTERN

        if not RUN_ID_PATTERN.match(args.run_id):
            _usage(f"run id {args.run_id!r} must be 1-64 letters, digits, '_' or '-'")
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
    stop = threading.Event()
    previous = {sig: signal.signal(sig, lambda *_: stop.set())
                for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        replayer = Replayer(log, session, args.run_id, args.topics,
                            None if args.fast else args.speed)
        print(f"sil replay: {log.path} as run {replayer.spec.run_id}, {where}", file=sys.stderr,
              flush=True)
        from sil.cli.run import open_gcs_bridge

        gcs = open_gcs_bridge(args, replayer.spec)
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
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        session.close()
    state = "interrupted" if stats.interrupted else "done"
    print(f"sil replay: {state}: {stats.messages} messages in {stats.bundles} bundles over "
          f"{stats.ticks} ticks, up to t = {stats.last_time_s:.2f} s")
    return 130 if stats.interrupted else 0


# ------------------------------------------------------------------------------------ info
def cmd_info(args: argparse.Namespace) -> int:
    """``sil info``."""
    summary = _summary(args.log)
    info = _info_dict(summary)
    if args.json:
        print(json.dumps(info, default=_json_number))
        return 0
    _print_info(summary, info)
    return 0


def _summary(path: Path) -> Any:
    from sil.logs.info import summarize_log

    try:
        summary = summarize_log(path)
    except LogError as exc:
        _usage(str(exc))
    for warning in summary.log.warnings:
        print(f"warning: {warning}", file=sys.stderr)
    return summary


def _info_dict(summary: Any) -> dict[str, Any]:
    log, spec = summary.log, summary.spec
    return {
        "log": str(log.path),
        "truncated": log.truncated,
        "run_id": spec.run_id,
        "scenario": summary.flight.scenario.name,
        "controller": spec.controller,
        "tuning": spec.tuning,
        "solver": spec.solver,
        "uavs": spec.n_uavs,
        "duration_s": summary.duration_s,
        "completed": summary.flight.completed,
        "stop_reason": summary.flight.stop_reason,
        "realtime_factor": spec.realtime_factor,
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
        "uavs_metrics": summary.uav_metrics(),
    }


def _json_number(value: object) -> object:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if hasattr(value, "item"):
        return value.item()  # type: ignore[union-attr]
    raise TypeError(f"not JSON serialisable: {type(value).__name__}")


def _print_info(summary: Any, info: dict[str, Any]) -> None:
    from rich.table import Table

    from sil.logs.report import make_console

    console = make_console()
    state = "completed" if info["completed"] else f"stopped: {info['stop_reason']}"
    console.print(
        f"[bold]{info['log']}[/]{'  (truncated)' if info['truncated'] else ''}\n"
        f"run {info['run_id']} · {info['scenario']} · {info['controller']} · tuning "
        f"{info['tuning']} · solver {info['solver']} · {info['uavs']} UAVs · "
        f"{info['duration_s']:.2f} s · "
        + ("lockstep" if info["realtime_factor"] is None
           else f"realtime x{info['realtime_factor']:g}")
        + f" · {state}\ncommand: {info['command_line']}\ngit {info['git_revision']}"
    )
    versions = info["versions"]
    console.print("versions: " + ", ".join(f"{k} {v}" for k, v in sorted(versions.items())))
    channels = Table(title="channels")
    for column in ("topic", "schema", "encoding", "messages"):
        channels.add_column(column, justify="right" if column == "messages" else "left")
    for c in info["channels"]:
        channels.add_row(c["topic"], c["schema"], c["encoding"], str(c["count"]))
    console.print(channels)
    if info["faults"]:
        console.print("[bold]faults recorded:[/]")
        for f in info["faults"]:
            who = f"UAV {f['uav']}: " if f["uav"] else ""
            console.print(f"  t = {f['time_s']:.2f} s  {f['kind']}  {who}{f['text']}")
    else:
        console.print("faults recorded: none")
    lim = summary.flight.scenario.limits
    table = Table(title="metrics per UAV")
    for column in (
        "UAV", "track RMS m", "formation RMS m", "max |roll|/|pitch| rad",
        f"max U1 N (<={lim.thrust_max_n:g})", f"max |U2|,|U3| (<={lim.roll_pitch_input_max:g})",
        f"max |U4| (<={lim.yaw_input_max:g})", "TS QP infeasible", "solve mean us",
        "solve p99 us",
    ):
        table.add_column(column, justify="right")
    for row in info["uavs_metrics"]:
        table.add_row(
            str(row["uav"]), format_number(row["rms_tracking_m"], ".3f"),
            format_number(row["rms_formation_m"], ".3f"),
            f"{row['peak_roll_rad']:.3f} / {row['peak_pitch_rad']:.3f}",
            f"{row['peak_thrust_n']:.2f}", f"{max(row['peak_u2'], row['peak_u3']):.3f}",
            f"{row['peak_u4']:.4f}", str(row["qp_failures"]),
            format_number(row["mean_solve_us"], ".0f"), format_number(row["p99_solve_us"], ".0f"),
        )
    console.print(table)


# ------------------------------------------------------------------------------------ plot
def cmd_plot(args: argparse.Namespace) -> int:
    """``sil plot``."""
    from sil.logs.plots import plot_flight

    summary = _summary(args.log)
    out = args.out if args.out is not None else Path("logs") / f"{args.log.stem}-plots"
    try:
        paths = plot_flight(summary, out)
    except OSError as exc:
        _usage(f"cannot write the figures into {out}: {exc.strerror or exc}")
    for path in paths:
        print(path)
    return 0


# --------------------------------------------------------------------------------- compare
def cmd_compare(args: argparse.Namespace) -> int:
    """``sil compare``."""
    from sil.logs.info import run_metrics

    summaries = [_summary(path) for path in args.logs]
    rows = [run_metrics(s) for s in summaries]
    if args.plot is not None:
        from sil.logs.plots import plot_comparison

        labels = _labels(rows)
        try:
            paths = plot_comparison(list(zip(labels, summaries, strict=True)), args.plot)
        except OSError as exc:
            _usage(f"cannot write the figures into {args.plot}: {exc.strerror or exc}")
    if args.json:
        print(json.dumps(rows, default=_json_number))
    else:
        _print_comparison(rows)
    if args.plot is not None:
        for path in paths:
            print(path)
    return 0


def _labels(rows: list[dict[str, Any]]) -> list[str]:
    labels = [f"{r['controller'].upper()} ({Path(r['log']).stem})" for r in rows]
    plain = [r["controller"].upper() for r in rows]
    return plain if len(set(plain)) == len(plain) else labels


def _print_comparison(rows: list[dict[str, Any]]) -> None:
    from rich.table import Table

    from sil.logs.report import make_console

    labels = _labels(rows)
    table = Table(title="comparison (formation: RMS over UAVs; peaks: max over UAVs)")
    table.add_column("metric")
    for label in labels:
        table.add_column(label, justify="right")

    def add(name: str, fmt: Callable[[dict[str, Any]], str]) -> None:
        table.add_row(name, *(fmt(r) for r in rows))

    add("scenario / UAVs", lambda r: f"{r['scenario']} / {r['uavs']}")
    add("tuning", lambda r: r["tuning"])
    add("flown s", lambda r: f"{r['duration_s']:.2f}" + ("" if r["completed"] else " (stopped)"))
    add("tracking RMS m", lambda r: f"{r['rms_tracking_m']:.3f}")
    add("tracking max m", lambda r: f"{r['max_tracking_m']:.3f}")
    add("formation RMS m", lambda r: f"{r['rms_formation_m']:.4f}")
    impulses = max((len(r["settling"]) for r in rows), default=0)
    for k in range(impulses):
        def settle(r: dict[str, Any], k: int = k) -> str:
            if k >= len(r["settling"]):
                return "-"
            s = r["settling"][k]
            time_s = s["settling_time_s"]
            return (f"{time_s:.2f}" if time_s is not None else "not settled") + \
                f" (peak {s['peak_error_m']:.2f} m)"
        start = next(r["settling"][k]["impulse_s"] for r in rows if k < len(r["settling"]))
        table.add_row(f"settling after impulse at {start:g} s", *(settle(r) for r in rows))
    add("peak tilt rad", lambda r: f"{r['peak_tilt_rad']:.3f}")
    add("peak U1 N", lambda r: f"{r['peak_thrust_n']:.2f}")
    add("peak |U2|,|U3|", lambda r: f"{r['peak_torque']:.3f}")
    add("effort: RMS U1 - mg N", lambda r: f"{r['rms_thrust_effort_n']:.3f}")
    add("effort: RMS tilt command rad", lambda r: f"{r['rms_tilt_command_rad']:.3f}")
    add("TS QP infeasible ticks", lambda r: str(r["qp_failures"]))
    add("solve mean / p99 us", lambda r: f"{r['mean_solve_us']:.0f} / {r['p99_solve_us']:.0f}")
    add("faults", lambda r: str(r["faults"]))
    make_console().print(table)
