"""One UAV's formation controller as C: the TS tick (IMPC or RMPC with the consensus term of
eq. 8 and eq. 18-20) and the RS step, every constant computed here and written as C.

:func:`controller_c` writes one translation unit that, compiled with ``dense_qp_core.c`` and
``c_controller_core.c`` (:func:`core_sources`), implements the API of ``c_controller_core.h``::

    void ctl_reset(ctl_t *c);                                   hover start
    int  ctl_ts_tick(ctl_t *c, state[12], reference[7], neighbours[6 K], present[K],
                     target[8], diagnostics);                   TranslationalController.step
    int  ctl_rs_step(ctl_t *c, state[12], target[8], torques[3]);  AttitudeController.step

with the two MPCs' constants (:func:`controller.c_export.problem_c`: the condensed Hessian, its
factor, the prediction and constraint matrices, with IMPC ``S_inf`` of Theorem 1 inside them),
the models' output matrices, the bounds, ``m g``, ``U1_max``, the periods and this UAV's
consensus constants (:class:`NeighbourConsensus`), each double with its bits.  The C does the
library's arithmetic in its order; compiled with :data:`CFLAGS`, its targets and torques are the
Python controller's, bit for bit on the machine of ``tests/controller/test_c_controller.py``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from controller.attitude import AttitudeController
from controller.c_export import c_array, c_double, problem_c
from controller.consensus import FormationGraph
from controller.mpc import IncrementalMpc
from controller.translational import TranslationalController

__all__ = ["CFLAGS", "CORE_FILES", "NeighbourConsensus", "controller_c", "core_sources"]

#: The hand-written C the generated unit is compiled with (beside this module).
CORE_FILES = ("dense_qp_core.c", "dense_qp_core.h", "c_controller_core.c", "c_controller_core.h")
#: How the C must be compiled for the library's results: C99, plain IEEE double in the source's
#: order (no contraction into fused multiply-adds, no fast-math).
CFLAGS = ("-std=c99", "-O2", "-ffp-contract=off", "-fno-fast-math")
#: Limits of ``c_controller_core.h``.
MAX_NEIGHBOURS, MAX_DELAY, MAX_TS_STATES, MAX_SLACKS = 32, 8, 32, 16


def core_sources() -> dict[str, Path]:
    """The hand-written C files (:data:`CORE_FILES`) by name."""
    here = Path(__file__).resolve().parent
    return {name: here / name for name in CORE_FILES}


@dataclass(frozen=True)
class NeighbourConsensus:
    """Eq. (8) as one UAV computes it: ``u_c,i = -k sum_j e_ij ((p_i - p_j) - (p_i* - p_j*))``
    over its neighbours ``j``.

    Attributes
    ----------
    neighbours : tuple of int
        The neighbours' indices (0-based), in the order the C reads their states.
    weights : ndarray of shape (K,)
        ``e_ij``.
    offsets_m : ndarray of shape (K, 3)
        ``p_j*``.
    own_offset_m : ndarray of shape (3,)
        ``p_i*``.
    gains_n_per_m : ndarray of shape (3,)
        ``k = (k_x, k_y, k_z)``.
    degree : float
        ``sum_j e_ij`` with every neighbour present.
    anchor_m : ndarray of shape (3,)
        ``deg_i p_i* - sum_j e_ij p_j*`` with every neighbour present (as
        :class:`~controller.consensus.FormationGraph` computes it).
    """

    neighbours: tuple[int, ...]
    weights: np.ndarray
    offsets_m: np.ndarray
    own_offset_m: np.ndarray
    gains_n_per_m: np.ndarray
    degree: float
    anchor_m: np.ndarray

    @classmethod
    def of(cls, graph: FormationGraph, index: int) -> NeighbourConsensus:
        """UAV ``index``'s (0-based) part of ``graph``."""
        E = np.asarray(graph.adjacency, dtype=float)
        P = np.asarray(graph.offsets_m, dtype=float)
        neighbours = graph.neighbours(index)
        # the very expressions of FormationGraph.__post_init__, so the bits are its own
        anchor = E.sum(axis=1)[:, None] * P - E @ P
        return cls(
            neighbours=neighbours,
            weights=E[index, list(neighbours)].copy(),
            offsets_m=P[list(neighbours)].reshape(len(neighbours), 3).copy(),
            own_offset_m=P[index].copy(),
            gains_n_per_m=np.asarray(graph.gains_n_per_m, dtype=float).copy(),
            degree=float(E[index].sum()),
            anchor_m=anchor[index].copy(),
        )


