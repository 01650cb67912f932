"""The autopilots and airframes of a world: each vehicle's attitude loop (the RS of the chosen
controller, :mod:`controller.registry`) at its own rate driving one plant FMU.
"""

from __future__ import annotations

import numpy as np

from controller.contract import AttitudeLoops
from controller.dense_qp import FAILED, SOFTENED, UNCONSTRAINED
from controller.qp_problem import SolverName
from controller.registry import ControllerKind, controller_named
from controller.tunings import Tuning
from fmu.plant import PlantError, QuadrotorPlant
from interfaces.types import AttitudeTarget
from sil.experiment.scenario import Scenario, ScenarioLimits
from sil.experiment.uncertainty.wind_force import wind_acceleration
from sil.simulation.ground import FLOWN_HEIGHT_M, Ground, Touchdown
from sil.simulation.loads import ExternalLoads

__all__ = ["BOUNDED_STATES", "CONTROL_INPUTS", "DISTURBANCE_INPUTS", "Fleet", "measure_bounds",
           "state_bounds"]

#: The states whose bounds a flight's summary checks: vx, vy, vz, phi_dot, theta_dot.
BOUNDED_STATES = np.array([3, 4, 5, 9, 10])
#: Where each bound's components start among them: the speed (vx, vy, vz), the roll/pitch rate.
_BOUND_GROUPS = np.array([0, 3])
CONTROL_INPUTS = ("thrust", "torque_roll", "torque_pitch", "torque_yaw")
DISTURBANCE_INPUTS = ("dist_roll", "dist_pitch", "dist_yaw", "dist_x", "dist_y", "dist_z")


