"""Zenoh sessions and key expressions of a run.

Topology (DESIGN.md section 1): the world is the hub — a peer that *listens* on one TCP endpoint,
by default on loopback — and every other process (controllers, recorder, the ``sil run``
supervisor) is a client that *connects* to it.  Multicast scouting is off, so nothing outside the
run is discovered or reachable.  Key expressions carry the run id, ``sil/<run>/...``, so that
concurrent runs never see each other's traffic.
"""

from __future__ import annotations

import json
import re
import socket
import struct
import threading
from dataclasses import dataclass
from pathlib import Path

import zenoh

__all__ = [
    "RUN_ID_PATTERN",
    "Keys",
    "TransportError",
    "free_loopback_port",
    "open_session",
    "pack_header",
    "unpack_header",
]

RUN_ID_PATTERN = re.compile(r"^[A-Za-z0-9_-]{1,64}$")
_HEADER = struct.Struct("<QQ")  # tick, sequence
_ATTACHMENT_SIZES = (_HEADER.size, _HEADER.size + 16, _HEADER.size + 32)


class TransportError(RuntimeError):
    """A Zenoh session that cannot be opened (busy port, bad endpoint, bad config file)."""


def free_loopback_port() -> int:
    """A TCP port on 127.0.0.1 that is free right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        probe.bind(("127.0.0.1", 0))
        return int(probe.getsockname()[1])


def open_session(
    mode: str,
    listen: list[str] | None = None,
    connect: list[str] | None = None,
    config_file: Path | None = None,
) -> zenoh.Session:
    """Open a Zenoh session with scouting off and explicit endpoints.

    Parameters
    ----------
    mode : {"peer", "client", "router"}
    listen, connect : list of str
        Endpoints such as ``tcp/127.0.0.1:7447``.
    config_file : Path, optional
        A Zenoh JSON5 configuration (TLS, mutual TLS, user-password authentication...) used as the
        base; mode, endpoints and scouting are set on top of it.
    """
    try:
        config = zenoh.Config.from_file(str(config_file)) if config_file else zenoh.Config()
    except Exception as exc:  # zenoh raises ZError
        raise TransportError(f"cannot read Zenoh config {config_file}: {exc}") from None
    try:
        config.insert_json5("mode", json.dumps(mode))
        config.insert_json5("scouting/multicast/enabled", "false")
        config.insert_json5("scouting/gossip/enabled", "false")
        config.insert_json5("listen/endpoints", json.dumps(listen or []))
        if connect:
            config.insert_json5("connect/endpoints", json.dumps(connect))
        if mode == "client" and connect:
            config.insert_json5("connect/timeout_ms", "10000")
            config.insert_json5("connect/exit_on_failure", "true")
        return _open_interruptibly(config)
    except Exception as exc:
        text = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        text = re.sub(r"\s+at /\S+", "", text).strip()  # drop Rust source locations
        where = listen or connect or []
        hint = ""
        if connect and not listen:
            hint = " (unreachable, or its credentials or certificate were refused)"
        raise TransportError(
            f"cannot open a Zenoh {mode} session on {where}: {text}{hint}"
        ) from None


def _open_interruptibly(config: zenoh.Config) -> zenoh.Session:
    """``zenoh.open(config)``, in a thread of its own so that Ctrl-C or SIGTERM reach this one.

    Connecting to an unreachable world blocks inside Zenoh (Rust) for up to the connect timeout,
    where Python runs no signal handler: a process stopped while connecting would exit 10 s
    late.  The wait here is interruptible; an interrupted open is abandoned to its thread (the
    command line then exits at once, :mod:`sil.cli.entry`).
    """
    outcome: list[zenoh.Session | BaseException] = []
    done = threading.Event()

    def open_session_here() -> None:
        try:
            outcome.append(zenoh.open(config))
        except BaseException as exc:  # handed to the caller's thread
            outcome.append(exc)
        finally:
            done.set()

    threading.Thread(target=open_session_here, name="zenoh-open", daemon=True).start()
    while not done.wait(0.05):
        pass
    if isinstance(outcome[0], BaseException):
        raise outcome[0]
    return outcome[0]


def pack_header(tick: int, sequence: int, tags: bytes = b"") -> bytes:
    """Attachment of a run's bundle: its tick, its sender's sequence number and its
    authentication tags (:mod:`sil.wire.authentication`: the world's state tag; a controller's
    command and report tags).  The sequence counts a sender's bundles from 1
    (:mod:`sil.wire.admission`: replays and gaps)."""
    return _HEADER.pack(tick, sequence) + tags


def unpack_header(attachment: bytes | None) -> tuple[int, int, bytes]:
    """``(tick, sequence, tags)`` from an attachment; ``(-1, 0, b"")`` when there is none or
    it is malformed (tags are 0, 1 or 2 tags of 16 bytes).  Checked by length first: a flood
    of garbage costs one comparison per message."""
    if attachment is None or len(attachment) not in _ATTACHMENT_SIZES:
        return -1, 0, b""
    tick, sequence = _HEADER.unpack_from(attachment)
    return int(tick), int(sequence), bytes(attachment[_HEADER.size:])


@dataclass(frozen=True)
class Keys:
    """Key expressions of run ``run_id``."""

    run_id: str

    def __post_init__(self) -> None:
        if not RUN_ID_PATTERN.match(self.run_id):
            raise ValueError(
                f"run id {self.run_id!r} must be 1-64 letters, digits, '_' or '-'"
            )

    @property
    def root(self) -> str:
        """``sil/<run>``."""
        return f"sil/{self.run_id}"

    @property
    def everything(self) -> str:
        """``sil/<run>/**``."""
        return f"{self.root}/**"

    def uav(self, uav: int, leaf: str) -> str:
        """``sil/<run>/uav/<uav>/<leaf>`` (``uav`` is 1-based)."""
        return f"{self.root}/uav/{uav}/{leaf}"

    @property
    def world(self) -> str:
        """The world's bundles: clock, states, inputs and events (:mod:`sil.wire.messages`)."""
        return f"{self.root}/world"

    def controller(self, uav: int) -> str:
        """Controller ``uav``'s bundle of one tick: SET_ATTITUDE_TARGET, diagnostics, timing."""
        return self.uav(uav, "tick")

    @property
    def all_controllers(self) -> str:
        """``sil/<run>/uav/*/tick``."""
        return f"{self.root}/uav/*/tick"

    def claim(self, uav: int) -> str:
        """Queryable through which a controller claims its UAV."""
        return f"{self.root}/claim/{uav}"

    def alive(self, role: str) -> str:
        """Liveliness token of a process (``world``, ``controller/<i>``, ``recorder``)."""
        return f"{self.root}/alive/{role}"

    def relative(self, key: str) -> str:
        """``key`` without the ``sil/<run>/`` prefix (the log's topic)."""
        prefix = self.root + "/"
        return key[len(prefix):] if key.startswith(prefix) else key
