"""The flight log: real MCAP files written by FlightRecorder and read back (ours and mcap's)."""

from __future__ import annotations

import json
import math
import os
import pickle
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap.writer import Writer
from mcap_protobuf.decoder import DecoderFactory
from sil_processes import WORK_DIR

from bridge.attitude_target import AttitudeTargetCodec
from bridge.frames import quaternion_from_rotation, rotation_from_euler
from interfaces.types import AttitudeTarget
from sil.logs.reader import LogError, LogMessage, decode, read_log
from sil.logs.recording import FlightRecorder, RecordingError
from sil.logs.views.pose import quaternion_xyzw_from_euler
from sil.wire.messages import (
    Clock,
    ControllerDiagnostics,
    Heartbeat,
    MavlinkFrame,
    RunEvent,
    Timing,
    VehicleInputs,
    VehicleState,
)

ROOT = Path(__file__).resolve().parents[3]
N_UAVS, TICKS, DT_NS, MAX_THRUST = 3, 200, 10_000_000, 11.23
OFFSETS = np.array([[2.0, 0.0, 0.0], [-1.0, 1.732, 0.0], [-1.0, -1.732, 0.0]])
METADATA = {
    "run": {"command_line": "sil run case1", "git_revision": "e6ac3da", "started": "fixed"},
    "scenario": {"name": "case1", "duration_s": 2.0},
    "versions": {"python": "3.11"},
}
SCENARIO_TOML = b'[scenario]\nname = "case1"\n'
Entry = tuple[str, int, bytes]


def target_of(i: int, k: int) -> AttitudeTarget:
    """A varied, non-singular attitude target of UAV ``i`` at tick ``k``."""
    s = 0.05 * k + i
    return AttitudeTarget(0.2 * math.sin(s), 0.15 * math.cos(s), 0.5 * math.sin(0.3 * s),
                          0.1 * math.cos(s), -0.05 * math.sin(s), 0.02, 9.0 + 0.5 * math.sin(s),
                          MAX_THRUST)


def state_of(i: int, k: int) -> VehicleState:
    """UAV ``i`` on a circle (its formation offset about a moving centre) at tick ``k``."""
    a = 0.02 * k
    off = OFFSETS[i - 1] * (1.0 + 0.1 * math.sin(a))  # formation slightly breathing
    return VehicleState(
        tick=k, time_s=k * DT_NS / 1e9, uav=i,
        x=3.0 * math.cos(a) + off[0], y=3.0 * math.sin(a) + off[1], z=1.0 + 0.01 * k + off[2],
        vx=-0.06 * math.sin(a), vy=0.06 * math.cos(a), vz=0.01,
        phi=0.1 * math.sin(a + i), theta=-0.05 * math.cos(a), psi=a + 0.3 * i,
    )


def synthetic_flight(duplicates: bool = True) -> list[Entry]:
    """The messages of a 3-UAV, 200-tick flight in arrival order (with retransmissions)."""
    codecs = {i: AttitudeTargetCodec(i, MAX_THRUST) for i in range(1, N_UAVS + 1)}
    out: list[Entry] = []
    for k in range(TICKS):
        t = k * DT_NS
        out.append(("clock", t, Clock(tick=k, time_s=t / 1e9).SerializeToString()))
        for i in range(1, N_UAVS + 1):
            out.append((f"uav/{i}/state", t, state_of(i, k).SerializeToString()))
        for i in range(1, N_UAVS + 1):
            frame = codecs[i].encode(target_of(i, k), i, k * 10)
            out.append((f"uav/{i}/attitude_target", t,
                        MavlinkFrame(tick=k, uav=i, frame=frame).SerializeToString()))
            diag = ControllerDiagnostics(
                tick=k, uav=i, status="solved", solved=True, iterations=3 + k % 4, cost=0.5,
                ref_x=3.0 * math.cos(0.02 * k), ref_y=3.0 * math.sin(0.02 * k), ref_z=1.0,
            )
            out.append((f"uav/{i}/diag", t, diag.SerializeToString()))
            out.append((f"uav/{i}/timing", t,
                        Timing(tick=k, uav=i, solve_time_us=100.0 + i).SerializeToString()))
            inputs = VehicleInputs(tick=k, uav=i, peak_thrust_n=9.5, peak_u2=0.1 * i)
            out.append((f"uav/{i}/inputs", t, inputs.SerializeToString()))
            if k % 100 == 0:
                beat = Heartbeat(tick=k, uav=i, frame=b"\xfd\x09heartbeat-bytes")
                out.append((f"uav/{i}/heartbeat", t, beat.SerializeToString()))
        if duplicates and k % 50 == 7:  # retransmissions: must not be logged twice
            out.append(out[-13])  # UAV 3's state
            out.append(out[-9])  # UAV 2's attitude target
        if k in (60, 150):
            event = RunEvent(time_s=t / 1e9, kind="fault" if k == 60 else "info", uav=k % 3,
                             text=f"event at tick {k}")
            out.append(("event", t, event.SerializeToString()))
    return out


