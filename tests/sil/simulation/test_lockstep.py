"""The two sides of a lockstep tick as functions: the fleet's envelope check, a controller fed the
world's state batch, and the world's nested bundle of step reports; and ``sil run`` with one
vehicle out of its envelope or into the ground (the others fly on)."""

from __future__ import annotations

import json
import re
from pathlib import Path

import numpy as np
import pytest
from sil_processes import Processes

from controller.tunings import get_tuning
from sil.experiment.scenario_files import SCENARIO_DIR, load_case
from sil.logs.reader import read_log
from sil.simulation.controller_core import ControllerCore
from sil.simulation.envelope import (
    POSITION_ENVELOPE_M,
    TILT_ENVELOPE_RAD,
    TRACKING_ENVELOPE_M,
    fleet_out_of_bounds,
    state_out_of_bounds,
)
from sil.wire.messages import RunEvent, VehicleState
from sil.wire.protocol import NESTED_BUNDLE, bundle_payload, split_bundle


def _out_by_rows(states: np.ndarray, refs: np.ndarray, tracked: np.ndarray
                 ) -> list[tuple[int, str]]:
    verdicts = [(i, state_out_of_bounds(state, refs[i] if tracked[i] else None))
                for i, state in enumerate(states)]
    return [(i, reason) for i, reason in verdicts if reason]