def controller_c(ts: TranslationalController, rs: AttitudeController,
                 consensus: NeighbourConsensus) -> str:
    """The C translation unit of one UAV's controller (module docstring).

    Parameters
    ----------
    ts : TranslationalController
        Its TS law (IMPC or RMPC, with or without an inner loop), solver ``"active-set"``.
    rs : AttitudeController
        Its RS (solver ``"active-set"``).
    consensus : NeighbourConsensus
        Its neighbours in eq. (8).

    Returns
    -------
    str
        C99 source; include path: the directory of :func:`core_sources`.

    Raises
    ------
    ValueError
        A controller without the native kernel (another solver, or a QP beyond the native
        solver's size), or sizes beyond ``c_controller_core.h``'s limits.
    """
    ts_mpc, rs_mpc = _native(ts.mpc, "TS"), _native(rs.mpc, "RS")
    plant = ts_mpc.model.plant
    n_x, n_y = plant.n_states, plant.n_outputs
    delay = 0 if ts.inner_loop is None else ts.inner_loop.delay_ticks(ts.period_s)
    k = len(consensus.neighbours)
    _check(n_x <= MAX_TS_STATES and n_y == 3 and ts_mpc.model.n_inputs == 3,
           f"a TS model of {n_x} states and {n_y} outputs")
    _check(n_x == (6 if ts.inner_loop is None else 8 + 2 * delay), "a TS model's extra states")
    _check(delay <= MAX_DELAY, f"an inner-loop delay of {delay} ticks")
    _check(k <= MAX_NEIGHBOURS, f"{k} neighbours")
    for mpc in (ts_mpc, rs_mpc):
        n_s = 0 if mpc.soft is None else mpc.soft.n_slacks
        _check(n_s <= MAX_SLACKS, f"{n_s} soft states")
    _check(rs_mpc.model.plant.n_states == 6 and rs_mpc.model.plant.n_outputs == 3,
           "an RS model other than the hover model's")
    uavs = [str(j + 1) for j in consensus.neighbours] + ["-1"] * (MAX_NEIGHBOURS - k)
    parts = [
        "/* Generated by controller.c_controller: one UAV's formation controller, its constants\n"
        " * computed by the library (compile with c_controller_core.c and dense_qp_core.c).\n"
        f" * TS: {ts_mpc.tuning.kind}, T_T = {ts.period_s} s, inner loop: {ts.inner_loop}\n"
        f" * RS: {rs_mpc.tuning.kind}, T_R = {rs.period_s} s\n"
        f" * neighbours (UAV numbers): {[j + 1 for j in consensus.neighbours]} */\n",
        "#include <math.h>\n#include <stddef.h>\n\n"
        '#include "dense_qp_core.h"\n#include "c_controller_core.h"\n',
        problem_c(ts_mpc.kernel, "ts_problem"),
        problem_c(rs_mpc.kernel, "rs_problem"),
        c_array("ts_C", plant.C),
        *_bounds("ts", ts_mpc),
        c_array("rs_C", rs_mpc.model.plant.C),
        *_bounds("rs", rs_mpc),
        c_array("weights", consensus.weights),
        c_array("offsets", consensus.offsets_m),
        c_array("own_offset", consensus.own_offset_m),
        c_array("anchor", consensus.anchor_m),
        c_array("gains", consensus.gains_n_per_m),
        "static const ctl_config_t config = {\n"
        f"    .ts = &ts_problem, .n_x = {n_x}, .n_y = {n_y}, .ts_C = ts_C,\n"
        "    .ts_u_min = ts_u_min, .ts_u_max = ts_u_max, .ts_du_max = ts_du_max,\n"
        f"    .period_ts = {c_double(ts.period_s)},\n"
        f"    .inner_loop = {int(ts.inner_loop is not None)}, .delay = {delay},\n"
        f"    .mg = {c_double(ts.params.hover_thrust_n)},"
        f" .thrust_max = {c_double(ts.params.max_thrust_n)},\n"
        f"    .tan_tilt_max = {c_double(math.tan(ts.limits.max_tilt_rad))},\n"
        f"    .n_neighbours = {k}, .weights = weights, .offsets = offsets,\n"
        f"    .own_offset = own_offset, .degree = {c_double(consensus.degree)},"
        " .anchor = anchor, .gains = gains,\n"
        "    .rs = &rs_problem, .rs_C = rs_C,\n"
        "    .rs_u_min = rs_u_min, .rs_u_max = rs_u_max, .rs_du_max = rs_du_max,\n};\n",
        f"const int ctl_neighbour_count = {k};\n"
        f"const int ctl_neighbour_uav[CTL_MAX_NEIGHBOURS] = {{{', '.join(uavs)}}};\n"
        f"const double ctl_ts_period_s = {c_double(ts.period_s)};\n"
        f"const double ctl_rs_period_s = {c_double(rs.period_s)};\n"
        "const int ctl_ts_diagnostics_size = CTL_TS_DIAGNOSTICS_HEAD + "
        f"{0 if ts_mpc.soft is None else ts_mpc.soft.n_slacks};\n",
        _API,
    ]
    return "\n".join(parts)


_API = """\
void ctl_reset(ctl_t *c) { ctl_core_reset(c, &config); }

int ctl_ts_tick(ctl_t *c, const double state[CTL_STATE_SIZE],
                const double reference[CTL_REFERENCE_SIZE], const double *neighbours,
                const int *present, double target[CTL_TARGET_SIZE], double *diagnostics) {
    return ctl_core_ts_tick(c, state, reference, neighbours, present, target, diagnostics);
}

int ctl_rs_step(ctl_t *c, const double state[CTL_STATE_SIZE],
                const double target[CTL_TARGET_SIZE], double torques[3]) {
    return ctl_core_rs_step(c, state, target, torques);
}
"""


def _native(mpc: IncrementalMpc, side: str) -> IncrementalMpc:
    """``mpc`` if it ticks natively (its constants are what the C runs)."""
    _check(mpc.kernel is not None, f"a {side} MPC without the native kernel (solver "
           f"{mpc.solver_name!r}; the C controller needs 'active-set')")
    return mpc


def _bounds(prefix: str, mpc: IncrementalMpc) -> list[str]:
    """The input and increment bounds of ``mpc`` (what a failed tick saturates to)."""
    lim = mpc.limits
    return [c_array(f"{prefix}_u_min", lim.input_min), c_array(f"{prefix}_u_max", lim.input_max),
            c_array(f"{prefix}_du_max", lim.input_step_max)]


def _check(condition: bool, what: str) -> None:
    if not condition:
        raise ValueError(f"the C controller does not support {what}")
