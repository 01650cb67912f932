"""One UAV's controller generated as C (:mod:`controller.c_controller`), compiled by the machine's
compiler with the plain-C core, against the Python controller it was generated from: Case 2,
UAV 1 with its two neighbours, IMPC and RMPC, the ``default`` and ``paper`` tunings, over the
states of a real closed-loop flight.  Every TS target and every RS torque agrees within 1e-9
(bit for bit on this machine); a missing neighbour is left out as the Python companion leaves a
crashed one out; a non-finite input is refused with ``CTL_BAD_INPUT``, the last output held and
nothing changed."""

from __future__ import annotations

import functools
import os
import shutil
import subprocess
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest

from controller.attitude import AttitudeController
from controller.c_controller import CFLAGS, NeighbourConsensus, controller_c, core_sources
from controller.dense_qp import FAILED, SOFTENED, SOLVED, UNCONSTRAINED
from controller.inner_loop import InnerLoop
from controller.translational import TranslationalController
from controller.tunings import get_tuning
from interfaces.types import AttitudeTarget
from sil.experiment.scenario_files import load_case
from sil.simulation.closed_loop import fly_in_process
from sil.simulation.companion import Companion, translational_limits

BAD_INPUT = -1
TOLERANCE = 1e-9
UAV = 0  # UAV 1, the leader
#: Ticks of the trace where the C gets a non-finite input (the Python controller is not stepped).
NAN_STATE, NAN_NEIGHBOUR, NAN_REFERENCE = 100, 101, 102
#: Ticks where UAV 3 is missing: the Python companion leaves it out as crashed.
MISSING = range(150, 200)
MISSING_UAV = 2
#: The neighbours' positions as the trace gives them: the flight's, displaced [m] (the three
#: identical vehicles of an in-process flight hold the formation to a micrometre, which would
#: leave eq. (8) all but idle).
AMPLITUDE_M = np.array([[0.0, 0.0, 0.0], [0.3, -0.2, 0.05], [-0.25, 0.3, -0.05]])


def _displaced(states: np.ndarray) -> np.ndarray:
    """``states`` with the neighbours' positions moved by AMPLITUDE_M sin(2 pi k / 200)."""
    k = np.arange(states.shape[0])[:, None, None]
    out = states.copy()
    out[:, :, :3] += AMPLITUDE_M[None] * np.sin(2.0 * np.pi * k / 200.0)
    return out

#: Commands on stdin (doubles): 0 reset; 1 TS tick (state 12, reference 7, 6 per neighbour, one
#: presence flag per neighbour) -> status, target 8, diagnostics; 2 RS step (state 12, target 8)
#: -> status, torques 3.
HARNESS = r"""
#include <stdio.h>
#include "c_controller_core.h"
static int read_doubles(double *v, int n) {
    return fread(v, sizeof(double), (size_t)n, stdin) == (size_t)n;
}
int main(void) {
    ctl_t c;
    double op, state[12], reference[7], flags[CTL_MAX_NEIGHBOURS];
    double neighbours[6 * CTL_MAX_NEIGHBOURS];
    double target[8], diagnostics[CTL_TS_DIAGNOSTICS_HEAD + CTL_MAX_SLACKS], torques[3], status;
    int present[CTL_MAX_NEIGHBOURS], k = ctl_neighbour_count;
    ctl_reset(&c);
    while (read_doubles(&op, 1)) {
        if (op == 0.0) { ctl_reset(&c); continue; }
        if (op == 1.0) {
            if (!read_doubles(state, 12) || !read_doubles(reference, 7)
                || !read_doubles(neighbours, 6 * k) || !read_doubles(flags, k)) return 2;
            for (int j = 0; j < k; ++j) present[j] = flags[j] != 0.0;
            status = ctl_ts_tick(&c, state, reference, neighbours, present, target, diagnostics);
            fwrite(&status, sizeof(double), 1, stdout);
            fwrite(target, sizeof(double), 8, stdout);
            fwrite(diagnostics, sizeof(double), (size_t)ctl_ts_diagnostics_size, stdout);
        } else {
            if (!read_doubles(state, 12) || !read_doubles(target, 8)) return 2;
            status = ctl_rs_step(&c, state, target, torques);
            fwrite(&status, sizeof(double), 1, stdout);
            fwrite(torques, sizeof(double), 3, stdout);
        }
    }
    return 0;
}
"""


