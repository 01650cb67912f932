"""The view builders of the flight log, one at a time (no file: payload in, messages out)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from foxglove_schemas_protobuf.FrameTransforms_pb2 import FrameTransforms
from foxglove_schemas_protobuf.Log_pb2 import Log
from foxglove_schemas_protobuf.PoseInFrame_pb2 import PoseInFrame
from foxglove_schemas_protobuf.SceneUpdate_pb2 import SceneUpdate

from bridge.attitude_target import AttitudeTargetCodec
from interfaces.types import AttitudeTarget
from sil.logs.repeated_ticks import RepeatedTicks
from sil.logs.views import flight_views
from sil.logs.views.attitude import AttitudeView
from sil.logs.views.distances import DistancesView
from sil.logs.views.event_log import EventLogView, severity
from sil.logs.views.pose import PoseView, quaternion_xyzw_from_euler
from sil.logs.views.scene import SceneView
from sil.simulation.timeliness import LATE, OVERRUN, OVERRUN_END
from sil.wire.messages import ControllerDiagnostics, MavlinkFrame, RunEvent, VehicleState

T_NS = 1_500_000_000  # 1.5 s


def state(uav: int, tick: int, x: float = 0.0, y: float = 0.0, z: float = 1.0) -> VehicleState:
    return VehicleState(tick=tick, uav=uav, x=x, y=y, z=z, phi=0.1, theta=-0.2, psi=0.3)


def test_pose_view_writes_the_transform_then_the_pose() -> None:
    tf, pose = PoseView(2).derive("state", 2, T_NS, state(2, 7, 1.0, 2.0, 3.0))
    assert (tf[0], tf[1].name) == ("/tf", "foxglove.FrameTransforms")
    assert (pose[0], pose[1].name) == ("/uav2/pose", "foxglove.PoseInFrame")
    (transform,) = FrameTransforms.FromString(tf[2]).transforms
    assert transform.child_frame_id == "uav2" and transform.timestamp.seconds == 1
    assert transform.timestamp.nanos == 500_000_000
    q = quaternion_xyzw_from_euler(0.1, -0.2, 0.3)
    r = transform.rotation
    assert np.allclose([r.x, r.y, r.z, r.w], q)
    p = PoseInFrame.FromString(pose[2]).pose.position
    assert (p.x, p.y, p.z) == (1.0, 2.0, 3.0)


def test_scene_view_updates_on_scene_ticks_with_older_references() -> None:
    view = SceneView(1, scene_every=10, trail_points=3)
    diag = ControllerDiagnostics(tick=0, uav=1, ref_x=5.0, ref_y=6.0, ref_z=7.0)
    assert view.derive("diag", 1, 0, diag) == []
    assert view.derive("state", 1, T_NS, state(1, 5)) == []  # not a scene tick
    ((topic, schema, data),) = view.derive("state", 1, 0, state(1, 0))
    assert (topic, schema.name) == ("/scene", "foxglove.SceneUpdate")
    body, trail = SceneUpdate.FromString(data).entities
    assert body.frame_locked and len(trail.lines) == 1  # the tick-0 reference is not older yet
    for k in (10, 20, 30, 40):
        ((_, _, data),) = view.derive("state", 1, k, state(1, k, x=float(k)))
    _, trail = SceneUpdate.FromString(data).entities
    path, reference = trail.lines
    assert [p.x for p in path.points] == [20.0, 30.0, 40.0]  # trail_points kept
    assert [(p.x, p.y, p.z) for p in reference.points] == [(5.0, 6.0, 7.0)]


def test_distances_view_waits_for_all_states_of_a_tick() -> None:
    offsets = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 2.0, 0.0]])
    view = DistancesView(3, offsets)
    assert view.derive("state", 1, 0, state(1, 4)) == []
    assert view.derive("state", 3, 0, state(3, 4, y=2.0)) == []
    assert view.derive("state", 3, 0, state(3, 4, y=2.0)) == []  # a second state of UAV 3
    ((topic, schema, data),) = view.derive("state", 2, T_NS, state(2, 4, x=1.5))
    assert (topic, schema.name) == ("/formation/distances", "formation_sil.FormationDistances")
    out = json.loads(data)
    assert (out["tick"], out["time_s"], out["i"], out["j"]) == (4, 1.5, [1, 1, 2], [2, 3, 3])
    assert out["distance_m"] == pytest.approx([1.5, 2.0, math.hypot(1.5, 2.0)])
    assert out["error_m"] == pytest.approx([0.5, 0.0, math.hypot(0.5, 0.0)])
    assert out["max_error_m"] == pytest.approx(0.5)


def test_distances_view_without_offsets_or_pairs() -> None:
    assert DistancesView(1).derive("state", 1, 0, state(1, 0)) == []
    view = DistancesView(2)
    view.derive("state", 1, 0, state(1, 0, x=float("nan")))
    ((_, _, data),) = view.derive("state", 2, 0, state(2, 0))
    out = json.loads(data)
    assert out["dx_m"] == [None] and "error_m" not in out and "max_error_m" not in out


def test_attitude_view_decodes_a_frame_or_says_why_not() -> None:
    target = AttitudeTarget(0.1, -0.05, 0.2, 0.0, 0.0, 0.01, 6.0, 12.0)
    frame = AttitudeTargetCodec(2, 12.0).encode(target, 2, 1234)
    view = AttitudeView(2, 12.0)
    ((topic, schema, data),) = view.derive(
        "attitude_target", 2, 0, MavlinkFrame(tick=3, uav=2, frame=frame))
    assert (topic, schema.name) == (
        "/uav2/attitude_target/decoded", "formation_sil.AttitudeTargetDecoded")
    out = json.loads(data)
    assert out["valid"] and (out["tick"], out["uav"], out["time_boot_ms"]) == (3, 2, 1234)
    assert out["roll_deg"] == pytest.approx(math.degrees(0.1), abs=1e-4)
    assert out["thrust_n"] == pytest.approx(6.0, rel=1e-6)
    ((_, _, data),) = view.derive("attitude_target", 1, 0,
                                  MavlinkFrame(tick=4, uav=1, frame=b"\xfd"))
    out = json.loads(data)
    assert out["valid"] is False and out["error"] and out["uav"] == 1


@pytest.mark.parametrize(("kind", "level"), [
    ("crash", Log.ERROR), ("solver_error", Log.ERROR), (LATE, Log.WARNING),
    (OVERRUN, Log.WARNING), ("failsafe", Log.WARNING), ("start_refused", Log.WARNING),
    ("info", Log.INFO), (OVERRUN_END, Log.INFO),
])
def test_event_severity(kind: str, level: int) -> None:
    assert severity(kind) == level


def test_event_log_view_names_the_uav_or_sil() -> None:
    view = EventLogView()
    ((topic, _, data),) = view.derive("event", 0, T_NS,
                                      RunEvent(kind="fault", uav=2, text="motor 3"))
    log = Log.FromString(data)
    assert (topic, log.name, log.message, log.level) == (
        "/log", "uav2", "fault: motor 3", Log.WARNING)
    ((_, _, data),) = view.derive("event", 0, T_NS, RunEvent(kind="info"))
    log = Log.FromString(data)
    assert (log.name, log.message, log.timestamp.seconds) == ("sil", "info", 1)


def test_flight_views_write_a_state_as_tf_pose_scene_distances() -> None:
    views = flight_views(2, None, 11.23, scene_every=1, trail_points=2)
    topics = [topic for v in views if "state" in v.kinds
              for topic, _, _ in v.derive("state", 2, 0, state(2, 0))]
    assert topics == ["/tf", "/uav2/pose", "/scene"]  # UAV 1's state is still missing
    topics = [topic for v in views if "state" in v.kinds
              for topic, _, _ in v.derive("state", 1, 0, state(1, 0))]
    assert topics == ["/tf", "/uav1/pose", "/scene", "/formation/distances"]


def test_repeated_ticks_are_dropped_and_counted() -> None:
    repeats = RepeatedTicks(window=2)
    assert not repeats.is_repeat("uav/1/state", 0)
    assert repeats.is_repeat("uav/1/state", 0)
    assert not repeats.is_repeat("uav/2/state", 0)  # per topic
    assert not repeats.is_repeat("uav/1/state", 1)
    assert not repeats.is_repeat("uav/1/state", 2)
    assert not repeats.is_repeat("uav/1/state", 0)  # forgotten: older than the window
    assert repeats.dropped() == {"uav/1/state": 1}
