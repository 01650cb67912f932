"""The pose view: each state as a Foxglove transform ``world -> uav<i>`` and pose.

==================  ========================  =============================================
channel             schema                    from
==================  ========================  =============================================
``/tf``             foxglove.FrameTransforms  ``uav/<i>/state``: position, attitude
``/uav<i>/pose``    foxglove.PoseInFrame      ``uav/<i>/state``, in the frame ``world``
==================  ========================  =============================================
"""

from __future__ import annotations

import math
from typing import Any, ClassVar

from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.PoseInFrame_pb2 import PoseInFrame

from sil.logs.views.base import DerivedMessage, protobuf_schema, stamp

__all__ = ["PoseView", "quaternion_xyzw_from_euler"]

_TF = protobuf_schema(FrameTransforms)
_POSE = protobuf_schema(PoseInFrame)


def quaternion_xyzw_from_euler(phi: float, theta: float, psi: float) -> tuple[float, ...]:
    """``(x, y, z, w)`` with ``w >= 0`` of ``R = Rz(psi) Ry(theta) Rx(phi)`` (ZYX Euler).

    The same rotation as :func:`bridge.frames.quaternion_from_rotation` of
    :func:`bridge.frames.rotation_from_euler`, in closed form (a few µs cheaper per state).
    """
    cr, sr = math.cos(0.5 * phi), math.sin(0.5 * phi)
    cp, sp = math.cos(0.5 * theta), math.sin(0.5 * theta)
    cy, sy = math.cos(0.5 * psi), math.sin(0.5 * psi)
    w = cr * cp * cy + sr * sp * sy
    x = sr * cp * cy - cr * sp * sy
    y = cr * sp * cy + sr * cp * sy
    z = cr * cp * sy - sr * sp * cy
    return (-x, -y, -z, -w) if w < 0.0 else (x, y, z, w)


class _UavPose:
    """One UAV's reusable transform and pose messages (mutated, then serialised)."""

    def __init__(self, uav: int) -> None:
        self.pose_topic = f"/uav{uav}/pose"
        self.tf = FrameTransforms()
        self.transform = self.tf.transforms.add(parent_frame_id="world", child_frame_id=f"uav{uav}")
        self.pose = PoseInFrame(frame_id="world")


class PoseView:
    """``/tf`` and ``/uav<i>/pose`` of every state.

    Parameters
    ----------
    n_uavs : int
        Number of vehicles N (UAVs 1..N).
    """

    kinds: ClassVar[tuple[str, ...]] = ("state",)

    def __init__(self, n_uavs: int) -> None:
        self._uavs = [_UavPose(i) for i in range(1, n_uavs + 1)]

    def derive(self, kind: str, uav: int, log_time_ns: int, state: Any) -> list[DerivedMessage]:
        """The transform and the pose of UAV ``uav``'s state (see :class:`.ViewBuilder`)."""
        views = self._uavs[uav - 1]
        p = (state.x, state.y, state.z)
        q = quaternion_xyzw_from_euler(state.phi, state.theta, state.psi)

        tf = views.transform
        stamp(tf.timestamp, log_time_ns)
        tf.translation.x, tf.translation.y, tf.translation.z = p
        tf.rotation.x, tf.rotation.y, tf.rotation.z, tf.rotation.w = q

        pose = views.pose
        stamp(pose.timestamp, log_time_ns)
        pose.pose.position.x, pose.pose.position.y, pose.pose.position.z = p
        o = pose.pose.orientation
        o.x, o.y, o.z, o.w = q
        return [
            ("/tf", _TF, views.tf.SerializeToString()),
            (views.pose_topic, _POSE, pose.SerializeToString()),
        ]
