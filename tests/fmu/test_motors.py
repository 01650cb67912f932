"""The rotors between ArduPilot's PWM and the FMU's inputs: lag, thrust curve, mixer signs."""

from __future__ import annotations

import math

import pytest

from fmu.motors import Airframe, MotorModel

AIRFRAME = Airframe()
HOVER_ROTOR_N = 0.65 * 9.81 / 4


def settle(model: MotorModel, pwm: list[float], seconds: float = 1.5, dt: float = 1 / 400):
    out = None
    for _ in range(round(seconds / dt)):
        out = model.step(pwm, dt)
    return out


def test_the_thrust_curve_is_ardupilots_with_expo_one() -> None:
    """``T = T_max/4 s^2``: a thrust fraction t needs the ESC command SPIN_MIN + span sqrt(t)."""
    assert AIRFRAME.rotor_speed_max_rad_s == pytest.approx(math.sqrt(11.23 / (4 * 3.13e-5)))
    pwm = AIRFRAME.pwm_for_thrust(HOVER_ROTOR_N)
    hover_fraction = 0.65 * 9.81 / 11.23  # MOT_THST_HOVER of the parameter files: 0.5678
    assert pwm == pytest.approx(1000 + 1000 * (0.15 + 0.8 * math.sqrt(hover_fraction)))
    out = settle(MotorModel(AIRFRAME), [pwm] * 4)
    assert out.thrust_n == pytest.approx(0.65 * 9.81, rel=1e-9)
    assert (out.u2_n, out.u3_n, out.u4_nm, out.omega_r_rad_s) == pytest.approx((0, 0, 0, 0))
    model = MotorModel(AIRFRAME)
    assert settle(model, [1000 + 1000 * 0.15] * 4).thrust_n == 0.0  # the dead band
    assert settle(model, [2000] * 4).thrust_n == pytest.approx(11.23)  # saturated at SPIN_MAX


def test_rotors_follow_their_command_with_a_first_order_lag() -> None:
    model = MotorModel(AIRFRAME)
    target = model.commanded_speed(1700)
    tau = AIRFRAME.rotor_time_constant_s
    for _ in range(12):  # 12 frames of 1/400 s = one time constant
        model.step([1700] * 4, tau / 12)
    assert model.speeds_rad_s[0] == pytest.approx(target * (1 - math.exp(-1)), rel=1e-12)


@pytest.mark.parametrize("frame", ["x", "+"])
@pytest.mark.parametrize("motor", [0, 1, 2, 3])
def test_a_motor_step_gives_the_predicted_thrust_and_torques(frame: str, motor: int) -> None:
    airframe = Airframe(frame=frame)  # type: ignore[arg-type]
    model = MotorModel(airframe)
    hover = airframe.pwm_for_thrust(HOVER_ROTOR_N)
    pwm = [hover] * 4
    pwm[motor] = airframe.pwm_for_thrust(HOVER_ROTOR_N + 0.2)  # +0.2 N on one rotor
    out = settle(model, pwm)
    angle, spin = {"+": ((90, 1), (-90, 1), (0, -1), (180, -1)),
                   "x": ((45, 1), (-135, 1), (-45, -1), (135, -1))}[frame][motor]
    a = math.radians(angle)  # clockwise from the nose: right is +90
    b, d = airframe.thrust_coefficient, airframe.drag_coefficient
    w_hover = math.sqrt(HOVER_ROTOR_N / b)
    w_step = math.sqrt((HOVER_ROTOR_N + 0.2) / b)
    assert out.thrust_n == pytest.approx(4 * HOVER_ROTOR_N + 0.2, rel=1e-9)
    # roll torque about FLU x = y_i * dT with y_i = -l sin(a); the FMU takes it divided by l
    assert out.u2_n == pytest.approx(-math.sin(a) * 0.2, abs=1e-9)
    assert out.u3_n == pytest.approx(-math.cos(a) * 0.2, abs=1e-9)
    # a CCW rotor's drag turns the body clockwise seen from above: negative FLU yaw
    assert out.u4_nm == pytest.approx(-spin * d * (w_step**2 - w_hover**2), rel=1e-9)
    assert out.omega_r_rad_s == pytest.approx(-spin * (w_step - w_hover), rel=1e-9)


def test_yaw_authority_is_the_papers_input_bound() -> None:
    model = MotorModel(AIRFRAME)  # X: motors 1 and 2 CCW, 3 and 4 CW
    out = settle(model, [2000, 2000, 1000, 1000])
    assert out.u4_nm == pytest.approx(-0.16)  # |U4| <= 0.16 N m, the scenario's yaw_input_max


def test_airframe_parameters_are_checked() -> None:
    with pytest.raises(ValueError, match="frame"):
        Airframe(frame="hexa")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="spin_min"):
        Airframe(spin_min=0.9, spin_max=0.5)
    with pytest.raises(ValueError, match="rotor makes"):
        AIRFRAME.pwm_for_thrust(4.0)
