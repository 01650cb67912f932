"""Who may say what in a run: HMAC-SHA256 tags on commands, states and controller reports.

A run's Zenoh traffic is readable by any peer that reaches the world (ACLs narrow who that is:
``docs/remote-controllers.md``).  So no secret travels on it except in the private reply of a
grant (a Zenoh query's answer goes to the querier only), and every message that is acted upon or
logged carries a tag that proves who sent it without revealing the key, as DDS-Security's
message authentication codes do.  The world makes every key (32 random bytes) at start-up:

=====================  ===================================================================
key                    held by, and what it tags
=====================  ===================================================================
command key ``K_i``    UAV *i*'s controller (its claim) and the world; the controller's
                       bundles, for the world, which flies only commands whose tag checks
report key ``P_i``     UAV *i*'s controller, ``P_i = HMAC(R, "report" || i)``; the same
                       bundles, for the recorder and observers (who must not be able to
                       forge commands: they hold ``R``, never ``K_i``)
world key ``W``        the world; every controller, the recorder and each expected
                       observer (``sil gcs``); the world's bundles (clock, states, events)
report secret ``R``    the world; the recorder and expected observers (to check ``P_i``)
=====================  ===================================================================

A tag is ``HMAC-SHA256(key, kind || run || uav || tick || sequence || payload)`` truncated to
16 bytes (128 bits, RFC 2104's guidance keeps at least half the hash): the run id, the UAV, the
tick and the sender's sequence number are bound in, so a tag is not valid for another run,
vehicle, tick or place in its sender's stream.  It travels in the Zenoh attachment after the
tick and the sequence (:func:`sil.wire.transport.pack_header`).  That a bundle is authentic
is the first of a receiver's checks; what its sender may say in it, whether it is new, and
what is missing are :mod:`sil.wire.admission`'s.  A message whose tag
does not check is dropped and counted; one event per burst (:class:`RejectionCounter`).

``sil run`` opens no claim at all: its world writes each of its own processes' grant (the
reply a claim would get) into a file of its own, ``0600`` in a ``0700`` directory made by
``sil run`` (:func:`write_grant`), which the process reads and deletes as it starts
(:func:`take_grant`); every UAV and role is then taken before anyone on the network could ask.

A symmetric key lets its holders forge what it checks: the recorder and observers could forge
states (not commands).  That they cannot *publish* is the ACL's job, not this module's.
"""

from __future__ import annotations

import hmac
import json
import os
import stat
import struct
import threading
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field
from pathlib import Path

import zenoh

from sil.wire.transport import Keys

__all__ = [
    "KEY_SIZE",
    "TAG_SIZE",
    "ControllerGrant",
    "GrantError",
    "ObserverGrant",
    "RejectionCounter",
    "new_key",
    "report_key",
    "tag",
    "take_grant",
    "verify",
    "write_grant",
]

#: A grant file is a few hundred bytes; anything larger is not one.
_GRANT_FILE_MAX = 1 << 20

KEY_SIZE = 32
TAG_SIZE = 16
_KINDS = {"command": b"C", "report": b"R", "state": b"S"}
_HEADER = struct.Struct("<HQQ")  # uav, tick, sequence
_REPORT = struct.Struct("<HQ")


class GrantError(ValueError):
    """A grant's reply that is not one (missing or malformed keys)."""


def new_key() -> bytes:
    """32 random bytes from the operating system's CSPRNG."""
    return os.urandom(KEY_SIZE)


def report_key(report_secret: bytes, uav: int) -> bytes:
    """``P_i = HMAC-SHA256(R, "report" || i)``: UAV ``uav``'s report key."""
    return hmac.digest(report_secret, b"report" + _REPORT.pack(uav, 0), "sha256")


def tag(key: bytes, kind: str, run_id: str, uav: int, tick: int, sequence: int,
        payload: bytes) -> bytes:
    """The 16-byte tag of ``payload``, the ``sequence``-th bundle of ``uav`` (0: the world),
    published at ``tick``.

    Parameters
    ----------
    key : bytes
        ``K_i`` (kind "command"), ``P_i`` ("report") or ``W`` ("state").
    kind : {"command", "report", "state"}
    """
    message = (_KINDS[kind] + run_id.encode() + b"\0" + _HEADER.pack(uav, tick, sequence)
               + payload)
    return hmac.digest(key, message, "sha256")[:TAG_SIZE]


