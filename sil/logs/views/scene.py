"""The 3-D scene view: each UAV's body, its trail and its reference's trail, for Foxglove.

==========  ======================  ==========================================================
channel     schema                  from
==========  ======================  ==========================================================
``/scene``  foxglove.SceneUpdate    ``uav/<i>/state`` every ``scene_every``-th tick: the body
                                    (locked to the frame ``uav<i>``), the trail and the
                                    reference trail; ``uav/<i>/diag`` gives the reference
                                    ``p_i^r`` (``ref_x``, ``ref_y``, ``ref_z``)
==========  ======================  ==========================================================
"""

from __future__ import annotations

from typing import Any, ClassVar

from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate

from sil.logs.views.base import DerivedMessage, protobuf_schema, stamp

__all__ = ["SceneView"]

_SCENE = protobuf_schema(SceneUpdate)
#: Distinct colours (r, g, b) of UAV 1, 2, ... in the 3D scene (cycled).
_PALETTE = (
    (0.12, 0.47, 0.71), (1.00, 0.50, 0.05), (0.17, 0.63, 0.17), (0.84, 0.15, 0.16),
    (0.58, 0.40, 0.74), (0.55, 0.34, 0.29), (0.89, 0.47, 0.76), (0.50, 0.50, 0.50),
)


class _UavScene:
    """One UAV's reusable SceneUpdate (mutated, then serialised) and its pending references."""

    def __init__(self, uav: int, trail_points: int) -> None:
        r, g, b = _PALETTE[(uav - 1) % len(_PALETTE)]
        name = f"uav{uav}"
        self.trail_points = trail_points

        # Two entities: the body, locked to the frame "uav<i>" (so it moves with /tf at the full
        # state rate), and the trails in "world" (updated every scene_every-th tick).
        self.scene = SceneUpdate()
        body = self.scene.entities.add(frame_id=name, id=name, frame_locked=True)
        self.body = body
        cube = body.cubes.add()
        cube.pose.orientation.w = 1.0
        cube.size.x, cube.size.y, cube.size.z = 0.45, 0.45, 0.12
        cube.color.r, cube.color.g, cube.color.b, cube.color.a = r, g, b, 0.9
        arrow = body.arrows.add(
            shaft_length=0.35, shaft_diameter=0.04, head_length=0.15, head_diameter=0.1
        )
        arrow.pose.orientation.w = 1.0
        arrow.color.r, arrow.color.g, arrow.color.b, arrow.color.a = r, g, b, 1.0
        label = body.texts.add(billboard=True, font_size=14.0, scale_invariant=True, text=name)
        label.pose.position.z = 0.35
        label.pose.orientation.w = 1.0
        label.color.r = label.color.g = label.color.b = label.color.a = 1.0
        entity = self.scene.entities.add(frame_id="world", id=f"{name}/trail")
        self.entity = entity
        self.trail = entity.lines.add(type="LINE_STRIP", thickness=2.0, scale_invariant=True)
        self.trail.color.r, self.trail.color.g, self.trail.color.b, self.trail.color.a = (
            r, g, b, 0.8,
        )
        self.trail.pose.orientation.w = 1.0
        self.reference: Any = None  # the reference-trail line, created on the first reference
        self.color = (r, g, b)
        self.pending_refs: list[tuple[int, float, float, float]] = []

    def add_reference(self, tick: int, x: float, y: float, z: float) -> None:
        self.pending_refs.append((tick, x, y, z))
        if len(self.pending_refs) > self.trail_points:  # no states: keep the newest only
            del self.pending_refs[0]

    def scene_bytes(self, log_time_ns: int, tick: int, p: tuple[float, float, float]) -> bytes:
        """The SceneUpdate of this UAV at ``tick`` (trail grows by one point per call).

        Reference samples join the reference trail only once their tick is older than ``tick``,
        so the scene does not depend on whether a controller's diagnostics for this very tick
        arrived before or after the state.
        """
        stamp(self.body.timestamp, log_time_ns)
        stamp(self.entity.timestamp, log_time_ns)
        points = self.trail.points
        points.add(x=p[0], y=p[1], z=p[2])
        if len(points) > self.trail_points:
            del points[0]
        if self.pending_refs and self.pending_refs[0][0] < tick:
            if self.reference is None:
                r, g, b = self.color
                self.reference = self.entity.lines.add(
                    type="LINE_STRIP", thickness=1.0, scale_invariant=True
                )
                self.reference.pose.orientation.w = 1.0
                c = self.reference.color
                c.r, c.g, c.b, c.a = 0.5 + 0.5 * r, 0.5 + 0.5 * g, 0.5 + 0.5 * b, 0.6
            ref_points = self.reference.points
            keep = []
            for sample in self.pending_refs:
                if sample[0] < tick:
                    ref_points.add(x=sample[1], y=sample[2], z=sample[3])
                else:
                    keep.append(sample)
            self.pending_refs = keep
            excess = len(ref_points) - self.trail_points
            if excess > 0:
                del ref_points[:excess]
        return self.scene.SerializeToString()


class SceneView:
    """``/scene``: a UAV's SceneUpdate on every ``scene_every``-th tick of its states.

    Parameters
    ----------
    n_uavs : int
        Number of vehicles N (UAVs 1..N).
    scene_every : int
        A UAV's update (and trail point) is made on the ticks divisible by this; so is a
        reference sample.
    trail_points : int
        Points kept in each trail (the oldest are dropped).
    """

    kinds: ClassVar[tuple[str, ...]] = ("state", "diag")

    def __init__(self, n_uavs: int, scene_every: int, trail_points: int) -> None:
        self.scene_every = scene_every
        self._uavs = [_UavScene(i, trail_points) for i in range(1, n_uavs + 1)]

    def derive(self, kind: str, uav: int, log_time_ns: int, message: Any) -> list[DerivedMessage]:
        """A state's update on a scene tick; a diagnostics' reference kept for the trail (see
        :class:`.ViewBuilder`)."""
        tick = message.tick
        if tick % self.scene_every != 0:
            return []
        views = self._uavs[uav - 1]
        if kind == "diag":
            views.add_reference(tick, message.ref_x, message.ref_y, message.ref_z)
            return []
        data = views.scene_bytes(log_time_ns, tick, (message.x, message.y, message.z))
        return [("/scene", _SCENE, data)]
