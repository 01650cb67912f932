"""The messages that cross Zenoh (and land in the MCAP log), as protobuf types.

Their schema is ``messages.proto`` beside this module, each field with its own number: read at
import (:mod:`sil.wire.proto_schema`, no ``protoc`` step) into one file descriptor named
``sil/messages.proto``, so the log can embed its schema and Foxglove decodes every channel.

Key expressions, under ``sil/<run>/``:

===========================  ====================  =============================================
key                          type                  sent by
===========================  ====================  =============================================
``states``                   StateBatch            world, each tick: every UAV's VehicleState
``uav/<i>/state``            VehicleState          (in the log: the batch's entries, one channel
                                                   per UAV)
``uav/<i>/attitude_target``  MavlinkFrame          controller i: SET_ATTITUDE_TARGET bytes
``uav/<i>/diag``             ControllerDiagnostics controller i, each tick
``uav/<i>/heartbeat``        Heartbeat             controller i, 1 Hz: MAVLink HEARTBEAT bytes
``uav/<i>/inputs``           VehicleInputs         world, each tick: actuator peaks, failsafe
``uav/<i>/timing``           Timing                controller i (wall clock: not deterministic)
``uav/<i>/motors``           MotorOutputs          the ArduPilot JSON physics, each tick: PWM,
                                                   rotor speeds, FMU inputs, frame counts
``clock``                    Clock                 world, each tick
``event``                    RunEvent              world: faults, failsafe, refusals, the end
===========================  ====================  =============================================

These are the *topics* (and the log's channels).  On the wire they travel in bundles, one Zenoh
message per sender and tick (each message costs far more than its bytes):

===========================  ====================  =============================================
``world``                    Bundle                world: the previous step's ``uav/<i>/inputs``
                                                   and events as one nested bundle (a part of
                                                   topic ``bundle``), then ``clock`` and
                                                   ``states`` of the tick; an event as soon as
                                                   it happens
``uav/<i>/tick``             Bundle                controller i: ``attitude_target``, ``diag``,
                                                   ``timing`` (and ``heartbeat`` at 1 Hz)
===========================  ====================  =============================================

``sil replay`` sends the same two kinds of bundle, with the log's ``uav/<i>/state`` parts in
place of the ``states`` batch (:mod:`sil.processes.replay`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

from sil.wire.proto_schema import parse_proto

__all__ = [
    "DESCRIPTOR_NAME",
    "SCHEMA_PATH",
    "STATE_FIELDS",
    "Bundle",
    "Clock",
    "ControllerDiagnostics",
    "Heartbeat",
    "MavlinkFrame",
    "MotorOutputs",
    "RunEvent",
    "StateBatch",
    "Timing",
    "VehicleInputs",
    "VehicleState",
    "file_descriptor",
    "message_class",
]

#: The 12 states of one UAV, in the order of ``VehicleState``'s fields 4..15 and of the rows of
#: ``StateBatch.states``.
STATE_FIELDS = (
    "x", "y", "z", "vx", "vy", "vz", "phi", "theta", "psi", "phi_dot", "theta_dot", "psi_dot",
)

#: The schema's file beside this module, and the name its descriptor is registered under (the
#: name every log's protobuf schemas carry, kept from before the file existed).
SCHEMA_PATH = Path(__file__).with_name("messages.proto")
DESCRIPTOR_NAME = "sil/messages.proto"


def file_descriptor() -> descriptor_pb2.FileDescriptorProto:
    """The schema of every message, as read from :data:`SCHEMA_PATH`.

    Returns
    -------
    FileDescriptorProto
        Package ``sil``, the messages and their fields with the numbers the file gives them.

    Raises
    ------
    ProtoSchemaError
        If the file is not in the subset :func:`sil.wire.proto_schema.parse_proto` reads.
    """
    text = SCHEMA_PATH.read_text(encoding="utf-8")
    return parse_proto(text, DESCRIPTOR_NAME, source=str(SCHEMA_PATH))


def _build_pool() -> descriptor_pool.DescriptorPool:
    pool = descriptor_pool.DescriptorPool()
    pool.Add(file_descriptor())
    return pool


_POOL = _build_pool()


def message_class(name: str) -> Any:
    """The generated protobuf class ``sil.<name>``."""
    return message_factory.GetMessageClass(_POOL.FindMessageTypeByName(f"sil.{name}"))


VehicleState = message_class("VehicleState")
MavlinkFrame = message_class("MavlinkFrame")
ControllerDiagnostics = message_class("ControllerDiagnostics")
Timing = message_class("Timing")
Clock = message_class("Clock")
RunEvent = message_class("RunEvent")
VehicleInputs = message_class("VehicleInputs")
StateBatch = message_class("StateBatch")
Heartbeat = message_class("Heartbeat")
Bundle = message_class("Bundle")
MotorOutputs = message_class("MotorOutputs")
