"""Package one UAV's formation controller, generated as C, as a co-simulation FMU (FMI 2.0 or 3.0).

The controller's C (:func:`controller.c_controller.controller_c`: every constant computed by
the library) is compiled with the plain-C core (:func:`controller.c_controller.core_sources`;
both are handed over in a :class:`ControllerFmu`, as this package does not import
``controller``) and the model's hooks (``fmu/formation_controller/model.c``) on the shared
instance (:mod:`fmu.instance_fmu`: one version-free ``instance.c`` under the two thin API layers
``fmi2Functions.c`` and ``fmi3Functions.c``, in ``fmu/fmi_instance``).  The variables are one
table (:func:`controller_variables`) from which the ``modelDescription.xml`` of either version
(:func:`model_description`) and the C header ``variables.h`` (:func:`variables_header`) are
written, so the two never disagree.

The step (decided for the project, docs/fmi.md "The controller FMU"): the communication step
is the attitude-loop period ``T_R``; the TS ticks at the start of every ``T_T / T_R``-th step
(the first included) on the inputs given then, the RS at every step; outputs hold between
ticks; a step of another size is refused.
"""

from __future__ import annotations

import hashlib
import math
from dataclasses import dataclass
from pathlib import Path

from fmu import instance_fmu
from fmu.build import FmuBuildError
from fmu.instance_fmu import InstanceFmu, Variable, instance_guid

__all__ = [
    "REFERENCE_NAMES",
    "STATE_NAMES",
    "ControllerFmu",
    "Variable",
    "build_controller_fmu",
    "controller_instance",
    "controller_variables",
    "model_description",
    "variables_header",
]

#: The own state's inputs: the plant's outputs, with their units.
STATE_NAMES: tuple[tuple[str, str, str], ...] = (
    ("x", "m", "Position x (east)"), ("y", "m", "Position y (north)"),
    ("z", "m", "Position z (up)"), ("vx", "m/s", "Velocity x"), ("vy", "m/s", "Velocity y"),
    ("vz", "m/s", "Velocity z"), ("phi", "rad", "Roll angle"), ("theta", "rad", "Pitch angle"),
    ("psi", "rad", "Yaw angle"), ("phi_dot", "rad/s", "Roll rate"),
    ("theta_dot", "rad/s", "Pitch rate"), ("psi_dot", "rad/s", "Yaw rate"),
)
_NEIGHBOUR = (("x", "m"), ("y", "m"), ("z", "m"), ("vx", "m/s"), ("vy", "m/s"), ("vz", "m/s"))
#: The reference's inputs (the scenario FMU's outputs, per UAV), with their units.
REFERENCE_NAMES: tuple[tuple[str, str, str], ...] = (
    ("x_r", "m", "Reference position x"), ("y_r", "m", "Reference position y"),
    ("z_r", "m", "Reference position z"), ("vx_r", "m/s", "Reference velocity x"),
    ("vy_r", "m/s", "Reference velocity y"), ("vz_r", "m/s", "Reference velocity z"),
    ("psi_r", "rad", "Reference yaw"),
)
_TARGET = (("target_roll", "rad"), ("target_pitch", "rad"), ("target_yaw", "rad"),
           ("target_roll_rate", "rad/s"), ("target_pitch_rate", "rad/s"),
           ("target_yaw_rate", "rad/s"), ("target_thrust", "N"))
#: The plant's control inputs (names and units), so that an importer wires them straight.
_COMMANDS = (("thrust", "N", "Collective thrust U1 (the target's)"),
             ("torque_roll", "N", "Roll input U2 (the RS's)"),
             ("torque_pitch", "N", "Pitch input U3 (the RS's)"),
             ("torque_yaw", "N.m", "Yaw torque U4 (the RS's)"))
#: The model's translation units (beside the instance): its hooks, the generated constants and
#: the core.
_UNITS = ("model.c", "controller.c", "c_controller_core.c", "dense_qp_core.c")
_LOG_CATEGORIES = (("logEvents", "Informational messages (enabled by loggingOn)"),
                   ("logStatusWarning", "Warnings: a non-finite input, the command held"),
                   ("logStatusError", "Errors: a refused step size, a misuse"))