def verify(received: bytes, key: bytes | None, kind: str, run_id: str, uav: int, tick: int,
           sequence: int, payload: bytes) -> bool:
    """Whether ``received`` is the tag of ``payload`` under ``key`` (False without a key);
    compared in constant time."""
    if key is None or len(received) != TAG_SIZE:
        return False
    return hmac.compare_digest(received, tag(key, kind, run_id, uav, tick, sequence, payload))


def _key(answer: dict, name: str) -> bytes:
    value = answer.get(name)
    try:
        key = bytes.fromhex(value) if isinstance(value, str) else b""
    except ValueError:
        key = b""
    if len(key) != KEY_SIZE:
        raise GrantError(f"the grant has no valid {name}")
    return key


@dataclass(frozen=True)
class ControllerGrant:
    """What a controller receives with its UAV: ``K_i``, ``P_i`` and ``W``."""

    command_key: bytes
    report_key: bytes
    world_key: bytes

    def to_reply(self) -> dict[str, str]:
        return {"claim": self.command_key.hex(), "report_key": self.report_key.hex(),
                "world_key": self.world_key.hex()}

    @classmethod
    def from_reply(cls, answer: dict) -> ControllerGrant:
        """Raises :class:`GrantError` when a key is missing or not 32 bytes."""
        return cls(_key(answer, "claim"), _key(answer, "report_key"), _key(answer, "world_key"))


@dataclass(frozen=True)
class ObserverGrant:
    """What the recorder (or an expected observer such as ``sil gcs``) receives: ``W``, ``R``."""

    world_key: bytes
    report_secret: bytes

    def to_reply(self) -> dict[str, str]:
        return {"world_key": self.world_key.hex(), "report_secret": self.report_secret.hex()}

    @classmethod
    def from_reply(cls, answer: dict) -> ObserverGrant:
        """Raises :class:`GrantError` when a key is missing or not 32 bytes."""
        return cls(_key(answer, "world_key"), _key(answer, "report_secret"))

    def report_key(self, uav: int) -> bytes:
        """``P_uav``, derived from ``R``."""
        return report_key(self.report_secret, uav)


class ObserverRoles:
    """The grants of a run's recorder and observers: W and R, each role once.

    Parameters
    ----------
    world_key, report_secret : bytes
        ``W`` and ``R``.
    expected : iterable of str, optional
        The observers (``sil gcs``: ``gcs``) the run waits for; others are refused.  None:
        any observer (a replay).
    """

    def __init__(self, world_key: bytes, report_secret: bytes,
                 expected: Iterable[str] | None = None) -> None:
        self._grant = ObserverGrant(world_key, report_secret)
        self._expected = None if expected is None else set(expected)
        self._taken: set[str] = set()
        self._lock = threading.Lock()

    def take(self, role: str) -> dict[str, object]:
        """Take ``role`` for one of the run's own processes (its grant goes to it privately:
        :func:`write_grant`); the reply a claim would get."""
        with self._lock:
            self._taken.add(role)
        return {"granted": True, **self._grant.to_reply()}

    def grant(self, role: str) -> dict[str, object]:
        """The reply to a claim of ``role`` (``recorder`` or ``observer/<name>``)."""
        name = role.removeprefix("observer/")
        with self._lock:
            if role != "recorder" and (not role.startswith("observer/") or (
                    self._expected is not None and name not in self._expected)):
                return {"granted": False, "reason": f"the run expects no observer {name!r}"}
            if role in self._taken:
                return {"granted": False, "reason": f"the {name} role is already taken"}
            self._taken.add(role)
        return {"granted": True, **self._grant.to_reply()}


def parse_reply(payload: bytes) -> dict:
    """A grant's JSON reply as a dict ({} when it is not one)."""
    try:
        answer = json.loads(payload)
    except (ValueError, UnicodeDecodeError):
        return {}
    return answer if isinstance(answer, dict) else {}