def record(path: Path, entries: list[Entry], **kwargs: object) -> FlightRecorder:
    options: dict[str, object] = {
        "metadata": METADATA, "attachments": {"scenario.toml": SCENARIO_TOML},
        "n_uavs": N_UAVS, "formation_offsets_m": OFFSETS, "max_thrust_n": MAX_THRUST,
    }
    options.update(kwargs)
    with FlightRecorder(path, **options) as rec:  # type: ignore[arg-type]
        for topic, t, payload in entries:
            rec.write(topic, t, payload)
    return rec


@pytest.fixture(scope="module")
def flight(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, FlightRecorder, list[Entry]]:
    entries = synthetic_flight()
    path = tmp_path_factory.mktemp("log") / "flight.mcap"
    rec = record(path, entries)
    return path, rec, entries


def raw_topics() -> list[str]:
    per_uav = ("state", "attitude_target", "diag", "timing", "inputs")
    return ["/clock"] + [f"/uav/{i}/{k}" for i in range(1, N_UAVS + 1) for k in per_uav]


def test_channels_have_raw_decoded_and_foxglove_schemas(flight) -> None:
    path, _, _ = flight
    log = read_log(path)
    assert not log.truncated and log.warnings == []
    schemas = {topic: (c.schema_name, c.message_encoding) for topic, c in log.channels.items()}
    expected = {"/clock": ("sil.Clock", "protobuf"), "/event": ("sil.RunEvent", "protobuf"),
                "/tf": ("foxglove.FrameTransforms", "protobuf"),
                "/scene": ("foxglove.SceneUpdate", "protobuf"),
                "/log": ("foxglove.Log", "protobuf"),
                "/formation/distances": ("formation_sil.FormationDistances", "json")}
    for i in range(1, N_UAVS + 1):
        expected |= {
            f"/uav/{i}/state": ("sil.VehicleState", "protobuf"),
            f"/uav/{i}/attitude_target": ("sil.MavlinkFrame", "protobuf"),
            f"/uav/{i}/diag": ("sil.ControllerDiagnostics", "protobuf"),
            f"/uav/{i}/timing": ("sil.Timing", "protobuf"),
            f"/uav/{i}/inputs": ("sil.VehicleInputs", "protobuf"),
            f"/uav/{i}/heartbeat": ("sil.Heartbeat", "protobuf"),
            f"/uav{i}/pose": ("foxglove.PoseInFrame", "protobuf"),
            f"/uav{i}/attitude_target/decoded": ("formation_sil.AttitudeTargetDecoded", "json"),
        }
    assert schemas == expected
    assert log.metadata["formation-sil"]["n_uavs"] == "3"


def test_counts_drop_retransmissions(flight) -> None:
    path, rec, _ = flight
    log = read_log(path)
    counts = {topic: c.count for topic, c in log.channels.items()}
    assert counts == rec.counts()
    for topic in raw_topics():
        assert counts[topic] == TICKS, topic
    for i in range(1, N_UAVS + 1):
        assert counts[f"/uav/{i}/heartbeat"] == TICKS // 100
    assert counts["/tf"] == N_UAVS * TICKS
    assert counts["/scene"] == N_UAVS * TICKS // 10
    assert counts["/formation/distances"] == TICKS
    assert counts["/event"] == counts["/log"] == 2
    repeats = len([k for k in range(TICKS) if k % 50 == 7])
    assert rec.dropped() == {"uav/3/state": repeats, "uav/2/attitude_target": repeats}


