"""The messages that cross Zenoh (and land in the MCAP log), as protobuf types.

Defined here in code (no ``protoc`` step): one ``sil/messages.proto`` file descriptor built with
``descriptor_pb2``, so the log can embed its schema and Foxglove decodes every channel.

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

from typing import Any

from google.protobuf import descriptor_pb2, descriptor_pool, message_factory

__all__ = [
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
    "message_class",
]

STATE_FIELDS = (
    "x", "y", "z", "vx", "vy", "vz", "phi", "theta", "psi", "phi_dot", "theta_dot", "psi_dot",
)

_T = descriptor_pb2.FieldDescriptorProto
#: message -> fields ``(name, type, label[, message type name])``, numbered from 1 in order.
_MESSAGES: dict[str, list[tuple]] = {
    "VehicleState": [
        ("tick", _T.TYPE_UINT64, _T.LABEL_OPTIONAL),
        ("time_s", _T.TYPE_DOUBLE, _T.LABEL_OPTIONAL),
        ("uav", _T.TYPE_UINT32, _T.LABEL_OPTIONAL),
        *((name, _T.TYPE_DOUBLE, _T.LABEL_OPTIONAL) for name in STATE_FIELDS),
        ("failsafe", _T.TYPE_BOOL, _T.LABEL_OPTIONAL),
        # out of the flight (left its envelope, hit the ground): disarmed, its state frozen
        ("crashed", _T.TYPE_BOOL, _T.LABEL_OPTIONAL),
    ],
    "StateBatch": [
        ("tick", _T.TYPE_UINT64, _T.LABEL_OPTIONAL),
        ("time_s", _T.TYPE_DOUBLE, _T.LABEL_OPTIONAL),
        # N x 12 float64, little-endian, row-major in STATE_FIELDS order (UAV 1 first)
        ("states", _T.TYPE_BYTES, _T.LABEL_OPTIONAL),
        ("failsafe", _T.TYPE_BOOL, _T.LABEL_REPEATED),
        # per UAV, whether it has crashed (empty: none has)
        ("crashed", _T.TYPE_BOOL, _T.LABEL_REPEATED),
    ],
    "MavlinkFrame": [
        ("tick", _T.TYPE_UINT64, _T.LABEL_OPTIONAL),
        ("uav", _T.TYPE_UINT32, _T.LABEL_OPTIONAL),
        ("frame", _T.TYPE_BYTES, _T.LABEL_OPTIONAL),
    ],
    "ControllerDiagnostics": [
        ("tick", _T.TYPE_UINT64, _T.LABEL_OPTIONAL),
        ("uav", _T.TYPE_UINT32, _T.LABEL_OPTIONAL),
        ("status", _T.TYPE_STRING, _T.LABEL_OPTIONAL),
        ("solved", _T.TYPE_BOOL, _T.LABEL_OPTIONAL),
        ("iterations", _T.TYPE_UINT32, _T.LABEL_OPTIONAL),
        ("active_constraints", _T.TYPE_UINT32, _T.LABEL_OPTIONAL),
        ("cost", _T.TYPE_DOUBLE, _T.LABEL_OPTIONAL),
        ("ref_x", _T.TYPE_DOUBLE, _T.LABEL_OPTIONAL),
        ("ref_y", _T.TYPE_DOUBLE, _T.LABEL_OPTIONAL),
        ("ref_z", _T.TYPE_DOUBLE, _T.LABEL_OPTIONAL),
        ("consensus_x", _T.TYPE_DOUBLE, _T.LABEL_OPTIONAL),
        ("consensus_y", _T.TYPE_DOUBLE, _T.LABEL_OPTIONAL),
        ("consensus_z", _T.TYPE_DOUBLE, _T.LABEL_OPTIONAL),
        # the states whose bounds the tick had to soften, and by how much (m/s, rad, rad/s)
        ("softened_states", _T.TYPE_STRING, _T.LABEL_REPEATED),
        ("slack", _T.TYPE_DOUBLE, _T.LABEL_REPEATED),
        # the controller's collective thrust U1 [N], before an autopilot's mapping of the field
        ("thrust_n", _T.TYPE_DOUBLE, _T.LABEL_OPTIONAL),
    ],
    "VehicleInputs": [
        ("tick", _T.TYPE_UINT64, _T.LABEL_OPTIONAL),
        ("uav", _T.TYPE_UINT32, _T.LABEL_OPTIONAL),
        ("peak_thrust_n", _T.TYPE_DOUBLE, _T.LABEL_OPTIONAL),
        ("peak_u2", _T.TYPE_DOUBLE, _T.LABEL_OPTIONAL),
        ("peak_u3", _T.TYPE_DOUBLE, _T.LABEL_OPTIONAL),
        ("peak_u4", _T.TYPE_DOUBLE, _T.LABEL_OPTIONAL),
        ("attitude_qp_failures", _T.TYPE_UINT32, _T.LABEL_OPTIONAL),
        ("failsafe", _T.TYPE_BOOL, _T.LABEL_OPTIONAL),
        # attitude-loop steps of the period whose state bounds were softened, which states,
        # and the largest slack of each over the period
        ("attitude_softened_steps", _T.TYPE_UINT32, _T.LABEL_OPTIONAL),
        ("attitude_softened_states", _T.TYPE_STRING, _T.LABEL_REPEATED),
        ("attitude_slack", _T.TYPE_DOUBLE, _T.LABEL_REPEATED),
        # peak |vx|, |vy|, |vz| [m/s] and |phi_dot|, |theta_dot| [rad/s] over the period
        ("peak_vx", _T.TYPE_DOUBLE, _T.LABEL_OPTIONAL),
        ("peak_vy", _T.TYPE_DOUBLE, _T.LABEL_OPTIONAL),
        ("peak_vz", _T.TYPE_DOUBLE, _T.LABEL_OPTIONAL),
        ("peak_roll_rate", _T.TYPE_DOUBLE, _T.LABEL_OPTIONAL),
        ("peak_pitch_rate", _T.TYPE_DOUBLE, _T.LABEL_OPTIONAL),
    ],
    "Heartbeat": [
        ("tick", _T.TYPE_UINT64, _T.LABEL_OPTIONAL),
        ("uav", _T.TYPE_UINT32, _T.LABEL_OPTIONAL),
        ("frame", _T.TYPE_BYTES, _T.LABEL_OPTIONAL),
    ],
    "Timing": [
        ("tick", _T.TYPE_UINT64, _T.LABEL_OPTIONAL),
        ("uav", _T.TYPE_UINT32, _T.LABEL_OPTIONAL),
        ("solve_time_us", _T.TYPE_DOUBLE, _T.LABEL_OPTIONAL),  # the whole controller tick
        ("qp_time_us", _T.TYPE_DOUBLE, _T.LABEL_OPTIONAL),  # its QP solves (0: unconstrained)
        # states this controller has not answered since its start: it fell behind (a realtime
        # run) and answered a newer state instead (sil.processes.controller_node)
        ("states_skipped", _T.TYPE_UINT64, _T.LABEL_OPTIONAL),
    ],
    # What an autopilot's PWM did to one vehicle (sil world --autopilot-physics), per TS tick.
    "MotorOutputs": [
        ("tick", _T.TYPE_UINT64, _T.LABEL_OPTIONAL),
        ("uav", _T.TYPE_UINT32, _T.LABEL_OPTIONAL),
        ("time_s", _T.TYPE_DOUBLE, _T.LABEL_OPTIONAL),  # the vehicle's physics time
        ("pwm_us", _T.TYPE_UINT32, _T.LABEL_REPEATED),  # motor 1..4, last frame of the tick
        ("peak_pwm_us", _T.TYPE_UINT32, _T.LABEL_REPEATED),  # motor 1..4, over the tick
        ("rotor_speed_rad_s", _T.TYPE_DOUBLE, _T.LABEL_REPEATED),  # motor 1..4
        # the FMU's inputs of the last frame: U1 [N], U2, U3 [N], U4 [N m], Omega_r [rad/s]
        ("thrust_n", _T.TYPE_DOUBLE, _T.LABEL_OPTIONAL),
        ("u2", _T.TYPE_DOUBLE, _T.LABEL_OPTIONAL),
        ("u3", _T.TYPE_DOUBLE, _T.LABEL_OPTIONAL),
        ("u4", _T.TYPE_DOUBLE, _T.LABEL_OPTIONAL),
        ("omega_r", _T.TYPE_DOUBLE, _T.LABEL_OPTIONAL),
        # the specific force sent as imu.accel_body (FRD, m/s^2)
        ("accel_x", _T.TYPE_DOUBLE, _T.LABEL_OPTIONAL),
        ("accel_y", _T.TYPE_DOUBLE, _T.LABEL_OPTIONAL),
        ("accel_z", _T.TYPE_DOUBLE, _T.LABEL_OPTIONAL),
        ("on_ground", _T.TYPE_BOOL, _T.LABEL_OPTIONAL),
        ("frame_rate_hz", _T.TYPE_UINT32, _T.LABEL_OPTIONAL),
        ("frame_count", _T.TYPE_UINT64, _T.LABEL_OPTIONAL),
        # since the start: frames stepped, skipped by SITL (lost), repeated, SITL restarts
        ("frames", _T.TYPE_UINT64, _T.LABEL_OPTIONAL),
        ("frames_lost", _T.TYPE_UINT64, _T.LABEL_OPTIONAL),
        ("frames_duplicate", _T.TYPE_UINT64, _T.LABEL_OPTIONAL),
        ("resets", _T.TYPE_UINT32, _T.LABEL_OPTIONAL),
    ],
    "Clock": [
        ("tick", _T.TYPE_UINT64, _T.LABEL_OPTIONAL),
        ("time_s", _T.TYPE_DOUBLE, _T.LABEL_OPTIONAL),
    ],
    "RunEvent": [
        ("time_s", _T.TYPE_DOUBLE, _T.LABEL_OPTIONAL),
        ("kind", _T.TYPE_STRING, _T.LABEL_OPTIONAL),
        ("uav", _T.TYPE_UINT32, _T.LABEL_OPTIONAL),
        ("text", _T.TYPE_STRING, _T.LABEL_OPTIONAL),
    ],
    # One message of a bundle: its topic (relative to sil/<run>/), tick and payload bytes.
    "Part": [
        ("topic", _T.TYPE_STRING, _T.LABEL_OPTIONAL),
        ("tick", _T.TYPE_UINT64, _T.LABEL_OPTIONAL),
        ("payload", _T.TYPE_BYTES, _T.LABEL_OPTIONAL),
    ],
    "Bundle": [
        ("parts", _T.TYPE_MESSAGE, _T.LABEL_REPEATED, ".sil.Part"),
    ],
}


def _build_pool() -> descriptor_pool.DescriptorPool:
    file_proto = descriptor_pb2.FileDescriptorProto(
        name="sil/messages.proto", package="sil", syntax="proto3"
    )
    for name, fields in _MESSAGES.items():
        message = file_proto.message_type.add(name=name)
        for number, (field_name, field_type, label, *type_name) in enumerate(fields, start=1):
            message.field.add(name=field_name, number=number, type=field_type, label=label,
                              type_name=type_name[0] if type_name else None)
    pool = descriptor_pool.DescriptorPool()
    pool.Add(file_proto)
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