@dataclass(frozen=True)
class ControllerFmu:
    """What the FMU of one UAV's controller is made of.

    Attributes
    ----------
    uav : int
        The UAV (1-based).
    neighbours : tuple of int
        Its neighbours' UAV numbers, in the order of the generated C.
    source : str
        The generated translation unit (:func:`controller.c_controller.controller_c`).
    ts_period_s, rs_period_s : float
        ``T_T`` and ``T_R``; ``T_T`` a whole multiple of ``T_R``.
    hover_thrust_n : float
        ``m g``: the thrust output before the first step.
    description : str
        What it is (the case, controller and tuning), for ``modelDescription.xml``.
    core : dict of str to Path
        The hand-written C it is compiled with, by name
        (:func:`controller.c_controller.core_sources`).
    cflags : tuple of str
        How the controller's C must be compiled (:data:`controller.c_controller.CFLAGS`).
    soft_states : tuple of str
        The TS's constrained states (``mpc.soft_state_names``), in the order of its slacks:
        one ``ts_slack_<name>`` output each.
    """

    uav: int
    neighbours: tuple[int, ...]
    source: str
    ts_period_s: float
    rs_period_s: float
    hover_thrust_n: float
    description: str
    core: dict[str, Path]
    cflags: tuple[str, ...]
    soft_states: tuple[str, ...] = ()

    @property
    def model_identifier(self) -> str:
        """``FormationController_uav<N>``: one per UAV, so importers never mix two up."""
        return f"FormationController_uav{self.uav}"

    @property
    def steps_per_tick(self) -> int:
        """``T_T / T_R``.

        Raises
        ------
        FmuBuildError
            ``T_T`` is not a whole multiple of ``T_R``.
        """
        ratio = self.ts_period_s / self.rs_period_s
        steps = round(ratio)
        if steps < 1 or not math.isclose(ratio, steps, rel_tol=1e-9):
            raise FmuBuildError(f"T_T = {self.ts_period_s} s is not a whole multiple of "
                                f"T_R = {self.rs_period_s} s")
        return steps

    @property
    def guid(self) -> str:
        """A GUID of the FMU's C (generated and core), flags and variables: the same export
        gives the same GUID."""
        digest = hashlib.sha256(self.source.encode())
        for v in controller_variables(self):
            digest.update(repr(v).encode())
        for name, path in sorted(self.core.items()):
            digest.update(name.encode() + b"\0" + path.read_bytes())
        digest.update(" ".join(self.cflags).encode())
        digest.update((_sources_dir() / "model.c").read_bytes())
        return instance_guid(digest)


def controller_variables(fmu: ControllerFmu) -> list[Variable]:
    """The FMU's variables in value-reference order (0, 1, 2, ...).

    Parameters
    ----------
    fmu : ControllerFmu

    Returns
    -------
    list of Variable
        The inputs: the own state (12, the plant's output names), each neighbour ``j``'s
        ``uav<j>_x`` .. ``uav<j>_vz``, its presence ``uav<j>_present`` (Integer, 1: present;
        0: left out of eq. 8), the reference ``x_r`` .. ``psi_r``; the outputs: the attitude
        target ``target_*``, U1..U4 (the plant's input names), ``u_c_x, u_c_y, u_c_z``,
        ``ts_status`` and ``rs_status`` (Integer), and the last TS tick's QP report:
        ``ts_iterations``, ``ts_active_constraints`` (Integer), ``ts_cost`` and one
        ``ts_slack_<state>`` per constrained state (how far its bound was softened, 0 if not).
    """
    out = [Variable(n, "input", u, f"Own state: {d.lower()}", 0.0) for n, u, d in STATE_NAMES]
    for j in fmu.neighbours:
        out += [Variable(f"uav{j}_{n}", "input", u, f"Neighbour UAV {j}: {n}", 0.0)
                for n, u in _NEIGHBOUR]
    out += [Variable(f"uav{j}_present", "input", "", f"Neighbour UAV {j} in eq. (8): 1 "
                     "present, 0 left out (crashed, missing; its values are not read)", 1.0,
                     integer=True) for j in fmu.neighbours]
    out += [Variable(n, "input", u, d, 0.0) for n, u, d in REFERENCE_NAMES]
    hover = {"target_thrust": fmu.hover_thrust_n}
    out += [Variable(n, "output", u, f"Attitude target of the last TS tick: {n[7:]}",
                     hover.get(n, 0.0)) for n, u in _TARGET]
    out += [Variable(n, "output", u, d, fmu.hover_thrust_n if n == "thrust" else 0.0)
            for n, u, d in _COMMANDS]
    out += [Variable(f"u_c_{a}", "output", "N", f"Consensus force of eq. (8), {a}", 0.0)
            for a in "xyz"]
    status = ("QP status of the last {}: 0 unconstrained, 1 solved, 2 softened, 3 failed "
              "(held command), -1 bad input (held command)")
    out += [Variable("ts_status", "output", "", status.format("TS tick"), 0.0, integer=True),
            Variable("rs_status", "output", "", status.format("RS step"), 0.0, integer=True),
            Variable("ts_iterations", "output", "", "QP iterations of the last TS tick", 0.0,
                     integer=True),
            Variable("ts_active_constraints", "output", "",
                     "Active constraint rows at the last TS tick's optimum", 0.0, integer=True),
            Variable("ts_cost", "output", "", "QP cost of the last TS tick", 0.0)]
    out += [Variable(f"ts_slack_{name}", "output", "",
                     f"Softening of the bound on {name} at the last TS tick (0: not softened)",
                     0.0) for name in fmu.soft_states]
    return out


def _first(variables: list[Variable], name: str) -> int:
    return next(i for i, v in enumerate(variables) if v.name == name)