@dataclass
class RejectionCounter:
    """Messages dropped for a bad tag, per source: a new burst after ``quiet_s`` without one.

    :meth:`note` says when a rejection starts a burst (the one moment to log an event), so a
    flood of forgeries costs one event per burst, not one per message.
    """

    quiet_s: float = 1.0
    totals: dict[str, int] = field(default_factory=dict)
    _last: dict[str, float] = field(default_factory=dict)

    def note(self, source: str, now_s: float) -> bool:
        """Count one rejection from ``source`` at ``now_s``; True when it starts a burst."""
        self.totals[source] = self.totals.get(source, 0) + 1
        last = self._last.get(source)
        self._last[source] = now_s
        return last is None or now_s - last > self.quiet_s

    def summary(self) -> str:
        """``"UAV 1 commands 12, states 3"``-like text of the totals ("" when none)."""
        return ", ".join(f"{source} {count}" for source, count in sorted(self.totals.items()))




def write_grant(path: Path, grant: Mapping[str, object]) -> None:
    """Write ``grant`` (a claim's reply) to ``path``, a new file readable by this user only.

    Raises
    ------
    GrantError
        ``path`` exists (a symlink included) or cannot be written.
    """
    try:
        fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW, 0o600)
    except OSError as exc:
        raise GrantError(f"cannot write the grant {path}: {exc.strerror}") from None
    with os.fdopen(fd, "w") as handle:
        json.dump(grant, handle)


def take_grant(path: Path) -> dict:
    """The grant in ``path`` (written by :func:`write_grant`), which is then deleted.

    Raises
    ------
    GrantError
        ``path`` is missing, a symlink, not a regular file of this user, readable by others,
        too large, or not a grant.
    """
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK)
    except OSError as exc:
        raise GrantError(f"cannot read the grant {path}: {exc.strerror}") from None
    with os.fdopen(fd, "rb") as handle:
        info = os.fstat(handle.fileno())
        if (not stat.S_ISREG(info.st_mode) or info.st_uid != os.getuid()
                or info.st_mode & 0o077):
            raise GrantError(f"the grant {path} is not a file of this user's alone (0600)")
        data = handle.read(_GRANT_FILE_MAX + 1)
    path.unlink(missing_ok=True)
    answer = parse_reply(data) if len(data) <= _GRANT_FILE_MAX else {}
    if not answer.get("granted"):
        raise GrantError(f"{path} holds no grant")
    return answer


def claim_observer_role(session: zenoh.Session, keys: Keys, role: str) -> ObserverGrant:
    """The world key and report secret of run ``keys`` for ``role`` (``recorder`` or
    ``observer/<name>``), claimed from the world (or a replayer).

    Raises
    ------
    RuntimeError
        The claim is refused (the role is taken, or not expected), or no valid grant comes.
    """
    for reply in session.get(f"{keys.root}/claim/{role}", timeout=10.0):
        if reply.ok is None:
            raise RuntimeError(f"the claim of the {role} role failed")
        answer = parse_reply(bytes(reply.ok.payload))
        if not answer.get("granted"):
            raise RuntimeError(f"the claim of the {role} role was refused: "
                               f"{answer.get('reason')}")
        try:
            return ObserverGrant.from_reply(answer)
        except GrantError as exc:
            raise RuntimeError(f"the claim of the {role} role: {exc}") from None
    raise RuntimeError(f"no answer to the claim of the {role} role: {no_answer(session, keys)}")


def no_answer(session: zenoh.Session, keys: Keys) -> str:
    """Why a claim got no answer: the world does not answer this session at all (not there,
    not reachable), or it does and the Zenoh ACL denies this session the claim."""
    for reply in session.get(f"{keys.root}/info", timeout=3.0):
        if reply.ok is not None:
            return ("the world is there but the claim was not delivered: the Zenoh ACL denies "
                    "this session's claim (check its --zenoh-config: docs/security.md)")
    return f"the world of run {keys.run_id} does not answer: is it there?"


__all__ += ["ObserverRoles", "claim_observer_role", "no_answer", "parse_reply"]