def test_raw_payloads_are_byte_equal_and_times_are_simulation_times(flight) -> None:
    path, _, entries = flight
    log = read_log(path)
    wanted: dict[str, list[tuple[int, bytes]]] = {}
    seen: set[tuple[str, int]] = set()
    for topic, t, payload in entries:
        if topic != "event":
            tick = _tick_of(topic, payload)
            if (topic, tick) in seen:
                continue
            seen.add((topic, tick))
        wanted.setdefault(f"/{topic}", []).append((t, payload))
    got: dict[str, list[tuple[int, bytes]]] = {}
    last_time = -1
    for msg in log.messages(list(wanted)):
        assert msg.log_time_ns >= last_time
        last_time = msg.log_time_ns
        got.setdefault(msg.topic, []).append((msg.log_time_ns, msg.data))
    assert got == wanted


def _tick_of(topic: str, payload: bytes) -> int:
    kind = topic.rsplit("/", 1)[-1]
    cls = {"state": VehicleState, "attitude_target": MavlinkFrame, "diag": ControllerDiagnostics,
           "timing": Timing, "clock": Clock, "inputs": VehicleInputs, "heartbeat": Heartbeat}[kind]
    return int(cls.FromString(payload).tick)


def test_decoded_attitude_matches_the_input_within_float32(flight) -> None:
    path, _, _ = flight
    log = read_log(path)
    n = 0
    for msg in log.messages([f"/uav{i}/attitude_target/decoded" for i in (1, 2, 3)]):
        d = decode(msg)
        want = target_of(d["uav"], d["tick"])
        assert d["valid"] and d["target_system"] == d["uav"] and d["time_boot_ms"] == d["tick"] * 10
        assert d["type_mask"] == 0 and d["max_thrust_n"] == MAX_THRUST
        for name in ("roll", "pitch", "yaw"):
            assert math.radians(d[f"{name}_deg"]) == pytest.approx(getattr(want, f"{name}_rad"),
                                                                   abs=2e-6)
            assert math.radians(d[f"{name}_rate_deg_s"]) == pytest.approx(
                getattr(want, f"{name}_rate_rad_s"), abs=2e-6)
        assert d["thrust_n"] == pytest.approx(want.thrust_n, rel=1e-6)
        assert d["thrust_normalized"] == pytest.approx(want.thrust_normalized, rel=1e-6)
        n += 1
    assert n == N_UAVS * TICKS


