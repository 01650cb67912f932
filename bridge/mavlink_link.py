"""A MAVLink 2 byte stream over TCP that survives its peers: reconnects, drops and counts garbage.

:class:`MavlinkStream` is either end of a link — ``tcpin:HOST:PORT`` (listen) or
``tcp:HOST:PORT`` (connect, and reconnect when the peer comes back).

A listening end serves up to :data:`MAX_PEERS` connections at once, as an autopilot answers
every ground station on its links (ArduPilot streams to, and takes commands from, all of them;
SITL's one-client serial port let the first client lock every other out).  Each peer gets the
telemetry (:meth:`MavlinkStream.send` with no ``to``) and the answers to its own requests
(``to=`` its number).  When every place is taken, a newcomer replaces the peer that has sent no
valid MAVLink message for the longest, if that is :data:`IDLE_PEER_S` or more (an idle or
garbage-only client, or, with a signing key, one that cannot sign), and never the
:attr:`MavlinkStream.protected` peer; otherwise it is refused (closed, counted).

Incoming bytes go through pymavlink's parser in robust mode: garbage, bad CRCs and unknown
messages are dropped and counted (:attr:`MavlinkStream.drops`), never raised.  With a signing key
(:mod:`bridge.signing`) everything sent is signed and only messages signed with the key, with a
fresh timestamp, are taken; the others are dropped and counted by reason.
"""

from __future__ import annotations

import contextlib
import errno
import select
import socket
import threading
import time
from collections import Counter
from dataclasses import dataclass
from typing import Any

from pymavlink.dialects.v20 import common as mavlink2

from bridge.signing import Signing

__all__ = ["IDLE_PEER_S", "MAX_PEERS", "LinkError", "MavlinkStream", "parse_endpoint"]

_RECONNECT_S = 0.5
#: A listening end's peer silent (no valid message) this long may give way to a new connection.
IDLE_PEER_S = 2.0
#: Connections a listening end serves at once (a pilot, ground stations, a logger).
MAX_PEERS = 4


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


def new_parser() -> Any:
    """A pymavlink parser in robust mode (garbage becomes BAD_DATA, never an exception)."""
    parser = mavlink2.MAVLink(None)
    parser.robust_parsing = True
    return parser


def pack(message: Any, packer: Any, signing: Signing | None = None, link_id: int = 0) -> bytes:
    """``message`` as a frame from ``packer``'s system and component, with its next sequence
    number (pymavlink's ``pack`` alone leaves the sequence at 0), signed when ``signing``."""
    if signing is not None:
        signing.prepare(packer, link_id)
    data = bytes(message.pack(packer))
    packer.seq = (packer.seq + 1) % 256
    return data


@dataclass(eq=False)
class _Peer:
    """One connection: its number (the :attr:`MavlinkStream.connects` it was), its socket, its
    byte stream's parser, the packer of what we send it (its own sequence numbers), and when it
    last sent a valid message (monotonic)."""

    number: int
    sock: socket.socket
    parser: Any
    packer: Any
    last_valid: float


