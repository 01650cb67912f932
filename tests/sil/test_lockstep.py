"""The two sides of a lockstep tick as functions: the fleet's envelope check, a controller fed the
world's state batch, and the world's nested bundle of step reports."""

from __future__ import annotations

import numpy as np
import pytest

from controller.tunings import get_tuning
from sil.run.envelope import (
    POSITION_ENVELOPE_M,
    TILT_ENVELOPE_RAD,
    TRACKING_ENVELOPE_M,
    fleet_out_of_bounds,
    state_out_of_bounds,
)
from sil.run.lockstep import ControllerCore
from sil.run.protocol import NESTED_BUNDLE, bundle_payload, split_bundle
from sil.run.scenario_files import load_case


def _first_by_rows(states: np.ndarray, refs: np.ndarray, tracked: np.ndarray) -> tuple[int, str]:
    for i, state in enumerate(states):
        reason = state_out_of_bounds(state, refs[i] if tracked[i] else None)
        if reason:
            return i, reason
    return -1, ""


def _fleet(n: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    states = rng.normal(0.0, 0.3, (n, 12))
    refs = states[:, :3] + rng.normal(0.0, 1.0, (n, 3))
    return states, refs


@pytest.mark.parametrize(
    "fault",
    ["none", "nan", "tilt", "position", "diverged", "diverged-in-failsafe", "at-the-threshold"],
)
def test_fleet_envelope_gives_the_per_vehicle_verdict_of_the_first_vehicle_out(fault: str) -> None:
    rng = np.random.default_rng(7)
    states, refs = _fleet(6, rng)
    tracked = np.ones(6, dtype=bool)
    if fault == "nan":
        states[4, 10] = np.nan
    elif fault == "tilt":
        states[2, 7] = -1.01 * TILT_ENVELOPE_RAD
        states[5, 6] = 2.0 * TILT_ENVELOPE_RAD  # a later vehicle out too: the first is named
    elif fault == "position":
        states[3, 1] = 1.5 * POSITION_ENVELOPE_M
        refs[3] = states[3, :3]
    elif fault in ("diverged", "diverged-in-failsafe"):
        refs[1] = states[1, :3] + [0.0, TRACKING_ENVELOPE_M + 0.5, 0.0]
        tracked[1] = fault == "diverged"
    elif fault == "at-the-threshold":  # a hair beyond 50 m: the exact test decides
        refs[0] = states[0, :3] + [0.0, 0.0, np.nextafter(TRACKING_ENVELOPE_M, np.inf)]
    expected = _first_by_rows(states, refs, tracked)
    assert fleet_out_of_bounds(states, refs, tracked) == expected
    assert (expected[0] == -1) == (fault in ("none", "diverged-in-failsafe"))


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