def test_foxglove_views_follow_the_states(flight) -> None:
    path, _, _ = flight
    log = read_log(path)
    states = {(s.uav, s.tick): s for s in map(decode, log.messages(["/uav/1/state",
                                                                   "/uav/2/state",
                                                                   "/uav/3/state"]))}
    for k, msg in enumerate(log.messages(["/tf"])):
        (tf,) = decode(msg).transforms
        uav = int(tf.child_frame_id.removeprefix("uav"))
        s = states[(uav, k // N_UAVS)]
        assert tf.parent_frame_id == "world"
        assert (tf.timestamp.seconds * 10**9 + tf.timestamp.nanos) == msg.log_time_ns
        assert (tf.translation.x, tf.translation.y, tf.translation.z) == (s.x, s.y, s.z)
        w, x, y, z = quaternion_from_rotation(rotation_from_euler(s.phi, s.theta, s.psi))
        r = tf.rotation
        assert np.allclose([r.x, r.y, r.z, r.w], [x, y, z, w], atol=1e-12)
    pose = decode(next(log.messages(["/uav2/pose"])))
    assert pose.frame_id == "world" and pose.pose.position.x == states[(2, 0)].x

    scenes = [decode(m) for m in log.messages(["/scene"])]
    last = scenes[-1]
    body, trail = last.entities
    assert body.frame_id == "uav3" and body.frame_locked and len(body.cubes) == 1
    assert trail.frame_id == "world" and len(trail.lines) == 2
    assert len(trail.lines[0].points) == TICKS // 10
    assert trail.lines[0].points[-1].x == states[(3, TICKS - 10)].x
    assert len(trail.lines[1].points) == TICKS // 10 - 1  # references older than the tick
    assert max(len(m.data) for m in log.messages(["/scene"])) < 20_000

    for msg in log.messages(["/formation/distances"]):
        d = decode(msg)
        p = np.array([[states[(i, d["tick"])].x, states[(i, d["tick"])].y,
                       states[(i, d["tick"])].z] for i in (1, 2, 3)])
        assert (d["i"], d["j"]) == ([1, 1, 2], [2, 3, 3])
        for k, (i, j) in enumerate(zip(d["i"], d["j"], strict=True)):
            delta = p[j - 1] - p[i - 1]
            assert [d["dx_m"][k], d["dy_m"][k], d["dz_m"][k]] == pytest.approx(delta)
            assert d["distance_m"][k] == pytest.approx(np.linalg.norm(delta))
            error = delta - (OFFSETS[j - 1] - OFFSETS[i - 1])
            assert d["error_m"][k] == pytest.approx(np.linalg.norm(error))
        assert d["min_distance_m"] == min(d["distance_m"])
        assert d["max_error_m"] == max(d["error_m"])
        assert d["time_s"] == msg.log_time_ns / 1e9


def test_quaternion_closed_form_matches_bridge_frames() -> None:
    rng = np.random.default_rng(3)
    for phi, theta, psi in rng.uniform([-3, -1.5, -3.2], [3, 1.5, 3.2], size=(500, 3)):
        w, x, y, z = quaternion_from_rotation(rotation_from_euler(phi, theta, psi))
        assert np.allclose(quaternion_xyzw_from_euler(phi, theta, psi), [x, y, z, w], atol=1e-12)


def test_metadata_and_attachments_round_trip(flight) -> None:
    path, _, _ = flight
    log = read_log(path)
    assert log.metadata["run"] == METADATA["run"]
    assert log.metadata["scenario"] == {"name": "case1", "duration_s": "2.0"}
    assert log.attachments == {"scenario.toml": SCENARIO_TOML}
    offsets = json.loads(log.metadata["formation-sil"]["formation_offsets_m"])
    assert np.array_equal(offsets, OFFSETS)
    with open(path, "rb") as f:
        (att,) = make_reader(f).iter_attachments()
    assert att.media_type == "application/toml" and att.log_time == 0


def test_two_identical_recordings_are_byte_identical(tmp_path: Path, flight) -> None:
    path, _, entries = flight
    again = tmp_path / "again.mcap"
    record(again, entries)
    assert again.read_bytes() == path.read_bytes()


def test_scene_does_not_depend_on_diag_arrival_order(tmp_path: Path) -> None:
    entries = synthetic_flight(duplicates=False)
    # move each diag in front of the states of its tick (the other realistic order)
    early: list[Entry] = []
    for k in range(TICKS):
        block = [e for e in entries if e[1] == k * DT_NS]
        diags = [e for e in block if e[0].endswith("/diag")]
        early += diags + [e for e in block if not e[0].endswith("/diag")]
    a, b = tmp_path / "a.mcap", tmp_path / "b.mcap"
    record(a, entries)
    record(b, early)
    scenes = [[m.data for m in read_log(p).messages(["/scene"])] for p in (a, b)]
    assert scenes[0] == scenes[1]


@pytest.mark.parametrize("compression", ["lz4", "none"])
def test_other_compressions_read_back(tmp_path: Path, compression: str) -> None:
    entries = synthetic_flight()[:300]
    path = tmp_path / f"{compression}.mcap"
    rec = record(path, entries, compression=compression, chunk_size=8 * 1024)
    log = read_log(path)
    assert {t: c.count for t, c in log.channels.items()} == rec.counts()


def test_truncated_file_reads_a_prefix(tmp_path: Path, flight) -> None:
    path, _, _ = flight
    data = path.read_bytes()
    full = list(read_log(path).messages())
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(0.6 * len(data))])
    log = read_log(cut)
    assert log.truncated and len(log.warnings) == 1 and "truncated" in log.warnings[0]
    assert log.metadata["run"] == METADATA["run"]
    part = list(log.messages())
    assert 0 < len(part) < len(full)
    assert part == full[: len(part)]
    assert sum(c.count for c in log.channels.values()) == len(part)


def test_killed_writer_leaves_a_readable_prefix(tmp_path: Path) -> None:
    entries = synthetic_flight()
    feed, path = tmp_path / "feed.pickle", tmp_path / "killed.mcap"
    feed.write_bytes(pickle.dumps(entries))
    script = (
        "import os, pickle, sys\n"
        "from pathlib import Path\n"
        "from sil.logs.recording import FlightRecorder\n"
        "entries = pickle.loads(Path(sys.argv[1]).read_bytes())\n"
        "rec = FlightRecorder(Path(sys.argv[2]), metadata={'run': {'k': 'v'}}, n_uavs=3,\n"
        "                     chunk_size=32 * 1024)\n"
        "for topic, t, payload in entries:\n"
        "    rec.write(topic, t, payload)\n"
        "os._exit(1)\n"
    )
    out = subprocess.run([sys.executable, "-c", script, str(feed), str(path)], cwd=WORK_DIR,
                         capture_output=True, text=True, timeout=120)
    assert out.returncode == 1, out.stderr
    log = read_log(path)
    assert log.truncated and log.metadata["run"] == {"k": "v"}
    part = list(log.messages(raw_topics()))
    assert len(part) > TICKS  # several chunks reached the disk
    reference = tmp_path / "reference.mcap"
    record(reference, entries, metadata={"run": {"k": "v"}}, attachments={},
           formation_offsets_m=None, chunk_size=32 * 1024)
    full = list(read_log(reference).messages(raw_topics()))
    assert len(part) < len(full) and part == full[: len(part)]


