"""A MAVLink 2 byte stream over TCP that survives its peer: reconnects, drops and counts garbage.

:class:`MavlinkStream` is either end of a link — ``tcpin:HOST:PORT`` (listen, one peer at a
time, as an autopilot SITL's serial port) or ``tcp:HOST:PORT`` (connect, and reconnect when the
peer comes back).  A listening end is never held hostage: a new connection takes the port from
a peer that has sent no valid MAVLink message for :data:`IDLE_PEER_S` (an idle or
garbage-only client, as ArduPilot SITL's serial port takes a new connection), and is refused
(closed, counted) while the current peer is talking.  Incoming bytes go through pymavlink's
parser in robust mode: garbage, bad CRCs and unknown messages are dropped and counted
(:attr:`MavlinkStream.drops`), never raised.
"""

from __future__ import annotations

import contextlib
import errno
import select
import socket
import threading
import time
from collections import Counter
from typing import Any

from pymavlink.dialects.v20 import common as mavlink2

__all__ = ["IDLE_PEER_S", "LinkError", "MavlinkStream", "parse_endpoint"]

_RECONNECT_S = 0.5
#: A listening end's peer silent (no valid message) this long gives way to a new connection.
IDLE_PEER_S = 2.0


class LinkError(ValueError):
    """An endpoint that cannot be used."""


def parse_endpoint(endpoint: str, kinds: tuple[str, ...] = ("tcp", "tcpin")
                   ) -> tuple[str, str, int]:
    """``(kind, host, port)`` of a pymavlink-style ``KIND:HOST:PORT`` endpoint.

    Raises
    ------
    LinkError
        Another kind, a malformed port, or a host name that does not resolve (one line).
    """
    parts = endpoint.split(":")
    if len(parts) != 3 or parts[0] not in kinds or not parts[2].isdigit():
        expected = " or ".join(f"{kind}:HOST:PORT" for kind in kinds)
        raise LinkError(f"MAVLink endpoint {endpoint!r}: expected {expected}")
    port = int(parts[2])
    if not 0 < port < 65536:
        raise LinkError(f"MAVLink endpoint {endpoint!r}: bad port {port}")
    try:
        socket.getaddrinfo(parts[1], port)
    except OSError as exc:
        raise LinkError(f"MAVLink endpoint {endpoint!r}: unknown host {parts[1]!r} "
                        f"({exc.strerror or exc})") from None
    return parts[0], parts[1], port