class Fleet:
    """The autopilots and airframes of a world: attitude loops plus plant FMUs.

    The attitude loops of every vehicle step together (:class:`~controller.contract.AttitudeLoops`
    of the controller ``kind``).  The scenario's wind (:attr:`Scenario.uncertainty`) loads each
    vehicle with :func:`~sil.experiment.uncertainty.wind_force.wind_acceleration` of its own
    gust, one sample per attitude-loop step, on its true mass.

    Parameters
    ----------
    plants : list of QuadrotorPlant
        One plant instance per vehicle (started at its initial position).
    scenario, tuning, kind, solver
        As for :class:`Companion`.
    """

    def __init__(
        self,
        plants: list[QuadrotorPlant],
        scenario: Scenario,
        tuning: Tuning,
        kind: ControllerKind,
        solver: SolverName = "active-set",
    ) -> None:
        self.plants, self.scenario, self.tuning = plants, scenario, tuning
        n = len(plants)
        make = controller_named(kind).attitude
        self._loops: AttitudeLoops = make(
            scenario.nominal, tuning, scenario.limits.attitude_limits(), n, solver
        )
        self._controls = [plant.bind_inputs(CONTROL_INPUTS) for plant in plants]
        self._disturbance_ports = [plant.bind_inputs(DISTURBANCE_INPUTS) for plant in plants]
        self.states = np.array([plant.read_outputs() for plant in plants])
        self._inputs = np.zeros((n, 4))
        self._last_disturbance: list[list[float] | None] = [None] * n
        #: Whether each vehicle's motors run (a disarmed vehicle's are stopped).
        self.motors = np.ones(n, dtype=bool)
        self.ground = Ground(scenario.plant.g)
        self._loads = ExternalLoads(self.ground)
        spec = scenario.uncertainty
        #: Each vehicle's gust (None: calm air), its true mass and the drag area.
        self._gusts = [spec.gust(i + 1, tuning.attitude_period_s) for i in range(n)]
        self._masses = [spec.plant(scenario.plant, i + 1).mass_kg for i in range(n)]
        self._drag_area_m2 = spec.wind.drag_area_m2
        #: The scenario's disturbance per set of active impulses (see :meth:`_disturbance`).
        self._disturbances: dict[tuple, np.ndarray] = {}
        self._per_uav_impulses = scenario.per_uav_impulses
        #: The mean wind at each vehicle over the last :meth:`fly` [m/s, ENU] (0 in calm air).
        self.wind_m_s = np.zeros((n, 3))
        #: Vehicles out of the flight: their plants are no longer stepped, their states kept.
        self.frozen = np.zeros(n, dtype=bool)
        #: Whether each vehicle has flown since its last contact with the ground.
        self._flown = self.states[:, 2] > FLOWN_HEIGHT_M
        #: The touchdowns of the last :meth:`fly`; a hard one froze its vehicle on the ground.
        self.touchdowns: list[Touchdown] = []
        #: The plants that failed in the last :meth:`fly` (index, error), frozen as they were.
        self.plant_errors: list[tuple[int, str]] = []
        #: Attitude-loop QPs that could not be solved, per vehicle (since the start).
        self.attitude_failures = np.zeros(n, dtype=int)
        #: Attitude-loop steps of the last :meth:`fly` whose state bounds were softened, per
        #: vehicle, and the largest slack of each constrained state over them.
        self.attitude_softened = np.zeros(n, dtype=int)
        self.attitude_state_names: tuple[str, ...] = self._loops.soft_state_names
        self.attitude_slack = np.zeros((n, len(self.attitude_state_names)))
        #: Peak ``|vx|, |vy|, |vz|, |phi_dot|, |theta_dot|`` of each vehicle over the last
        #: :meth:`fly`, sampled at the attitude-loop rate (the bounds the TS and RS impose).
        self.state_peaks = np.zeros((n, 5))
        #: Over the same samples, each with its worst component: the time above the speed
        #: bound [s], the integral of its excess [m], the same for the roll/pitch rate bound
        #: [s, rad] (per vehicle, the :data:`FlightResult.bound_excess` of the period).
        self.bound_excess = np.zeros((n, 4))
        #: The speed and rate bounds, and each bounded state's bound (its group's).
        self._bounds, self._state_bounds = state_bounds(scenario.limits)
        #: The period's samples of ``|vx|..|theta_dot|``, one per attitude-loop step.
        self._samples = np.zeros((tuning.attitude_steps_per_tick, n, len(BOUNDED_STATES)))
        #: The period's inputs, one row per attitude-loop step (their peaks: :meth:`fly`).
        self._period_inputs = np.zeros((tuning.attitude_steps_per_tick, n, 4))

    def attitude_softening(self, index: int) -> dict[str, float]:
        """Vehicle ``index``'s softened attitude states of the last period and their largest
        slack."""
        return {name: float(eps) for name, eps in
                zip(self.attitude_state_names, self.attitude_slack[index], strict=True)
                if eps > 0.0}

    def set_motors(self, index: int, running: bool) -> None:
        """Start or stop vehicle ``index``'s motors (a stopped vehicle's attitude loop starts
        afresh when they run again)."""
        if running and not self.motors[index]:
            self._loops.reset(index, self.states[index])
        self.motors[index] = running

    def freeze(self, index: int, state: np.ndarray) -> None:
        """Take vehicle ``index`` out of the flight: motors stopped, its state ``state`` from now
        on (its plant is no longer stepped)."""
        self.states[index] = state
        self.frozen[index] = True
        self.motors[index] = False

    def _watch_ground(self, touching: np.ndarray, time_s: float) -> None:
        """Note the touchdowns of the states at ``time_s``; a hard one stops its vehicle there:
        on the ground, still (in the step that reached the ground its contact was not yet
        applied, so the vertical speed is the speed it hit with)."""
        if not all(self._flown.tolist()):
            self._flown |= self.states[:, 2] > FLOWN_HEIGHT_M
        if not any(touching.tolist()):  # no vehicle near the ground: no touchdown (usually)
            return
        landing = touching & self._flown & ~self.frozen
        for i in np.flatnonzero(landing):
            self._flown[i] = False
            touchdown = Touchdown(int(i), max(0.0, -float(self.states[i, 5])), time_s)
            self.touchdowns.append(touchdown)
            if touchdown.hard:
                stopped = self.states[i].copy()
                stopped[2] = 0.0
                stopped[3:6] = 0.0
                stopped[9:12] = 0.0
                self.freeze(int(i), stopped)

    def _disturbance(self, t: float, uav: int | None) -> np.ndarray:
        """:meth:`Scenario.disturbance_at` ``(t, uav)``, computed once per set of active
        impulses (it depends on nothing else); the array is shared, never written to."""
        key = (uav, *[impulse.active(t, uav) for impulse in self.scenario.impulses])
        disturbance = self._disturbances.get(key)
        if disturbance is None:
            disturbance = self._disturbances[key] = self.scenario.disturbance_at(t, uav)
        return disturbance

    def _apply_disturbances(self, t: float, sample_s: float) -> None:
        """Set each plant's disturbance inputs for time ``t`` (:class:`ExternalLoads`: with the
        ground's reaction for a vehicle that touches it at ``sample_s``), only when they change."""
        shared = None if self._per_uav_impulses else self._disturbance(t, None)
        touching = self._loads.touching(self.states)
        self._watch_ground(touching, sample_s)
        frozen = self.frozen.tolist()
        for i, near_ground in enumerate(touching.tolist()):
            if frozen[i]:
                continue
            acting = self._disturbance(t, i + 1) if shared is None else shared
            # Off the ground the loads are the scenario's alone (ExternalLoads.inputs).
            disturbance = (self._loads.inputs(self.states[i], acting)[0] if near_ground
                           else acting)
            gust = self._gusts[i]
            if gust is not None:
                wind = gust.step()
                self.wind_m_s[i] += wind
                disturbance = disturbance.copy()
                disturbance[3:] += wind_acceleration(wind, self.states[i, 3:6],
                                                     self._masses[i], self._drag_area_m2)
            values = disturbance.tolist()  # as np.array_equal: a NaN differs from itself
            if values != self._last_disturbance[i]:
                self._disturbance_ports[i].set(disturbance)
                self._last_disturbance[i] = values

    def fly(self, targets: list[AttitudeTarget], t0: float) -> np.ndarray:
        """Track each vehicle's target for one TS period from ``t0``.

        Returns the peak ``|U1..U4|`` of each vehicle over the period, shape (n, 4).  A frozen
        vehicle (:meth:`freeze`) is not flown; the touchdowns are in :attr:`touchdowns`, and a
        plant FMU that fails freezes its vehicle, noted in :attr:`plant_errors`.  The state
        after each attitude-loop step is a sample of :attr:`state_peaks` and
        :attr:`bound_excess` (time above: steps above times ``T_R``; excess: their sum times
        ``T_R``).
        """
        dt = self.tuning.attitude_period_s
        self.attitude_softened[:] = 0
        self.attitude_slack[:] = 0.0
        thrust = np.array([target.thrust_n for target in targets])
        self.touchdowns, self.plant_errors = [], []
        self.wind_m_s[:] = 0.0
        steps = self.tuning.attitude_steps_per_tick
        inputs, states = list(self._inputs), list(self.states)  # row views
        for j in range(steps):
            self._apply_disturbances(t0 + j * dt + 0.5 * dt, t0 + j * dt)
            torques, status, slack = self._loops.step(self.states, targets)
            if status.tolist().count(UNCONSTRAINED) != len(status):  # a QP solved, softened, failed
                self.attitude_failures += status == FAILED
                self.attitude_softened += status == SOFTENED
            np.maximum(self.attitude_slack, slack, out=self.attitude_slack)
            self._inputs[:, 0] = thrust
            self._inputs[:, 1:] = torques
            if not all(self.motors.tolist()):
                self._inputs[~self.motors] = 0.0
            frozen = self.frozen.tolist()
            for i, plant in enumerate(self.plants):
                if frozen[i]:
                    continue
                self._controls[i].set(inputs[i])
                try:
                    plant.step(dt)
                except PlantError as exc:  # its state untouched: frozen as it was
                    self.plant_errors.append((i, str(exc)))
                    self.freeze(i, self.states[i].copy())
                    continue
                plant.read_outputs(states[i])
            self._period_inputs[j] = self._inputs
            self.states.take(BOUNDED_STATES, axis=1, out=self._samples[j])
        np.abs(self._samples, out=self._samples)
        self._measure_bounds(dt)
        self.wind_m_s /= steps
        return np.abs(self._period_inputs, out=self._period_inputs).max(axis=0)

    def _measure_bounds(self, dt: float) -> None:
        """The period's :attr:`state_peaks` and :attr:`bound_excess` from its samples."""
        measure_bounds(self._samples, self._bounds, self._state_bounds, dt, self.state_peaks,
                       self.bound_excess)


