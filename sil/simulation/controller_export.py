"""``sil fmu export-controller``: one UAV's formation controller of a scenario as an FMU.

The controller is the one a run flies (:class:`~sil.simulation.companion.Companion`'s TS law
with the consensus of the scenario's formation, and the RS of the same tuning): its constants
are computed here by the library, written as C (:func:`controller.c_controller.controller_c`)
and packaged with :func:`fmu.controller_fmu.build_controller_fmu`.
"""

from __future__ import annotations

from pathlib import Path

from controller.attitude import AttitudeController
from controller.c_controller import CFLAGS, NeighbourConsensus, controller_c, core_sources
from controller.translational import TranslationalController
from controller.tunings import get_tuning
from fmu.controller_fmu import ControllerFmu, build_controller_fmu
from interfaces.numerics import math_profile
from sil.experiment.scenario_files import load_case
from sil.simulation.companion import Companion

__all__ = ["EXPORTABLE", "controller_fmu_of", "export_controller"]

#: The controllers that export: the MPCs (the SMC is no MPC, and has no C of its own).
EXPORTABLE = ("impc", "rmpc")


def controller_fmu_of(case: str, uav: int, controller: str, tuning: str,
                      n_uavs: int | None = None) -> ControllerFmu:
    """What the FMU of UAV ``uav``'s controller is made of (its C generated).

    Parameters
    ----------
    case : str
        A packaged case (:func:`sil.experiment.scenario_files.available_cases`).
    uav : int
        The UAV, 1-based, within the formation.
    controller : {"impc", "rmpc"}
    tuning : {"default", "paper"}
    n_uavs : int, optional
        The formation size (default: as many as the scenario lists start points).

    Returns
    -------
    ControllerFmu

    Raises
    ------
    ValueError
        ``uav`` outside the formation, a controller that is not an MPC, or one the C
        controller cannot carry.
    """
    if controller not in EXPORTABLE:
        raise ValueError(f"controller {controller!r} does not export: only the MPCs "
                         f"({', '.join(EXPORTABLE)}) are generated as C"
                         + (" (the SMC is not an MPC)" if controller == "smc" else ""))
    scenario, chosen = load_case(case), get_tuning(tuning)
    n = scenario.n_start_points if n_uavs is None else n_uavs
    if not 1 <= uav <= n:
        raise ValueError(f"--uav {uav} is not in the formation of {n} UAV(s) (1..{n})")
    companion = Companion(uav - 1, n, scenario, chosen, controller, "active-set")  # type: ignore[arg-type]
    law = companion.law
    if not isinstance(law, TranslationalController):
        raise ValueError(f"controller {controller!r} has no MPC translational law")
    rs = AttitudeController(scenario.nominal, chosen.rotational(controller),  # type: ignore[arg-type]
                            scenario.limits.attitude_limits())
    consensus = NeighbourConsensus.of(companion.graph, uav - 1)
    return ControllerFmu(
        uav=uav, neighbours=tuple(j + 1 for j in consensus.neighbours),
        source=controller_c(law, rs, consensus), ts_period_s=law.period_s,
        rs_period_s=rs.period_s, hover_thrust_n=scenario.nominal.hover_thrust_n,
        description=(f"UAV {uav} of {n}: the {controller.upper()} formation controller "
                     f"(TS with eq. 8 consensus, and RS) of case {case}, tuning {tuning}; "
                     f"formation-sil; constants computed with math kernels {math_profile()}"),
        core=core_sources(), cflags=CFLAGS, soft_states=tuple(law.mpc.soft_state_names),
    )


def export_controller(case: str, uav: int, controller: str, tuning: str, out: Path,
                      n_uavs: int | None = None, fmi_version: int = 2) -> Path:
    """Write the FMU of UAV ``uav``'s controller (:func:`controller_fmu_of`) to ``out``.

    Parameters
    ----------
    case, uav, controller, tuning, n_uavs
        As for :func:`controller_fmu_of`.
    out : Path
        The ``.fmu`` file.
    fmi_version : {2, 3}

    Returns
    -------
    Path
        ``out``.

    Raises
    ------
    ValueError
        As :func:`controller_fmu_of`.
    fmu.build.FmuBuildError
        No compiler, or a compile error.
    """
    fmu = controller_fmu_of(case, uav, controller, tuning, n_uavs)
    return build_controller_fmu(fmu, out, fmi_version)