class MavlinkStream:
    """One end of a MAVLink 2 link over TCP.

    Parameters
    ----------
    endpoint : str
        ``tcpin:HOST:PORT`` to listen, ``tcp:HOST:PORT`` to connect.
    source_system, source_component : int
        Who this end is (used by :meth:`send`).

    Attributes
    ----------
    drops : Counter
        Dropped input by reason: ``bad_data`` (garbage, bad CRC), ...  Callers add their own
        reasons (``other_system``, ``nan``, ``bad_quaternion`` ...).
    connects : int
        Peers connected so far (a reconnect counts again).
    """

    def __init__(self, endpoint: str, source_system: int, source_component: int) -> None:
        self.kind, self.host, self.port = parse_endpoint(endpoint)
        self.endpoint = endpoint
        self.mav = mavlink2.MAVLink(None, srcSystem=source_system, srcComponent=source_component)
        self._parser = self._new_parser()
        self.drops: Counter[str] = Counter()
        self.connects = 0
        self._lock = threading.Lock()
        self._peer: socket.socket | None = None
        self._last_valid = 0.0  # when the peer last sent a valid message (monotonic)
        self._listen: socket.socket | None = None
        self._next_attempt = 0.0
        if self.kind == "tcpin":
            sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            try:
                sock.bind((self.host, self.port))
            except OSError as exc:
                sock.close()
                raise LinkError(f"cannot listen on {endpoint}: {exc.strerror or exc}") from None
            sock.listen(1)
            sock.setblocking(False)
            self._listen = sock

    @staticmethod
    def _new_parser() -> Any:
        parser = mavlink2.MAVLink(None)
        parser.robust_parsing = True
        return parser

    @property
    def connected(self) -> bool:
        """Whether a peer is attached now."""
        return self._peer is not None

    def _attach(self) -> None:
        now = time.monotonic()
        if self._peer is not None or now < self._next_attempt:
            return
        try:
            if self._listen is not None:
                peer, _ = self._listen.accept()
            else:
                self._next_attempt = now + _RECONNECT_S
                peer = socket.create_connection((self.host, self.port), timeout=0.5)
        except (BlockingIOError, OSError):
            return
        self._take(peer)

    def _take(self, peer: socket.socket) -> None:
        peer.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        peer.setblocking(False)
        self._peer = peer
        self._parser = self._new_parser()  # a new peer starts a new byte stream
        self._last_valid = time.monotonic()  # a newcomer has IDLE_PEER_S to say something
        self.connects += 1

    def _challenge(self) -> None:
        """A connection waiting on the listening socket while a peer is attached: it replaces
        a peer idle for IDLE_PEER_S, or is refused."""
        if self._listen is None or self._peer is None:
            return
        try:
            ready, _, _ = select.select([self._listen], [], [], 0.0)
            if not ready:
                return
            newcomer, _ = self._listen.accept()
        except (BlockingIOError, OSError, ValueError):
            return
        if time.monotonic() - self._last_valid < IDLE_PEER_S:
            self.drops["connection_refused"] += 1
            with contextlib.suppress(OSError):
                newcomer.close()
            return
        self.drops["idle_peer_replaced"] += 1
        with contextlib.suppress(OSError):
            self._peer.close()
        self._take(newcomer)

    def _detach(self) -> None:
        if self._peer is not None:
            with contextlib.suppress(OSError):
                self._peer.close()
        self._peer = None
        self._next_attempt = time.monotonic() + (0.0 if self._listen is not None else _RECONNECT_S)

    def poll(self, timeout_s: float = 0.05) -> list[Any]:
        """Messages received within ``timeout_s`` (empty when none or no peer)."""
        with self._lock:
            self._attach()
            self._challenge()
            peer = self._peer
        if peer is None:
            if self._listen is not None:
                select.select([self._listen], [], [], timeout_s)
            else:
                time.sleep(timeout_s)
            return []
        try:
            ready, _, _ = select.select([peer], [], [], timeout_s)
        except (OSError, ValueError):
            with self._lock:
                self._detach()
            return []
        if not ready:
            return []
        try:
            data = peer.recv(65536)
        except BlockingIOError:
            return []
        except OSError:
            data = b""
        if not data:  # the peer closed: wait for (or reconnect to) the next one
            with self._lock:
                if self._peer is peer:
                    self._detach()
            return []
        try:
            messages = self._parser.parse_buffer(data) or []
        except Exception:  # pymavlink can still raise on pathological input
            self.drops["bad_data"] += 1
            self._parser = self._new_parser()
            return []
        out = []
        for message in messages:
            if message.get_type() == "BAD_DATA":
                self.drops["bad_data"] += 1
            else:
                out.append(message)
        if out:
            self._last_valid = time.monotonic()
        return out

    def write(self, data: bytes) -> bool:
        """Send bytes to the peer; False when there is none (or it just went away)."""
        with self._lock:
            self._attach()
            peer = self._peer
            if peer is None:
                return False
            try:
                peer.sendall(data)
            except BlockingIOError:
                self.drops["send_buffer_full"] += 1
                return False
            except OSError as exc:
                if exc.errno not in (errno.EAGAIN,):
                    self._detach()
                return False
        return True

    def send(self, message: Any) -> bool:
        """Pack ``message`` with this end's ids and send it."""
        with self._lock:
            data = message.pack(self.mav)
        return self.write(data)

    def close(self) -> None:
        """Close the peer connection and the listening socket."""
        with self._lock:
            self._detach()
            if self._listen is not None:
                with contextlib.suppress(OSError):
                    self._listen.close()
                self._listen = None