def _compiled(directory: Path, source: str) -> Path:
    """The harness built on ``source`` (the generated unit) with the core, by the machine's
    compiler with the library's flags (:data:`controller.c_controller.CFLAGS`)."""
    compiler = shutil.which(os.environ.get("CC", "cc")) or shutil.which("gcc")
    if compiler is None:
        pytest.fail("no C compiler (cc): .ci/run installs one")
    (directory / "controller.c").write_text(source)
    (directory / "harness.c").write_text(HARNESS)
    core, program = core_sources(), directory / "harness"
    subprocess.run([compiler, *CFLAGS, "-Wall", "-Wextra", "-Werror",
                    f"-I{core['c_controller_core.h'].parent}", str(directory / "harness.c"),
                    str(directory / "controller.c"), str(core["c_controller_core.c"]),
                    str(core["dense_qp_core.c"]), "-lm", "-o", str(program)],
                   check=True, capture_output=True, timeout=120)
    return program


@functools.cache
def _flight_states(tuning: str, kind: str) -> np.ndarray:
    """The states (K, 3, 12) of a 20 s Case 2 flight of three UAVs, the neighbours displaced
    (:func:`_displaced`)."""
    result = fly_in_process(load_case("2"), get_tuning(tuning), 3, kind, duration_s=20)
    assert result.completed and not result.crashed
    return _displaced(result.states)


_CODES = {"unconstrained": UNCONSTRAINED, "solved": SOLVED, "softened": SOFTENED}


@dataclass
class Trace:
    """The two controllers driven side by side: the C's input and Python's answers."""

    commands: list[np.ndarray] = field(default_factory=list)
    #: per TS command: Python's status (BAD_INPUT where the C should refuse), target, u_c,
    #: iterations, active rows
    ts: list[tuple[int, np.ndarray, np.ndarray, int, int]] = field(default_factory=list)
    #: per RS command: Python's status and torques
    rs: list[tuple[int, np.ndarray]] = field(default_factory=list)
    n_slacks: int = 0
    n_neighbours: int = 0


def _target_array(target: AttitudeTarget) -> np.ndarray:
    return np.array([target.roll_rad, target.pitch_rad, target.yaw_rad, target.roll_rate_rad_s,
                     target.pitch_rate_rad_s, target.yaw_rate_rad_s, target.thrust_n,
                     target.max_thrust_n])


def _rs_code(solution_status: str) -> int:
    return _CODES.get(solution_status, FAILED)


def _trace(tuning_name: str, kind: str, states: np.ndarray,
           inner_loop: InnerLoop | None = None) -> tuple[str, Trace]:
    """The generated C of UAV 1 and the trace of its Python twin over ``states`` (its TS law
    with ``inner_loop`` instead of the tuning's, if given)."""
    scenario, tuning = load_case("2"), get_tuning(tuning_name)
    companion = Companion(UAV, 3, scenario, tuning, kind, "active-set")
    if inner_loop is not None:
        companion.law = TranslationalController(
            scenario.nominal, tuning.translational(kind), translational_limits(scenario, tuning),
            "active-set", inner_loop)
    rs = AttitudeController(scenario.nominal, tuning.rotational(kind),
                            scenario.limits.attitude_limits())
    consensus = NeighbourConsensus.of(companion.graph, UAV)
    source = controller_c(companion.law, rs, consensus)  # type: ignore[arg-type]
    trace = Trace(n_slacks=len(companion.law.mpc.soft_state_names),  # type: ignore[attr-defined]
                  n_neighbours=len(consensus.neighbours))
    last_target = AttitudeTarget.level(scenario.nominal.hover_thrust_n,
                                       scenario.nominal.max_thrust_n)
    last_torques = np.zeros(3)
    for k in range(states.shape[0]):
        own = states[k, UAV].copy()
        t = k * tuning.translational_period_s
        reference = scenario.trajectory.sample(t, companion.offset_m)
        ref = np.concatenate((reference.position_m, reference.velocity_m_s, [0.0]))
        crashed = np.zeros(3, dtype=bool)
        crashed[MISSING_UAV] = k in MISSING
        neighbours = np.array([states[k, j, :6] for j in consensus.neighbours])
        present = ~crashed[list(consensus.neighbours)]
        neighbours[~present] = np.nan  # a neighbour left out is not read
        bad = k in (NAN_STATE, NAN_NEIGHBOUR, NAN_REFERENCE)
        if k == NAN_STATE:
            own[4] = np.nan
        elif k == NAN_NEIGHBOUR:
            neighbours[1, 5] = np.nan
        elif k == NAN_REFERENCE:
            ref[0] = np.inf
        trace.commands.append(np.concatenate(([1.0], own, ref, neighbours.ravel(),
                                              present.astype(float))))
        if bad:
            trace.ts.append((BAD_INPUT, _target_array(last_target), np.zeros(3), 0, 0))
        else:
            out = companion.tick(k, own, states[k, :, :3], crashed if crashed.any() else None)
            last_target = out.target
            d = out.diagnostics
            code = _CODES.get(d.status, FAILED)
            trace.ts.append((code, _target_array(out.target), out.consensus_n,
                             d.iterations, d.active_constraints))
        # the RS on the same state and the target of this tick (held on a refused one)
        trace.commands.append(np.concatenate(([2.0], own, _target_array(last_target))))
        if k == NAN_STATE:
            trace.rs.append((BAD_INPUT, last_torques))
        else:
            torques, solution = rs.step(own, last_target)
            last_torques = torques
            trace.rs.append((_rs_code(solution.status.split(":")[0]), torques))
    return source, trace


