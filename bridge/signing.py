"""MAVLink 2 message signing, as ArduPilot and pymavlink speak it (the MAVLink signing protocol).

A signed MAVLink 2 frame carries 13 more bytes: a link id, a 48-bit timestamp (10 µs since
2015-01-01 UTC, increasing on each link) and the first 6 bytes of SHA-256(key + frame + link id +
timestamp).  With a key, an end (:class:`Signing`) signs everything it sends and accepts only
frames signed with that key whose timestamp is fresh:

- ``unsigned``: no signature (MAVLink 1 frames cannot carry one).  ArduPilot accepts unsigned
  RADIO_STATUS from a telemetry radio and anything on its USB port; our links have neither, so
  nothing unsigned is taken;
- ``bad_signature``: signed with another key (or altered on the way);
- ``stale_timestamp``: not newer than the last frame of its stream (link id, system,
  component), a replay; or, from a stream not heard before, more than a minute older than this
  end's clock (a recording played back).

The order is the MAVLink C library's (``mavlink_signature_check``, used by ArduPilot): the
signature first, then the timestamp, so a forger cannot move a stream's timestamp (pymavlink's
own check takes the timestamp first).  This end's clock is the wall clock, moved forward by every
timestamp accepted and every frame sent (ArduPilot sets it from GPS time).

The key is 32 bytes.  ArduPilot's ground stations make it from a passphrase: MAVProxy's
``signing setup PASSPHRASE`` (and ``signing key PASSPHRASE``) and Mission Planner take
SHA-256(passphrase); :func:`read_key_file` does the same with the passphrase in a file, so the
same words set up an autopilot, a ground station and our processes.
"""

from __future__ import annotations

import argparse
import hashlib
import hmac
import os
import stat
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

__all__ = ["KEY_BYTES", "Signing", "SigningError", "add_signing_key_option", "key_from_passphrase",
           "read_key_file", "signing_key_args", "signing_key_from_args", "timestamp_now"]

#: Bytes of a signing key.
KEY_BYTES = 32
#: 2015-01-01 00:00:00 UTC, the signing timestamps' epoch [s since 1970].
_EPOCH_2015_S = 1420070400
_TICKS_PER_S = 100_000  # timestamps count 10 µs
#: How far behind this end's clock a stream's first timestamp may be (the C library's minute).
_NEW_STREAM_TICKS = 60 * _TICKS_PER_S
_SIGNED_FLAG = 0x01  # MAVLINK_IFLAG_SIGNED
_SIGNATURE_BYTES = 13
_V2_MARKER = 0xFD


class SigningError(ValueError):
    """A key file that cannot be used (one line saying why)."""


def key_from_passphrase(passphrase: str) -> bytes:
    """The 32-byte key of ``passphrase``: SHA-256 of its UTF-8 bytes, as MAVProxy's ``signing
    setup`` and Mission Planner make it."""
    return hashlib.sha256(passphrase.encode("utf-8")).digest()


def read_key_file(path: Path) -> bytes:
    """The signing key whose passphrase is the first line of ``path`` (``--signing-key-file``).

    Raises
    ------
    SigningError
        The file cannot be read, others than its owner may read it (``chmod 600`` it), or its
        first line is empty.
    """
    try:
        mode = path.stat().st_mode
        text = path.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        reason = exc.strerror if isinstance(exc, OSError) and exc.strerror else exc
        raise SigningError(f"signing key file {path}: cannot read it ({reason})") from None
    if os.name == "posix" and mode & (stat.S_IRWXG | stat.S_IRWXO):
        raise SigningError(f"signing key file {path}: others may read it (mode "
                           f"{stat.S_IMODE(mode):o}); chmod 600 it")
    lines = text.splitlines()
    passphrase = lines[0] if lines else ""
    if not passphrase.strip():
        raise SigningError(f"signing key file {path}: its first line (the passphrase) is empty")
    return key_from_passphrase(passphrase)


