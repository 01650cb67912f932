"""What a view builder is: a raw payload in, derived messages (topic, schema, bytes) out.

A flight log holds each message that crossed Zenoh as it came (its raw channel) and, beside it,
*views* of it that a tool such as Foxglove draws directly.  Each view is built by one small
object, a :class:`ViewBuilder`; :class:`sil.logs.recording.FlightRecorder` hands it every raw
message of the kinds it reads and writes what it returns, in order, with the raw message's log
time.  A builder keeps whatever state it needs between messages (trails, incomplete ticks, a
decoder) and nothing else: it never touches the file.
"""

from __future__ import annotations

import json
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from functools import cached_property
from typing import Any, ClassVar, Protocol

from mcap_protobuf.schema import build_file_descriptor_set

__all__ = [
    "NS",
    "DerivedMessage",
    "Schema",
    "ViewBuilder",
    "json_bytes",
    "json_schema",
    "protobuf_schema",
    "stamp",
]

#: Nanoseconds per second.
NS = 1_000_000_000


@dataclass(frozen=True, eq=False)
class Schema:
    """The schema of a channel, as an MCAP schema record holds it.

    Attributes
    ----------
    name : str
        The schema's name, e.g. ``"foxglove.SceneUpdate"`` or ``"sil.VehicleState"``.
    encoding : str
        The MCAP schema encoding, ``"protobuf"`` or ``"jsonschema"``.
    message_encoding : str
        The encoding of the channel's messages, ``"protobuf"`` or ``"json"``.
    """

    name: str
    encoding: str
    message_encoding: str
    _build: Callable[[], bytes] = field(repr=False)

    @cached_property
    def data(self) -> bytes:
        """The schema record's data (built once, when the first channel of it is written)."""
        return self._build()


def protobuf_schema(cls: Any) -> Schema:
    """The schema of the protobuf message class ``cls`` (named by its full name)."""
    return Schema(
        cls.DESCRIPTOR.full_name, "protobuf", "protobuf",
        lambda: build_file_descriptor_set(cls).SerializeToString(),
    )


def json_schema(document: Mapping[str, Any]) -> Schema:
    """The schema of a JSON channel: the JSON-schema ``document``, named by its ``title``."""
    return Schema(document["title"], "jsonschema", "json", lambda: json_bytes(document))


#: ``json.dumps(obj, sort_keys=True, separators=(",", ":"), allow_nan=False)``, the encoder made
#: once (``dumps`` with options makes one per call: a third of its cost on a view's message).
_ENCODE = json.JSONEncoder(
    sort_keys=True, separators=(",", ":"), allow_nan=False, check_circular=False
).encode


def json_bytes(obj: Mapping[str, Any]) -> bytes:
    """``obj`` as compact JSON with sorted keys (no NaN: see :mod:`sil.logs.views.json_values`)."""
    return _ENCODE(obj).encode()


def stamp(target: Any, log_time_ns: int) -> None:
    """Set the ``google.protobuf.Timestamp`` ``target`` to ``log_time_ns``."""
    target.seconds, target.nanos = divmod(log_time_ns, NS)


#: One message of a view: ``(topic, schema, data)``, its channel topic, its schema and its
#: serialised bytes (a plain tuple: a view makes about ten a tick, a named one costs 1 µs more).
DerivedMessage = tuple[str, Schema, bytes]


class ViewBuilder(Protocol):
    """Turns raw messages of some kinds into the messages of a derived view.

    Attributes
    ----------
    kinds : tuple of str
        The raw kinds it reads: the leaf of ``uav/<i>/<leaf>`` (``"state"``, ``"diag"``,
        ``"attitude_target"``, ...) or the whole topic (``"clock"``, ``"event"``).
    """

    kinds: ClassVar[tuple[str, ...]]

    def derive(self, kind: str, uav: int, log_time_ns: int, message: Any) -> list[DerivedMessage]:
        """The view's messages for one raw message (often none).

        Parameters
        ----------
        kind : str
            The raw message's kind, one of :attr:`kinds`.
        uav : int
            The UAV of its topic (1..N), 0 for ``clock`` and ``event``.
        log_time_ns : int
            Its log time (simulation time [ns]): the time stamp of what is returned.
        message : protobuf message
            The parsed payload (a :mod:`sil.wire.messages` type).

        Returns
        -------
        list of DerivedMessage
            To be written in this order, at ``log_time_ns``.
        """
        ...
