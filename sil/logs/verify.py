"""``sil replay --verify``: prove that a log's commands follow from its states.

Fresh :class:`~sil.simulation.controller_core.ControllerCore` instances are built from the run's
recorded configuration (the :class:`~sil.wire.runspec.RunSpec` in the log's metadata) and fed the
recorded states, tick after tick; every SET_ATTITUDE_TARGET they produce must equal the recorded
one, byte for byte.  Nothing of the recording machine is needed but the log: no FMU, no Zenoh.

A difference is named by UAV, tick and field: a MAVLink header field (``seq``,
``target_system`` ...), a payload field (``q[2]``, ``thrust`` ...), ``checksum``, or the
``MavlinkFrame`` envelope (``tick``, ``uav``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from bridge.attitude_target import frame_header, payload_values
from sil.logs.reader import LogContents, LogError
from sil.simulation.controller_core import ControllerCore
from sil.wire.admission import incompleteness
from sil.wire.messages import MavlinkFrame
from sil.wire.protocol import decode_state
from sil.wire.runspec import RunSpec

__all__ = ["Difference", "VerifyReport", "frame_difference", "verify_log"]

_MESSAGE = mavlink2.MAVLink_set_attitude_target_message
_HEADER_SIZE = 10  # MAVLink 2: magic, len, incompat, compat, seq, sysid, compid, 3-byte msgid
_HEADER_FIELDS = ("magic", "length", "incompat_flags", "compat_flags", "seq", "sysid", "compid")


@dataclass(frozen=True)
class Difference:
    """The first field in which a reproduced command differs from the recorded one."""

    uav: int
    tick: int
    field: str
    recorded: object
    reproduced: object

    def __str__(self) -> str:
        return (f"UAV {self.uav}, tick {self.tick}, field {self.field}: recorded "
                f"{self.recorded!r}, reproduced {self.reproduced!r}")


@dataclass
class VerifyReport:
    """What :func:`verify_log` checked.

    Attributes
    ----------
    checked : int
        Recorded commands compared with a reproduced one.
    identical : int
        Of those, the byte-identical ones.
    differences : list of Difference
        One per command that differs (in tick order).
    unrecorded : int
        Reproduced commands with no recorded counterpart (a controller that was lost, a log
        cut short).
    ticks : int
        Ticks with a complete set of states.
    missing_ticks : list of int
        Ticks of the run between its first and its last whose states are not all in the log
        (the controllers cannot be re-run past the first: what follows is unchecked).
    """

    checked: int = 0
    identical: int = 0
    differences: list[Difference] = field(default_factory=list)
    unrecorded: int = 0
    ticks: int = 0
    missing_ticks: list[int] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        """Every command checked is identical, there was at least one, and no tick of the run
        is missing from the log."""
        return self.checked > 0 and not self.differences and not self.missing_ticks


def verify_log(
    log: LogContents, progress: Callable[[int, int], None] | None = None
) -> VerifyReport:
    """Re-run the controllers of ``log`` on its recorded states and compare their commands.

    Parameters
    ----------
    log : LogContents
        From :func:`sil.logs.reader.read_log`.
    progress : callable, optional
        Called as ``progress(tick, n_ticks)`` after each tick.

    Raises
    ------
    LogError
        The log lacks the run's configuration or is corrupt part-way.
    """
    try:
        spec = RunSpec.from_json(log.metadata["spec"]["json"])
    except (KeyError, TypeError, ValueError) as exc:
        raise LogError(f"{log.path} has no readable run configuration: {exc}") from None
    if log.metadata.get("run", {}).get("flown_by") == "sil fly":
        raise LogError(f"{log.path} was flown by sil fly on external vehicles: its commands "
                       "follow real-time telemetry through take-off and landing, so only sil "
                       "run logs can be verified")
    n = spec.n_uavs
    scenario, tuning = spec.scenario(), spec.tuning_object()
    states: dict[int, np.ndarray] = {}
    filled: dict[int, int] = {}
    crashed: dict[int, list[bool]] = {}
    recorded: dict[tuple[int, int], bytes] = {}
    topics = [f"uav/{i}/{leaf}" for i in range(1, n + 1) for leaf in ("state", "attitude_target")]
    for message in log.messages(topics):
        uav, leaf = int(message.topic.split("/")[2]), message.topic.rsplit("/", 1)[1]
        if leaf == "state":
            tick, _, _, state, _, down = decode_state(message.data)
            states.setdefault(tick, np.zeros((n, 12)))[uav - 1] = state
            crashed.setdefault(tick, [False] * n)[uav - 1] = down
            filled[tick] = filled.get(tick, 0) + 1
        else:
            tick = int(MavlinkFrame.FromString(message.data).tick)
            recorded[(uav, tick)] = message.data
    cores = [
        ControllerCore(i, n, scenario, tuning, spec.controller, spec.solver)  # type: ignore[arg-type]
        for i in range(1, n + 1)
    ]
    report = VerifyReport()
    complete = sorted(t for t, count in filled.items() if count == n)
    if complete:
        report.missing_ticks = sorted(set(range(0, complete[-1] + 1)) - set(complete))
    for position, tick in enumerate(complete):
        if tick != position:
            break  # a gap: the controllers' internal state cannot be rebuilt beyond it
        now = states[tick]
        for core in cores:
            produced = core.on_state_batch(tick, now, crashed[tick])[-1].payload
            original = recorded.get((core.uav, tick))
            if original is None:
                report.unrecorded += 1
                continue
            report.checked += 1
            if original == produced:
                report.identical += 1
            else:
                report.differences.append(
                    _difference(core.uav, tick, original, produced)
                )
        report.ticks += 1
        if progress is not None:
            progress(tick, len(complete))
    return report


def _difference(uav: int, tick: int, original: bytes, produced: bytes) -> Difference:
    a, b = MavlinkFrame.FromString(original), MavlinkFrame.FromString(produced)
    for name in ("tick", "uav"):
        if getattr(a, name) != getattr(b, name):
            return Difference(uav, tick, name, getattr(a, name), getattr(b, name))
    name, was, now = frame_difference(bytes(a.frame), bytes(b.frame))
    return Difference(uav, tick, name, was, now)


def frame_difference(recorded: bytes, reproduced: bytes) -> tuple[str, object, object]:
    """The first differing field of two SET_ATTITUDE_TARGET frames, as ``(name, a, b)``.

    Header fields first, then the payload fields in wire order, then the checksum; frames
    that cannot be parsed are compared as ``bytes``.
    """
    fields_a, fields_b = _fields(recorded), _fields(reproduced)
    if fields_a is None or fields_b is None:
        return "bytes", recorded.hex(), reproduced.hex()
    for name, value in fields_a.items():
        if fields_b.get(name) != value:
            return name, value, fields_b.get(name)
    return "bytes", recorded.hex(), reproduced.hex()


def _fields(frame: bytes) -> dict[str, object] | None:
    """Header, payload and checksum fields of a MAVLink 2 frame (no CRC check), or ``None``."""
    header = frame_header(frame)
    if header is None:
        return None
    *head, msgid = header
    length = head[1]
    out: dict[str, object] = dict(zip(_HEADER_FIELDS, head, strict=True))
    out["msgid"] = msgid
    if msgid != _MESSAGE.id or len(frame) < _HEADER_SIZE + length + 2:
        return out
    values = payload_values(frame, length)
    index = 0
    for name, count in zip(_MESSAGE.ordered_fieldnames, _MESSAGE.array_lengths, strict=True):
        if count:
            for k in range(count):
                out[f"{name}[{k}]"] = values[index + k]
            index += count
        else:
            out[name] = values[index]
            index += 1
    out["checksum"] = frame[_HEADER_SIZE + length:_HEADER_SIZE + length + 2].hex()
    return out


def describe(report: VerifyReport, path: Path) -> list[str]:
    """The lines ``sil replay --verify`` prints for ``report``."""
    lines = [
        f"{path}: {report.checked} SET_ATTITUDE_TARGET commands checked over {report.ticks} "
        f"ticks: {report.identical} identical, {len(report.differences)} different"
        + (f", {report.unrecorded} reproduced without a recorded one" if report.unrecorded else "")
    ]
    if report.missing_ticks:
        lines.append(f"the log is {incompleteness(report.missing_ticks)}: the commands after "
                     f"tick {report.missing_ticks[0]} could not be checked")
    if report.differences:
        lines.append(f"first difference: {report.differences[0]}")
    elif report.checked == 0:
        lines.append("nothing to verify: the log holds no command with its states")
    return lines


__all__ += ["describe"]