def add_signing_key_option(parser: argparse.ArgumentParser) -> None:
    """``--signing-key-file FILE`` on a command (``sil world``, ``sil run``, ``sil gcs``,
    ``sil fly``, ``sil pilot``); read it with :func:`signing_key_from_args`."""
    parser.add_argument(
        "--signing-key-file", type=Path, default=None, metavar="FILE",
        help="sign every MAVLink message and take only those signed with this key: the file's "
             "first line is the passphrase (the key is its SHA-256, as MAVProxy's signing "
             "setup makes it); readable by its owner only (default: no signing)")


def signing_key_from_args(args: argparse.Namespace) -> bytes | None:
    """The key of ``--signing-key-file`` (None without it).

    Raises
    ------
    SigningError
        The file cannot be used (:func:`read_key_file`): a usage error, in one line.
    """
    path = getattr(args, "signing_key_file", None)
    return None if path is None else read_key_file(path)


def signing_key_args(args: argparse.Namespace) -> list[str]:
    """``--signing-key-file`` as a child process (``sil pilot``, ``sil gcs``) takes it: the
    file's path, never the key on a command line."""
    path = getattr(args, "signing_key_file", None)
    return [] if path is None else ["--signing-key-file", str(path)]


def timestamp_now(clock: Callable[[], float] = time.time) -> int:
    """The wall clock as a signing timestamp (10 µs since 2015-01-01 UTC)."""
    return max(0, int((clock() - _EPOCH_2015_S) * _TICKS_PER_S))


class Signing:
    """One end's signing: the key, its clock, the timestamps of the streams it accepted.

    Parameters
    ----------
    key : bytes
        32 bytes (:func:`read_key_file`).
    clock : callable, optional
        Wall time [s since 1970] (tests move it).

    Raises
    ------
    ValueError
        A key that is not 32 bytes.
    """

    def __init__(self, key: bytes, clock: Callable[[], float] = time.time) -> None:
        if len(key) != KEY_BYTES:
            raise ValueError(f"a MAVLink signing key is {KEY_BYTES} bytes, got {len(key)}")
        self.key = bytes(key)
        self._clock = clock
        self._timestamp = timestamp_now(clock)
        self._streams: dict[tuple[int, int, int], int] = {}
        self._lock = threading.Lock()

    def _now(self) -> int:
        """This end's clock (under the lock)."""
        self._timestamp = max(self._timestamp, timestamp_now(self._clock))
        return self._timestamp

    def prepare(self, packer: Any, link_id: int = 0) -> None:
        """Make pymavlink's ``packer`` (a ``MAVLink`` object) sign what it packs next with this
        key, on ``link_id``, at this end's clock (call it before every ``pack``)."""
        with self._lock:
            timestamp = self._now() + 1
            self._timestamp = timestamp
        signing = packer.signing
        signing.secret_key, signing.link_id = self.key, link_id & 0xFF
        signing.sign_outgoing, signing.timestamp = True, timestamp

    def check(self, message: Any) -> str:
        """Why a received pymavlink ``message`` is refused (``""``: it is accepted, and its
        stream's timestamp kept): ``unsigned``, ``bad_signature`` or ``stale_timestamp``."""
        frame = bytes(message.get_msgbuf())
        if len(frame) < 12 + _SIGNATURE_BYTES or frame[0] != _V2_MARKER \
                or not frame[2] & _SIGNED_FLAG:
            return "unsigned"
        expected = hashlib.sha256(self.key + frame[:-6]).digest()[:6]
        if not hmac.compare_digest(expected, frame[-6:]):
            return "bad_signature"
        link_id = frame[-_SIGNATURE_BYTES]
        timestamp = int.from_bytes(frame[-12:-6], "little")
        stream = (link_id, frame[5], frame[6])  # link id, system id, component id
        with self._lock:
            last = self._streams.get(stream)
            if last is not None and timestamp <= last:
                return "stale_timestamp"
            if last is None and timestamp + _NEW_STREAM_TICKS < self._now():
                return "stale_timestamp"
            self._streams[stream] = timestamp
            self._timestamp = max(self._timestamp, timestamp)
        return ""