@pytest.mark.parametrize(
    ("content", "message"),
    [
        (b"", "is not an MCAP file"),
        (b"hello, I am a text file\n", "is not an MCAP file"),
        (bytes(range(256)) * 8, "is not an MCAP file"),
        (b"\x89MCAP0\r\n" + b"\xff" * 64, "corrupt"),
    ],
)
def test_non_mcap_files_raise_log_error(tmp_path: Path, content: bytes, message: str) -> None:
    path = tmp_path / "bad.mcap"
    path.write_bytes(content)
    with pytest.raises(LogError, match=message) as info:
        read_log(path)
    assert "\n" not in str(info.value)


def test_missing_file_raises_log_error(tmp_path: Path) -> None:
    with pytest.raises(LogError, match="cannot read"):
        read_log(tmp_path / "nope.mcap")


def test_mcap_from_another_tool_raises_log_error(tmp_path: Path) -> None:
    path = tmp_path / "other.mcap"
    with open(path, "wb") as f:
        writer = Writer(f)
        writer.start()
        writer.add_metadata("run", {"tool": "someone else"})
        schema = writer.register_schema("x", "jsonschema", b"{}")
        channel = writer.register_channel("/x", "json", schema)
        writer.add_message(channel, 1, b"{}", 1)
        writer.finish()
    with pytest.raises(LogError, match="was not written by formation-sil"):
        read_log(path)


def test_mcap_reader_and_protobuf_decoder_factory_read_the_log(flight) -> None:
    jsonschema = pytest.importorskip("jsonschema")
    path, _, _ = flight
    kinds: dict[str, str] = {}
    validators: dict[int, object] = {}
    with open(path, "rb") as f:
        reader = make_reader(f, validate_crcs=True, decoder_factories=[DecoderFactory()])
        for schema, channel, message in reader.iter_messages():
            if channel.message_encoding == "json":
                if schema.id not in validators:
                    validators[schema.id] = jsonschema.Draft202012Validator(
                        json.loads(schema.data))
                validator = validators[schema.id]
                validator.validate(json.loads(message.data))  # type: ignore[attr-defined]
                kinds[channel.topic] = "json"
            assert message.log_time == message.publish_time
        protobuf = [t for t, c in read_log(path).channels.items() if c.message_encoding != "json"]
        for schema, channel, _, decoded in reader.iter_decoded_messages(topics=protobuf):
            kinds[channel.topic] = type(decoded).DESCRIPTOR.full_name
            assert schema.name == kinds[channel.topic]
    assert kinds["/uav/1/state"] == "sil.VehicleState"
    assert kinds["/scene"] == "foxglove.SceneUpdate"
    assert kinds["/formation/distances"] == "json"
    assert len(kinds) == len(read_log(path).channels)


def test_decode_rejects_unknown_schemas() -> None:
    with pytest.raises(LogError, match="no decoder"):
        decode(LogMessage("/x", 0, "other.Thing", b""))
    with pytest.raises(LogError, match="invalid JSON"):
        decode(LogMessage("/x", 0, "formation_sil.X", b"{", "json"))


