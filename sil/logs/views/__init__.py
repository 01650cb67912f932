"""The derived views of a flight log, one builder each (:mod:`sil.logs.views.base`).

==================================  ========================  =====================================
channel                             schema                    builder
==================================  ========================  =====================================
``/tf``, ``/uav<i>/pose``           foxglove.FrameTransforms, :class:`~.pose.PoseView`
                                    foxglove.PoseInFrame
``/scene``                          foxglove.SceneUpdate      :class:`~.scene.SceneView`
``/formation/distances``            JSON                      :class:`~.distances.DistancesView`
``/uav<i>/attitude_target/decoded`` JSON                      :class:`~.attitude.AttitudeView`
``/log``                            foxglove.Log              :class:`~.event_log.EventLogView`
==================================  ========================  =====================================
"""

from __future__ import annotations

import numpy as np

from sil.logs.views.attitude import AttitudeView
from sil.logs.views.base import DerivedMessage, Schema, ViewBuilder
from sil.logs.views.distances import DistancesView
from sil.logs.views.event_log import EventLogView
from sil.logs.views.pose import PoseView
from sil.logs.views.scene import SceneView

__all__ = ["DerivedMessage", "Schema", "ViewBuilder", "flight_views"]


def flight_views(
    n_uavs: int,
    formation_offsets_m: np.ndarray | None,
    max_thrust_n: float,
    scene_every: int,
    trail_points: int,
) -> list[ViewBuilder]:
    """The views of a flight log, in the order their messages follow each raw message.

    Parameters
    ----------
    n_uavs : int
        Number of vehicles N.
    formation_offsets_m : ndarray of shape (N, 3), optional
        Formation positions ``p_i*`` (formation errors in the distances).
    max_thrust_n : float
        Thrust that the normalised SET_ATTITUDE_TARGET thrust 1 stands for.
    scene_every : int
        The scene is updated on the ticks divisible by this.
    trail_points : int
        Points kept in each trail of the scene.

    Returns
    -------
    list of ViewBuilder
        A state's ``/tf``, ``/uav<i>/pose``, ``/scene`` and ``/formation/distances``, in this
        order; the decoded attitude target; the event log.
    """
    return [
        PoseView(n_uavs),
        SceneView(n_uavs, scene_every, trail_points),
        DistancesView(n_uavs, formation_offsets_m),
        AttitudeView(n_uavs, max_thrust_n),
        EventLogView(),
    ]