def _sources_dir() -> Path:
    return Path(__file__).resolve().parent / "formation_controller"


def controller_instance(fmu: ControllerFmu) -> InstanceFmu:
    """The controller FMU as a model on the shared instance (:mod:`fmu.instance_fmu`).

    Parameters
    ----------
    fmu : ControllerFmu

    Returns
    -------
    InstanceFmu
        Its variables (:func:`controller_variables`); ``variables.h`` includes
        ``c_controller_core.h``, holds ``ctl_t`` as the model's state and defines the first
        value reference of each group (``CI_VR_STATE0``, ``CI_VR_NEIGHBOUR0``,
        ``CI_VR_PRESENT0``, ``CI_VR_REFERENCE0``, ``CI_VR_TARGET0``, ``CI_VR_U0``,
        ``CI_VR_UC0``, ``CI_VR_TS_STATUS``, ``CI_VR_RS_STATUS``, ``CI_VR_TS_ITERATIONS``,
        ``CI_VR_TS_ACTIVE``, ``CI_VR_TS_COST``, ``CI_VR_TS_SLACK0``), ``CI_N_NEIGHBOURS``,
        ``CI_N_TS_SLACKS`` and ``CI_STEPS_PER_TICK``; the sources: ``model.c``, the generated
        ``controller.c`` and the core.

    Raises
    ------
    FmuBuildError
        ``T_T`` not a multiple of ``T_R``.
    """
    variables = controller_variables(fmu)
    k = len(fmu.neighbours)
    firsts = {"STATE0": "x", "REFERENCE0": "x_r", "TARGET0": "target_roll", "U0": "thrust",
              "UC0": "u_c_x", "TS_STATUS": "ts_status", "RS_STATUS": "rs_status",
              "TS_ITERATIONS": "ts_iterations", "TS_ACTIVE": "ts_active_constraints",
              "TS_COST": "ts_cost"}
    firsts_vr = {key: _first(variables, name) for key, name in firsts.items()}
    firsts_vr["NEIGHBOUR0"] = 12
    firsts_vr["PRESENT0"] = 12 + 6 * k
    macros = (("CI_N_NEIGHBOURS", str(k)), ("CI_N_TS_SLACKS", str(len(fmu.soft_states))),
              ("CI_VR_TS_SLACK0", f"{firsts_vr['TS_COST'] + 1}u"),
              ("CI_STEPS_PER_TICK", f"{fmu.steps_per_tick} /* T_T / T_R */"),
              *((f"CI_VR_{key}", f"{vr}u") for key, vr in sorted(firsts_vr.items())))
    sources = {"model.c": (_sources_dir() / "model.c").read_bytes(),
               "controller.c": fmu.source.encode(),
               **{name: path.read_bytes() for name, path in fmu.core.items()}}
    return InstanceFmu(
        model_identifier=fmu.model_identifier, guid=fmu.guid, description=fmu.description,
        generator="fmu/controller_fmu.py", period_s=fmu.rs_period_s,
        variables=tuple(variables), model_header="c_controller_core.h", model_state="ctl_t",
        macros=macros, sources=sources, units=_UNITS, cflags=fmu.cflags,
        log_categories=_LOG_CATEGORIES)


def variables_header(fmu: ControllerFmu) -> str:
    """The C header ``variables.h`` of the controller FMU (:func:`controller_instance`,
    :func:`fmu.instance_fmu.variables_header`)."""
    return instance_fmu.variables_header(controller_instance(fmu))


def model_description(fmu: ControllerFmu, fmi_version: int = 2) -> str:
    """The ``modelDescription.xml`` of the controller FMU, FMI 2.0 or 3.0 Co-Simulation
    (:func:`fmu.instance_fmu.model_description`): the inputs continuous (the presence flags
    discrete), the outputs discrete, the fixed communication step ``T_R``, state save/restore
    and serialization."""
    return instance_fmu.model_description(controller_instance(fmu), fmi_version)


def build_controller_fmu(fmu: ControllerFmu, out: Path, fmi_version: int = 2) -> Path:
    """Compile and zip the controller FMU (:func:`fmu.instance_fmu.build_instance_fmu`).

    The archive holds ``modelDescription.xml``, the library under ``binaries/`` and
    ``sources/`` (the generated constants and variables, the core, the model's hooks, the
    instance, the version's layer, the FMI headers and ``buildDescription.xml``): no Python is
    needed to import it, or to rebuild it.

    Parameters
    ----------
    fmu : ControllerFmu
    out : Path
        The ``.fmu`` to write (replaced atomically).
    fmi_version : {2, 3}

    Returns
    -------
    Path
        ``out``.

    Raises
    ------
    FmuBuildError
        A version other than 2 and 3, ``T_T`` not a multiple of ``T_R``, no C compiler, or a
        compile error.
    """
    return instance_fmu.build_instance_fmu(controller_instance(fmu), out, fmi_version)