def test_recorder_errors(tmp_path: Path) -> None:
    with pytest.raises(RecordingError, match="cannot write the flight log") as info:
        FlightRecorder(tmp_path / "no" / "such" / "dir.mcap", metadata={}, n_uavs=1)
    assert isinstance(info.value, OSError) and "\n" not in str(info.value)
    # A full disk is one line too (tests/sil/logs/test_disk_full.py fills a real one); a
    # device such as /dev/full is not a log: refused, and left where it is
    # (tests/sil/logs/test_log_paths.py).
    with pytest.raises(ValueError, match="chunk_size"):
        FlightRecorder(tmp_path / "x.mcap", metadata={}, n_uavs=1, chunk_size=64 << 20)
    with pytest.raises(ValueError, match="shape"):
        FlightRecorder(tmp_path / "x.mcap", metadata={}, n_uavs=2, formation_offsets_m=OFFSETS)
    with pytest.raises(ValueError, match="reserved"):
        FlightRecorder(tmp_path / "x.mcap", metadata={"formation-sil": {}}, n_uavs=1)
    rec = FlightRecorder(tmp_path / "x.mcap", metadata={}, n_uavs=1)
    payload = state_of(1, 0).SerializeToString()
    for topic in ("uav/2/state", "uav/1/position", "/uav/1/state", "sil/run/clock"):
        with pytest.raises(ValueError):
            rec.write(topic, 0, payload)
    with pytest.raises(ValueError, match=">= 0"):
        rec.write("uav/1/state", -1, payload)
    rec.write("uav/1/state", 0, payload)
    rec.event(0.5, "failsafe", "UAV 1 lost its controller", uav=1)
    rec.close()
    rec.close()  # idempotent
    with pytest.raises(ValueError, match="closed"):
        rec.write("uav/1/state", 1, payload)
    log = read_log(tmp_path / "x.mcap")
    (event,) = map(decode, log.messages(["/event"]))
    assert (event.kind, event.uav, event.time_s) == ("failsafe", 1, 0.5)
    (line,) = map(decode, log.messages(["/log"]))
    assert line.level == line.WARNING and "lost its controller" in line.message
    assert "/formation/distances" not in log.channels  # one UAV: no pairs


def test_bad_attitude_frame_is_logged_as_invalid(tmp_path: Path) -> None:
    path = tmp_path / "bad_frame.mcap"
    with FlightRecorder(path, metadata={}, n_uavs=1) as rec:
        rec.write("uav/1/attitude_target", 0,
                  MavlinkFrame(tick=0, uav=1, frame=b"\xfd\x00junk").SerializeToString())
    (d,) = map(decode, read_log(path).messages(["uav1/attitude_target/decoded"]))
    assert d["valid"] is False and d["error"]


def test_state_write_cost(tmp_path: Path, flight, capsys: pytest.CaptureFixture[str]) -> None:
    """Measures (does not assert) the cost of one state write with its derived views."""
    _, _, entries = flight
    rec = FlightRecorder(tmp_path / "cost.mcap", metadata={}, n_uavs=N_UAVS,
                         formation_offsets_m=OFFSETS)
    costs: dict[str, list[float]] = {"state": [], "attitude_target": []}
    for rep in range(5):  # 1000 ticks
        for topic, _, payload in entries:
            if topic == "event":
                continue
            tick = _tick_of(topic, payload) + rep * TICKS
            payload = _with_tick(topic, payload, tick)
            start = time.perf_counter()
            rec.write(topic, tick * DT_NS, payload)
            elapsed = time.perf_counter() - start
            kind = topic.rsplit("/", 1)[-1]
            if kind in costs:
                costs[kind].append(elapsed * 1e6)
    rec.close()
    with capsys.disabled():
        for kind, values in costs.items():
            v = np.array(values)
            print(f"\n{kind} write: mean {v.mean():.1f} µs, median {np.median(v):.1f} µs, "
                  f"p99 {np.percentile(v, 99):.1f} µs, max {v.max():.0f} µs (n={v.size})")
        size = (tmp_path / "cost.mcap").stat().st_size
        print(f"1000-tick log: {size / 1024:.0f} KiB; 200-tick test log: "
              f"{flight[0].stat().st_size / 1024:.0f} KiB")


def _with_tick(topic: str, payload: bytes, tick: int) -> bytes:
    kind = topic.rsplit("/", 1)[-1]
    cls = {"state": VehicleState, "attitude_target": MavlinkFrame, "diag": ControllerDiagnostics,
           "timing": Timing, "clock": Clock, "inputs": VehicleInputs, "heartbeat": Heartbeat}[kind]
    message = cls.FromString(payload)
    message.tick = tick
    return message.SerializeToString()


def test_flush_makes_everything_readable_before_close(tmp_path: Path) -> None:
    path = tmp_path / "flushed.mcap"
    rec = FlightRecorder(path, metadata={}, n_uavs=1)
    rec.write("uav/1/state", 0, state_of(1, 0).SerializeToString())
    rec.flush()
    log = read_log(path)
    assert log.truncated and [m.topic for m in log.messages(["/uav/1/state"])] == ["/uav/1/state"]
    rec.close()
    assert not read_log(path).truncated
    assert os.path.getsize(path) > 0