def state_bounds(limits: ScenarioLimits) -> tuple[np.ndarray, np.ndarray]:
    """The speed and roll/pitch-rate bounds of ``limits`` (a scenario's), and each of the
    :data:`BOUNDED_STATES`' bound (its group's)."""
    bounds = np.array([limits.velocity_max_m_s, limits.roll_pitch_rate_max_rad_s])
    return bounds, np.repeat(bounds, np.diff([*_BOUND_GROUPS, len(BOUNDED_STATES)]))


def measure_bounds(samples: np.ndarray, bounds: np.ndarray, per_state: np.ndarray, dt: float,
                   peaks: np.ndarray, excess_out: np.ndarray) -> None:
    """A TS period's state peaks and bound excess, from its attitude-loop samples.

    Parameters
    ----------
    samples : ndarray of shape (steps, n, 5)
        ``|vx|, |vy|, |vz|, |phi_dot|, |theta_dot|`` after each attitude-loop step.
    bounds, per_state : ndarray
        :func:`state_bounds`.
    dt : float
        ``T_R`` [s].
    peaks : ndarray of shape (n, 5)
        Receives the peak of each sample column.
    excess_out : ndarray of shape (n, 4)
        Receives, each sample counted with its worst component against its bound: the time
        above the speed bound [s] (samples above times ``dt``), the integral of its excess
        [m], the same for the roll/pitch rate bound [s, rad].
    """
    samples.max(axis=0, out=peaks)
    excess_out[:] = 0.0
    if (peaks <= per_state).all():
        return  # no sample above a bound: the usual period, and the cheap one
    excess = np.maximum.reduceat(samples, _BOUND_GROUPS, axis=2) - bounds
    np.maximum(excess, 0.0, out=excess)
    excess_out[:, 0::2] = (excess > 0.0).sum(axis=0) * dt
    excess_out[:, 1::2] = excess.sum(axis=0) * dt
