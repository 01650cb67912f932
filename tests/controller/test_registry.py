"""Every registered controller meets the contract of controller.contract, on both sides."""

from __future__ import annotations

import inspect
from collections.abc import Callable

import numpy as np
import pytest

from controller.attitude import AttitudeLimits
from controller.contract import NO_QP, AttitudeLoops, TickDiagnostics, TranslationalLaw
from controller.params import QuadrotorParams
from controller.registry import CONTROLLER_KINDS, CONTROLLERS, controller_named
from controller.translational import TranslationalLimits
from controller.tunings import get_tuning
from interfaces.types import AttitudeTarget, ReferenceSample

PARAMS = QuadrotorParams()
TUNING = get_tuning("default")
N = 3


def _hover(n: int | None = None) -> np.ndarray:
    state = np.zeros(12)
    state[2] = 5.0
    return state if n is None else np.tile(state, (n, 1))


def _parameters(method: Callable[..., object]) -> list[tuple[str, object]]:
    """A method's parameters (names and defaults), without ``self``."""
    return [(p.name, p.default) for p in inspect.signature(method).parameters.values()
            if p.name != "self"]


def _translational(kind: str) -> TranslationalLaw:
    return CONTROLLERS[kind].translational(PARAMS, TUNING, TranslationalLimits(), "active-set")


def _attitude(kind: str) -> AttitudeLoops:
    return CONTROLLERS[kind].attitude(PARAMS, TUNING, AttitudeLimits(), N, "active-set")


def test_todays_controllers_are_registered() -> None:
    assert CONTROLLER_KINDS == ("impc", "rmpc", "smc")


@pytest.mark.parametrize("kind", CONTROLLER_KINDS)
def test_translational_side_meets_the_contract(kind: str) -> None:
    law = _translational(kind)
    assert isinstance(law, TranslationalLaw)
    for name in ("step", "observe"):
        assert _parameters(getattr(law, name)) == _parameters(getattr(TranslationalLaw, name))
    here = ReferenceSample(position_m=np.array([0.0, 0.0, 5.0]), velocity_m_s=np.zeros(3))
    assert law.observe(_hover(), here) is None
    target, diagnostics = law.step(_hover(), here, np.zeros(3))
    assert isinstance(target, AttitudeTarget) and isinstance(diagnostics, TickDiagnostics)
    # At rest on its reference: level, about the hover thrust.
    assert abs(target.roll_rad) < 1e-9 and abs(target.pitch_rad) < 1e-9
    assert target.thrust_n == pytest.approx(PARAMS.hover_thrust_n, rel=0.05)
    assert diagnostics.solved


@pytest.mark.parametrize("kind", CONTROLLER_KINDS)
def test_attitude_side_meets_the_contract(kind: str) -> None:
    loops = _attitude(kind)
    assert isinstance(loops, AttitudeLoops)
    for name in ("step", "reset"):
        assert _parameters(getattr(loops, name)) == _parameters(getattr(AttitudeLoops, name))
    assert isinstance(loops.soft_state_names, tuple)
    hover = AttitudeTarget.level(PARAMS.hover_thrust_n, PARAMS.max_thrust_n)
    torques, status, slack = loops.step(_hover(N), [hover] * N)
    assert torques.shape == (N, 3) and status.shape == (N,)
    assert slack.shape == (N, len(loops.soft_state_names))
    np.testing.assert_allclose(torques, 0.0, atol=1e-12)  # level and still: nothing to do
    assert loops.reset(1, _hover()) is None


def test_a_law_without_a_qp_reports_none_and_forgets_nothing() -> None:
    here = ReferenceSample(position_m=np.array([1.0, 0.0, 5.0]), velocity_m_s=np.zeros(3))
    skipping, answering = _translational("smc"), _translational("smc")
    elsewhere = _hover()
    elsewhere[0] = -3.0
    skipping.observe(elsewhere, here)
    (a, diag_a), (b, _) = skipping.step(_hover(), here, np.zeros(3)), answering.step(
        _hover(), here, np.zeros(3))
    assert a == b and diag_a == NO_QP == TickDiagnostics.of(None)


def test_an_unknown_name_is_refused_with_the_names_known() -> None:
    with pytest.raises(ValueError, match="unknown controller 'pid': use impc, rmpc or smc"):
        controller_named("pid")