class MavlinkStream:
    """One end of a MAVLink 2 link over TCP.

    Parameters
    ----------
    endpoint : str
        ``tcpin:HOST:PORT`` to listen, ``tcp:HOST:PORT`` to connect.
    source_system, source_component : int
        Who this end is (used by :meth:`send`).
    signing_key : bytes, optional
        A 32-byte MAVLink 2 signing key (:func:`bridge.signing.read_key_file`): everything sent
        is signed, and only messages signed with it are taken.
    max_peers : int
        Connections a listening end serves at once.

    Attributes
    ----------
    drops : Counter
        Dropped input by reason: ``bad_data`` (garbage, bad CRC), ``unsigned``,
        ``bad_signature``, ``stale_timestamp`` (with a key), ``connection_refused``,
        ``idle_peer_replaced``, ...  Callers add their own reasons (``other_system``, ``nan``,
        ``bad_quaternion`` ...).
    connects : int
        Connections taken so far (a reconnect counts again); a peer's number is the count it
        made.
    protected : int or None
        A listening end's peer that a newcomer never replaces (the vehicle's pilot).
    mav : pymavlink MAVLink
        A packer with this end's ids, for callers that pack frames themselves.
    """

    def __init__(self, endpoint: str, source_system: int, source_component: int,
                 signing_key: bytes | None = None, max_peers: int = MAX_PEERS) -> None:
        self.kind, self.host, self.port = parse_endpoint(endpoint)
        self.endpoint = endpoint
        self.source_system, self.source_component = source_system, source_component
        self.mav = self._new_packer()
        self.signing = Signing(signing_key) if signing_key is not None else None
        self.max_peers = max(1, max_peers)
        self.drops: Counter[str] = Counter()
        self.connects = 0
        self.protected: int | None = None
        self._lock = threading.Lock()
        self._peers: list[_Peer] = []
        self._listen: socket.socket | None = None
        self._next_attempt = 0.0
        self._decoder = mavlink2.MAVLink(None)  # frames given to send_frame
        if self.kind == "tcpin":
            sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
            sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            try:
                sock.bind((self.host, self.port))
            except OSError as exc:
                sock.close()
                raise LinkError(f"cannot listen on {endpoint}: {exc.strerror or exc}") from None
            sock.listen(self.max_peers)
            sock.setblocking(False)
            self._listen = sock

    def _new_packer(self) -> Any:
        return mavlink2.MAVLink(None, srcSystem=self.source_system,
                                srcComponent=self.source_component)

    @property
    def connected(self) -> bool:
        """Whether a peer is attached now."""
        return bool(self._peers)

    @property
    def peers(self) -> tuple[int, ...]:
        """The numbers of the peers attached now."""
        return tuple(peer.number for peer in self._peers)

    def is_attached(self, number: int) -> bool:
        """Whether peer ``number`` is still attached (its connection open)."""
        return any(peer.number == number for peer in self._peers)

    # ------------------------------------------------------------------ connections
    def _attach(self) -> None:
        """Take what is waiting: pending connections (listening), or a new connection to the
        peer (connecting) once ``_RECONNECT_S`` has passed.  Under the lock."""
        now = time.monotonic()
        if self._listen is None:
            if self._peers or now < self._next_attempt:
                return
            self._next_attempt = now + _RECONNECT_S
            try:
                sock = socket.create_connection((self.host, self.port), timeout=0.5)
            except OSError:
                return
            if sock.getsockname() == sock.getpeername():
                # TCP's simultaneous open: a retry towards a port in the ephemeral range that
                # nobody listens on yet can be given that very port, and connect to itself,
                # holding the port its vehicle is about to listen on (seen under load).
                sock.close()
                return
            self._take(sock, now)
            return
        while True:
            try:
                sock, _ = self._listen.accept()
            except OSError:  # BlockingIOError: none waiting
                return
            self._admit(sock, now)

    def _admit(self, sock: socket.socket, now: float) -> None:
        """A newcomer on the listening socket: taken while there is room, else in place of the
        longest-silent peer silent for IDLE_PEER_S (never :attr:`protected`), else refused."""
        if len(self._peers) >= self.max_peers:
            idle = [peer for peer in self._peers if peer.number != self.protected
                    and now - peer.last_valid >= IDLE_PEER_S]
            if not idle:
                self.drops["connection_refused"] += 1
                with contextlib.suppress(OSError):
                    sock.close()
                return
            self.drops["idle_peer_replaced"] += 1
            self._drop(min(idle, key=lambda peer: peer.last_valid))
        self._take(sock, now)

    def _take(self, sock: socket.socket, now: float) -> None:
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        sock.setblocking(False)
        self.connects += 1
        # A newcomer has IDLE_PEER_S to say something valid; a new peer, a new byte stream.
        self._peers.append(_Peer(self.connects, sock, new_parser(), self._new_packer(), now))

    def _drop(self, peer: _Peer) -> None:
        """Close ``peer``'s connection (under the lock)."""
        with contextlib.suppress(OSError):
            peer.sock.close()
        if peer in self._peers:
            self._peers.remove(peer)
        if self._listen is None:
            self._next_attempt = time.monotonic() + _RECONNECT_S

    # ------------------------------------------------------------------ input
    def poll_from(self, timeout_s: float = 0.05) -> list[tuple[int, Any]]:
        """``(peer number, message)`` of the messages received within ``timeout_s`` (empty
        when none, or no peer)."""
        with self._lock:
            self._attach()
            peers, listen = list(self._peers), self._listen
        waiting = [peer.sock for peer in peers] + ([listen] if listen is not None else [])
        if not waiting:
            time.sleep(timeout_s)
            return []
        try:
            ready, _, _ = select.select(waiting, [], [], timeout_s)
        except (OSError, ValueError):  # a socket closed meanwhile: dropped at the next read
            ready = [peer.sock for peer in peers if peer.sock.fileno() < 0]
        out = []
        for peer in peers:
            if peer.sock in ready:
                out += [(peer.number, message) for message in self._read(peer)]
        if listen is not None and listen in ready:
            with self._lock:
                self._attach()
        return out

    def poll(self, timeout_s: float = 0.05) -> list[Any]:
        """Messages received within ``timeout_s`` (empty when none, or no peer)."""
        return [message for _, message in self.poll_from(timeout_s)]

    def _read(self, peer: _Peer) -> list[Any]:
        try:
            data = peer.sock.recv(65536)
        except BlockingIOError:
            return []
        except OSError:
            data = b""
        if not data:  # the peer closed: wait for (or reconnect to) the next one
            with self._lock:
                self._drop(peer)
            return []
        try:
            messages = peer.parser.parse_buffer(data) or []
        except Exception:  # pymavlink can still raise on pathological input
            self.drops["bad_data"] += 1
            peer.parser = new_parser()
            return []
        out = []
        for message in messages:
            kind = message.get_type()
            if kind == "BAD_DATA":
                self.drops["bad_data"] += 1
                continue
            if self.signing is not None:
                refused = self.signing.check(message)
                if refused:
                    self.drops[refused] += 1
                    continue
            out.append(message)
            if not kind.startswith("UNKNOWN"):  # an unchecked CRC does not make it valid
                peer.last_valid = time.monotonic()
        return out

    # ------------------------------------------------------------------ output
    def _targets(self, to: int | None) -> list[_Peer]:
        return [peer for peer in self._peers if to is None or peer.number == to]

    def _write(self, peer: _Peer, data: bytes) -> bool:
        """Send ``data`` to ``peer`` (under the lock); False when it could not take it."""
        try:
            peer.sock.sendall(data)
        except BlockingIOError:  # a peer that does not read: it alone loses messages
            self.drops["send_buffer_full"] += 1
            return False
        except OSError as exc:
            if exc.errno != errno.EAGAIN:
                self._drop(peer)
            return False
        return True

    def write(self, data: bytes, to: int | None = None) -> bool:
        """Send bytes as they are to every peer (or peer ``to``); False when none took them."""
        with self._lock:
            self._attach()
            sent = [self._write(peer, data) for peer in self._targets(to)]
        return any(sent)

    def send(self, message: Any, to: int | None = None) -> bool:
        """Pack ``message`` with this end's ids (signed, with a key) and send it to every peer
        (or peer ``to``); False when none took it."""
        with self._lock:
            self._attach()
            sent = [self._write(peer, pack(message, peer.packer, self.signing))
                    for peer in self._targets(to)]
        return any(sent)

    def send_frame(self, frame: bytes, to: int | None = None) -> bool:
        """Send a frame packed elsewhere (a controller's SET_ATTITUDE_TARGET): as it is, or,
        with a key, packed again from this end and signed.  False when it is not a frame, or
        no peer took it."""
        if self.signing is None:
            return self.write(frame, to)
        try:
            message = self._decoder.decode(bytearray(frame))
        except Exception:  # pymavlink raises MAVError and struct errors on bad frames
            self.drops["bad_frame_to_send"] += 1
            return False
        return self.send(message, to)

    def close(self) -> None:
        """Close every peer connection and the listening socket."""
        with self._lock:
            for peer in list(self._peers):
                self._drop(peer)
            if self._listen is not None:
                with contextlib.suppress(OSError):
                    self._listen.close()
                self._listen = None