def _run(program: Path, trace: Trace) -> tuple[list[np.ndarray], list[np.ndarray]]:
    """The C's answers to the trace's commands: TS records and RS records."""
    done = subprocess.run([str(program)], input=np.concatenate(trace.commands).tobytes(),
                          capture_output=True, timeout=120, check=True)
    out = np.frombuffer(done.stdout, dtype=float)
    ts_width, rs_width = 1 + 8 + 11 + trace.n_slacks, 4
    ts, rs, at = [], [], 0
    for command in trace.commands:
        width = ts_width if command[0] == 1.0 else rs_width
        (ts if command[0] == 1.0 else rs).append(out[at:at + width])
        at += width
    assert at == out.size
    return ts, rs


#: The largest differences measured, per configuration (printed with -s).
LARGEST: dict[str, tuple[float, float]] = {}


@pytest.mark.parametrize(("tuning", "kind", "delay_s"), [
    ("default", "impc", None), ("default", "rmpc", None), ("paper", "impc", None),
    ("paper", "rmpc", None), ("default", "impc", 0.1), ("default", "rmpc", 0.1)])
def test_the_generated_c_commands_what_the_python_controller_commands(
        tmp_path: Path, tuning: str, kind: str, delay_s: float | None) -> None:
    """Over the trace, the tuning's TS law, and (``delay_s`` 0.1 s) one whose inner loop has a
    delay line of two TS ticks."""
    inner_loop = None if delay_s is None else InnerLoop(time_constant_s=0.08, delay_s=delay_s)
    source, trace = _trace(tuning, kind, _flight_states(tuning, kind), inner_loop)
    ts, rs = _run(_compiled(tmp_path, source), trace)
    ts_diff = rs_diff = 0.0
    for k, (record, (status, target, u_c, iterations, active)) in enumerate(
            zip(ts, trace.ts, strict=True)):
        assert record[0] == status, (k, record[0], status)
        # refused: the last target held; else eq. (18)-(20)'s target and eq. (8)'s u_c
        ts_diff = max(ts_diff, float(np.max(np.abs(record[1:9] - target))))
        if status != BAD_INPUT:
            diagnostics = record[9:]
            assert np.max(np.abs(diagnostics[5:8] - u_c)) <= TOLERANCE, k
            assert diagnostics[1] == iterations, k
            if status != SOFTENED:  # the library names no active rows of a soft QP
                assert diagnostics[2] == active, k
        assert np.all(np.isfinite(record))
    for k, (record, (status, torques)) in enumerate(zip(rs, trace.rs, strict=True)):
        assert record[0] == status, (k, record[0], status)
        rs_diff = max(rs_diff, float(np.max(np.abs(record[1:] - torques))))
    LARGEST[f"{tuning}/{kind}/{delay_s}"] = (ts_diff, rs_diff)
    print(f"{tuning}/{kind}/delay {delay_s}: largest |target difference| {ts_diff:.3g}, "
          f"largest |torque difference| {rs_diff:.3g}")
    assert ts_diff <= TOLERANCE and rs_diff <= TOLERANCE
    # the QP paths were exercised: constrained and softened TS ticks, constrained RS steps
    ts_statuses = {s for s, *_ in trace.ts}
    assert {SOLVED, SOFTENED, BAD_INPUT} <= ts_statuses, ts_statuses
    assert SOLVED in {s for s, _ in trace.rs}


