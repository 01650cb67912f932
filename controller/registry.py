"""The formation controllers by name, each a TS law and its vehicles' RS loops.

- ``impc``: IMPC (the cost of eq. 30) on both sides, TS
  :class:`~controller.translational.TranslationalController`, RS
  :class:`~controller.attitude.AttitudeControllerBank`;
- ``rmpc``: the same with RMPC (the cost of eq. 14);
- ``smc``: the baseline of Case 1, TS :class:`~controller.smc.SlidingModePosition`, RS
  :class:`~controller.smc.SlidingModeAttitudeBank`.

The companions (:mod:`sil.simulation.companion`) and the worlds (:mod:`sil.simulation.fleet`)
make their controllers here, by name, and know nothing else of them.

Adding a controller takes one module and one line (as a RotorPy controller is one class after
its ``controller_template.py``):

1. write one module in ``controller/`` with a class for each side, meeting
   :class:`~controller.contract.TranslationalLaw` (``step`` from the state, the reference and
   ``u_c`` to an :class:`~interfaces.types.AttitudeTarget` and its
   :class:`~controller.contract.TickDiagnostics`; ``observe`` for a tick not answered) and
   :class:`~controller.contract.AttitudeLoops` (``step`` of every vehicle's torques, ``reset``,
   ``soft_state_names``), and a factory of each with the signatures of
   :data:`TranslationalFactory` and :data:`AttitudeFactory`;
2. add its line to :data:`CONTROLLERS`: ``"name": Controller(make_ts, make_rs)``.

``tests/controller/test_registry.py`` checks that every entry meets the contract and flies.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

from controller.attitude import AttitudeControllerBank, AttitudeLimits
from controller.contract import AttitudeLoops, TranslationalLaw
from controller.mpc_tuning import MpcKind
from controller.params import QuadrotorParams
from controller.qp_problem import SolverName
from controller.smc import SlidingModeAttitudeBank, SlidingModePosition
from controller.translational import TranslationalController, TranslationalLimits
from controller.tunings import Tuning

__all__ = [
    "CONTROLLERS",
    "CONTROLLER_KINDS",
    "AttitudeFactory",
    "Controller",
    "ControllerKind",
    "TranslationalFactory",
    "controller_named",
]

#: ``make(params, tuning, limits, solver)``: one UAV's TS law, from the nominal model, the
#: run's tuning (``T_T`` is its ``translational_period_s``), the TS bounds and the QP backend.
TranslationalFactory = Callable[
    [QuadrotorParams, Tuning, TranslationalLimits, SolverName], TranslationalLaw
]
#: ``make(params, tuning, limits, n, solver)``: the RS loops of ``n`` vehicles, from the nominal
#: model, the run's tuning (``T_R`` is its ``attitude_period_s``), the RS bounds and the backend.
AttitudeFactory = Callable[
    [QuadrotorParams, Tuning, AttitudeLimits, int, SolverName], AttitudeLoops
]
#: A name of :data:`CONTROLLERS`.
ControllerKind = str


@dataclass(frozen=True)
class Controller:
    """One formation controller: how to make its two sides.

    Attributes
    ----------
    translational : TranslationalFactory
        Its TS law, one per UAV.
    attitude : AttitudeFactory
        Its RS loops, one object for the vehicles of a world.
    """

    translational: TranslationalFactory
    attitude: AttitudeFactory


def _mpc(kind: MpcKind) -> Controller:
    """IMPC or RMPC on both sides (the classes are looked up when called, so that a benchmark
    may record their calls by replacing them here)."""

    def translational(params: QuadrotorParams, tuning: Tuning, limits: TranslationalLimits,
                      solver: SolverName) -> TranslationalLaw:
        return TranslationalController(params, tuning.translational(kind), limits, solver,
                                       tuning.ts_inner_loop)

    def attitude(params: QuadrotorParams, tuning: Tuning, limits: AttitudeLimits, n: int,
                 solver: SolverName) -> AttitudeLoops:
        return AttitudeControllerBank(params, tuning.rotational(kind), limits, n, solver)

    return Controller(translational, attitude)


def _smc_translational(params: QuadrotorParams, tuning: Tuning, limits: TranslationalLimits,
                       solver: SolverName) -> TranslationalLaw:
    """The SMC's outer loop (no QP: ``solver`` unused)."""
    return SlidingModePosition(params, tuning.smc, tuning.translational_period_s,
                               limits.max_tilt_rad)


def _smc_attitude(params: QuadrotorParams, tuning: Tuning, limits: AttitudeLimits, n: int,
                  solver: SolverName) -> AttitudeLoops:
    """The SMC's inner loops, clipped to the RS input bounds (no QP: ``solver`` unused)."""
    return SlidingModeAttitudeBank(params, tuning.smc, limits.mpc_limits().input_max, n)


#: The controllers by name (the first is the default of a run).
CONTROLLERS: dict[ControllerKind, Controller] = {
    "impc": _mpc("impc"),
    "rmpc": _mpc("rmpc"),
    "smc": Controller(_smc_translational, _smc_attitude),
}
#: Their names, in order.
CONTROLLER_KINDS: tuple[ControllerKind, ...] = tuple(CONTROLLERS)


def controller_named(kind: ControllerKind) -> Controller:
    """The controller named ``kind``.

    Raises
    ------
    ValueError
        No controller has that name.
    """
    try:
        return CONTROLLERS[kind]
    except KeyError:
        names = ", ".join(CONTROLLER_KINDS[:-1]) + f" or {CONTROLLER_KINDS[-1]}"
        raise ValueError(f"unknown controller {kind!r}: use {names}") from None