def _fleet(n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    states = rng.normal(0.0, 0.3, (n, 12))
    refs = states[:, :3] + rng.normal(0.0, 1.0, (n, 3))
    return states, refs


@pytest.mark.parametrize(
    "fault",
    ["none", "nan", "tilt", "position", "diverged", "diverged-in-failsafe", "at-the-threshold"],
)
def test_fleet_envelope_gives_the_per_vehicle_verdict_of_every_vehicle_out(fault: str) -> None:
    rng = np.random.default_rng(7)
    states, refs = _fleet(6, rng)
    tracked = np.ones(6, dtype=bool)
    if fault == "nan":
        states[4, 10] = np.nan
    elif fault == "tilt":
        states[2, 7] = -1.01 * TILT_ENVELOPE_RAD
        states[5, 6] = 2.0 * TILT_ENVELOPE_RAD  # a later vehicle out too: both are named
    elif fault == "position":
        states[3, 1] = 1.5 * POSITION_ENVELOPE_M
        refs[3] = states[3, :3]
    elif fault in ("diverged", "diverged-in-failsafe"):
        refs[1] = states[1, :3] + [0.0, TRACKING_ENVELOPE_M + 0.5, 0.0]
        tracked[1] = fault == "diverged"
    elif fault == "at-the-threshold":  # a hair beyond 50 m: the exact test decides
        refs[0] = states[0, :3] + [0.0, 0.0, np.nextafter(TRACKING_ENVELOPE_M, np.inf)]
    expected = _out_by_rows(states, refs, tracked)
    assert fleet_out_of_bounds(states, refs, tracked) == expected
    assert (not expected) == (fault in ("none", "diverged-in-failsafe"))
    assert len(expected) == (2 if fault == "tilt" else 1 if expected else 0)
    # A vehicle already out (crashed) is not checked again.
    checked = np.ones(6, dtype=bool)
    checked[[i for i, _ in expected]] = False
    assert fleet_out_of_bounds(states, refs, tracked, checked) == []


def test_a_controller_fed_the_state_batch_sends_what_it_sends_fed_its_neighbours() -> None:
    scenario, tuning = load_case(2), get_tuning("default")
    n = 5
    by_rows = [ControllerCore(i, n, scenario, tuning, "impc") for i in (1, 4)]
    by_batch = [ControllerCore(i, n, scenario, tuning, "impc") for i in (1, 4)]
    rng = np.random.default_rng(3)
    initial = scenario.initial_positions(n)
    for tick in range(40):
        states = np.zeros((n, 12))
        states[:, :3] = initial + rng.normal(0.0, 0.2, (n, 3))
        states[:, 3:] = rng.normal(0.0, 0.05, (n, 9))
        for rows, batch in zip(by_rows, by_batch, strict=True):
            a = rows.on_tick(tick, {j: states[j - 1].copy() for j in rows.sources})
            b = batch.on_state_batch(tick, states)
            # every publication but the wall-clock timing, bit for bit
            assert [(p.topic, p.payload) for p in a if not p.topic.endswith("timing")] == [
                (p.topic, p.payload) for p in b if not p.topic.endswith("timing")
            ]


def test_a_nested_bundle_is_flattened_in_order_or_skipped_whole() -> None:
    reports = bundle_payload([("uav/1/inputs", 6, b"a"), ("event", 6, b"b")])
    wire = bundle_payload(
        [(NESTED_BUNDLE, 7, reports), ("clock", 7, b"c"), ("states", 7, b"d")]
    )
    assert split_bundle(wire) == [
        ("uav/1/inputs", 6, b"a"), ("event", 6, b"b"), ("clock", 7, b"c"), ("states", 7, b"d"),
    ]
    assert split_bundle(wire, nested=False) == [("clock", 7, b"c"), ("states", 7, b"d")]


# ---------------------------------------------------------------- a vehicle lost, the others on
def _scenario_with_impulse(tmp_path: Path, uav: int, start_s: float,
                           acceleration_m_s2: list[float]) -> Path:
    """Case 1, 12 s, with one impulse (1 s) on UAV ``uav`` alone."""
    text = (SCENARIO_DIR / "case1.toml").read_text().replace("duration_s = 40.0",
                                                            "duration_s = 12.0")
    text += ("\n[disturbance]\nconstant = [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]\n\n"
             f"[[disturbance.impulse]]\nstart_s = {start_s}\nend_s = {start_s + 1.0}\n"
             f"acceleration_m_s2 = {acceleration_m_s2}\nuavs = [{uav}]\n")
    path = tmp_path / f"impulse-on-{uav}.toml"
    path.write_text(text)
    return path


def _events(log: Path) -> list[RunEvent]:
    return [RunEvent.FromString(m.data) for m in read_log(log).messages(["event"])]


def _states(log: Path, uav: int) -> list[VehicleState]:
    return [VehicleState.FromString(m.data) for m in read_log(log).messages([f"uav/{uav}/state"])]


def _position(state: VehicleState) -> tuple[float, float, float]:
    return (state.x, state.y, state.z)


def test_a_vehicle_thrown_out_of_its_envelope_crashes_alone_and_the_others_fly_on(
    procs: Processes, tmp_path: Path
) -> None:
    """Issue 15, 4: a per-UAV impulse throws UAV 3 50 m off its reference; it is taken out (one
    event, disarmed, frozen, flagged), UAVs 1 and 2 fly the scenario to its end without it in
    their consensus; the run says so and exits 1; the distributed run is the in-process one."""
    scenario = _scenario_with_impulse(tmp_path, 3, 3.0, [0.0, 150.0, 0.0])
    logs = {how: tmp_path / f"{how}.mcap" for how in ("inprocess", "distributed")}
    runs = {how: procs.run(how, "run", "--scenario", str(scenario), "--log", str(log), "--json",
                           *(["--inprocess"] if how == "inprocess" else []), timeout_s=90)
            for how, log in logs.items()}
    for how, run in runs.items():
        assert run.popen.returncode == 1, (how, run.stderr())
        summary = json.loads(run.stdout())
        assert summary["completed"], summary["stop_reason"]
        assert list(summary["crashed"]) == ["3"]
        assert summary["crashed"]["3"].startswith("diverged: "), summary["crashed"]
        assert [u["rms_tracking_m"] < 0.3 for u in summary["uavs"]] == [True, True, False]
    log = logs["distributed"]
    crashes = [e for e in _events(log) if e.kind == "crashed"]
    assert [(e.uav, e.text) for e in crashes] == [(3, summary["crashed"]["3"])]
    assert (_events(log)[-1].kind, _events(log)[-1].text) == ("end", "completed")
    ticks = round(12.0 / 0.05)
    crashed_at = round(crashes[0].time_s / 0.05)
    lost = _states(log, 3)
    assert len(lost) == ticks and not any(s.crashed for s in lost[:crashed_at])
    assert all(s.crashed and _position(s) == _position(lost[crashed_at]) for s in lost[crashed_at:])
    assert np.all(np.isfinite(_position(lost[-1])))
    for uav in (1, 2):  # the others fly on to the end, never flagged
        flying = _states(log, uav)
        assert len(flying) == ticks and not any(s.crashed for s in flying)
        assert flying[-1].y - flying[crashed_at].y > 4.0  # the scenario's leg goes on in y
    # Every channel but the wall-clock timing is the in-process run's, bit for bit.
    for topic in ("/uav/1/attitude_target", "/uav/2/attitude_target", "/uav/3/state", "/event"):
        assert [m.data for m in read_log(logs["inprocess"]).messages([topic.strip("/")])] == [
            m.data for m in read_log(log).messages([topic.strip("/")])], topic


def test_with_fail_fast_the_first_crash_stops_the_run(procs: Processes, tmp_path: Path) -> None:
    scenario = _scenario_with_impulse(tmp_path, 3, 3.0, [0.0, 150.0, 0.0])
    log = tmp_path / "run.mcap"
    run = procs.run("run", "run", "--inprocess", "--fail-fast", "--scenario", str(scenario),
                    "--log", str(log), "--json")
    assert run.popen.returncode == 1, run.stderr()
    summary = json.loads(run.stdout())
    assert not summary["completed"] and summary["stop_reason"] == "fail-fast: UAV 3 crashed"
    assert len(_states(log, 1)) < round(4.0 / 0.05)


def test_a_vehicle_that_hits_the_ground_is_stopped_there_and_logged(
    procs: Processes, tmp_path: Path
) -> None:
    """Issue 15, 13: pushed down from 5 m, UAV 2 hits the ground (z = 0, ENU) at about 23 m/s:
    it stops there, on the ground and still, with one event giving its speed."""
    scenario = _scenario_with_impulse(tmp_path, 2, 5.0, [0.0, 0.0, -60.0])
    log = tmp_path / "run.mcap"
    run = procs.run("run", "run", "--inprocess", "--scenario", str(scenario), "--log",
                    str(log), "--json")
    assert run.popen.returncode == 1, run.stderr()
    crashes = [e for e in _events(log) if e.kind in ("crashed", "touchdown")]
    assert [(e.kind, e.uav) for e in crashes] == [("crashed", 2)]
    speed = float(re.match(r"hit the ground at ([0-9.]+) m/s", crashes[0].text).group(1))
    assert 15.0 < speed < 30.0, crashes[0].text
    states = _states(log, 2)
    hit = round(crashes[0].time_s / 0.05)
    assert min(s.z for s in states) >= 0.0  # never below the ground
    for s in states[hit + 1:]:
        assert s.crashed and (s.z, s.vx, s.vy, s.vz) == (0.0, 0.0, 0.0, 0.0)
    assert _states(log, 1)[-1].z > 9.0 and _states(log, 3)[-1].z > 9.0  # still flying