def test_a_missing_neighbour_changes_the_consensus_as_python_leaves_it_out(
        tmp_path: Path) -> None:
    """Over the ticks where UAV 3 is missing, the C (given NaN for it) equals Python with it
    crashed, and differs from what it commands with UAV 3 present."""
    states = _flight_states("default", "impc")
    source, trace = _trace("default", "impc", states)
    ts, _ = _run(_compiled(tmp_path, source), trace)
    # the same ticks with UAV 3 present: a fresh Python companion over the same states
    scenario, tuning = load_case("2"), get_tuning("default")
    companion = Companion(UAV, 3, scenario, tuning, "impc", "active-set")
    with_it = []
    for k in range(max(MISSING) + 1):
        if k not in (NAN_STATE, NAN_NEIGHBOUR, NAN_REFERENCE):
            with_it.append((k, companion.tick(k, states[k, UAV], states[k, :, :3])))
    present_u_c = {k: out.consensus_n for k, out in with_it}
    left_out = 0.0
    for k in MISSING:
        u_c = ts[k][9 + 5:9 + 8]
        assert np.max(np.abs(u_c - trace.ts[k][2])) <= TOLERANCE
        assert np.max(np.abs(ts[k][1:9] - trace.ts[k][1])) <= TOLERANCE
        left_out = max(left_out, float(np.max(np.abs(u_c - present_u_c[k]))))
    assert left_out > 1e5 * TOLERANCE  # UAV 3 was really left out: u_c differs by this [N]


def test_non_finite_inputs_are_refused_and_change_nothing(tmp_path: Path) -> None:
    """NaN in the state, in a present neighbour or an infinite reference: CTL_BAD_INPUT, the
    last target held, and the next tick equals Python's as if the refused one never came; the
    RS alike for a NaN state or target."""
    states = _flight_states("default", "impc")
    source, trace = _trace("default", "impc", states)
    ts, rs = _run(_compiled(tmp_path, source), trace)
    held = ts[NAN_STATE - 1][1:9]
    for k in (NAN_STATE, NAN_NEIGHBOUR, NAN_REFERENCE):
        assert ts[k][0] == BAD_INPUT and np.array_equal(ts[k][1:9], held)
        assert np.all(np.isfinite(ts[k]))
    assert rs[NAN_STATE][0] == BAD_INPUT
    assert np.array_equal(rs[NAN_STATE][1:], rs[NAN_STATE - 1][1:])
    after = NAN_REFERENCE + 1
    assert np.max(np.abs(ts[after][1:9] - trace.ts[after][1])) <= TOLERANCE
    # a NaN target to the RS, and a NaN state on the very first tick (nothing to hold but hover)
    nan_target = np.concatenate(([2.0], states[0, UAV], np.full(8, np.nan)))
    first = np.concatenate(([0.0], [1.0], np.full(12, np.nan), np.zeros(7),
                            np.zeros(6 * trace.n_neighbours), np.ones(trace.n_neighbours)))
    program = _compiled(tmp_path, source)
    done = subprocess.run([str(program)], input=np.concatenate((nan_target, first)).tobytes(),
                          capture_output=True, timeout=60, check=True)
    out = np.frombuffer(done.stdout, dtype=float)
    assert out[0] == BAD_INPUT and np.array_equal(out[1:4], np.zeros(3))
    scenario = load_case("2")
    hover = [0, 0, 0, 0, 0, 0, scenario.nominal.hover_thrust_n, scenario.nominal.max_thrust_n]
    assert out[4] == BAD_INPUT and np.array_equal(out[5:13], hover)
    assert np.all(np.isfinite(out))


def test_a_controller_without_the_native_kernel_is_refused() -> None:
    scenario, tuning = load_case("2"), get_tuning("default")
    companion = Companion(UAV, 3, scenario, tuning, "impc", "osqp")
    rs = AttitudeController(scenario.nominal, tuning.rotational("impc"),
                            scenario.limits.attitude_limits())
    with pytest.raises(ValueError, match="native kernel"):
        controller_c(companion.law, rs,  # type: ignore[arg-type]
                     NeighbourConsensus.of(companion.graph, UAV))
