"""Metrics on synthetic signals with known answers: settling by the last exit, an impulse's
isolated response, bound violations."""

from __future__ import annotations

import numpy as np
import pytest

from sil.logs.metrics import bound_metrics, impulse_response, settling_time

DT = 0.05


def test_settling_is_the_last_exit_from_the_band_not_the_first_return() -> None:
    t = np.arange(0.0, 10.0, DT)
    e = np.zeros_like(t)
    e[(t >= 1.0) & (t < 2.0)] = 1.0  # out, back in at 2.0 s ...
    e[(t >= 3.0) & (t < 3.5)] = 0.5  # ... out again, finally in at 3.5 s
    assert settling_time(t, e, 1.0, band=0.1) == pytest.approx(2.5)  # 3.5 s - 1.0 s
    assert settling_time(t, np.zeros_like(t), 1.0, band=0.1) == 0.0
    e[-1] = 1.0  # still out at the end of the window: not settled
    assert settling_time(t, e, 1.0, band=0.1) is None


def test_an_underdamped_impulse_response_has_its_known_peak_overshoot_and_integrals() -> None:
    t = np.arange(0.0, 20.0, 0.001)
    start = 5.0
    wn, zeta = 4.0, 0.2
    wd = wn * np.sqrt(1.0 - zeta**2)
    s = np.clip(t - start, 0.0, None)
    # impulse response of a second-order system, scaled to a 1 m first peak, along x
    x = np.where(t >= start, np.exp(-zeta * wn * s) * np.sin(wd * s), 0.0)
    peak_time = np.arctan(wd / (zeta * wn)) / wd
    x /= np.exp(-zeta * wn * peak_time) * np.sin(wd * peak_time)
    deviation = np.stack((x, np.zeros_like(x), np.zeros_like(x)), axis=1)
    r = impulse_response(t, deviation, start, window_s=10.0)
    assert r.peak_m == pytest.approx(1.0, rel=1e-5)  # sampled at 1 ms
    assert r.peak_time_s == pytest.approx(peak_time, abs=1e-3)
    # the swing past zero, half a damped period after the peak: exp(-zeta pi / sqrt(1-zeta^2))
    assert r.overshoot == pytest.approx(np.exp(-zeta * np.pi / np.sqrt(1 - zeta**2)), rel=1e-3)
    # band: max(2 % of 1 m, 5 cm) = 5 cm; the envelope exp(-zeta wn s) / scale falls below it
    assert r.band_m == pytest.approx(0.05)
    envelope_exit = -np.log(0.05 * np.exp(-zeta * wn * peak_time)
                            * np.sin(wd * peak_time)) / (zeta * wn)
    assert r.settling_s is not None and r.settling_s <= envelope_exit
    assert r.settling_s > envelope_exit - 2 * np.pi / wd  # within the last oscillation
    magnitude = np.abs(x[(t >= start) & (t < start + 10.0)])
    assert r.iae_m_s == pytest.approx(magnitude.sum() * 0.001, rel=1e-9)
    assert r.ise_m2_s == pytest.approx((magnitude**2).sum() * 0.001, rel=1e-9)


def test_a_response_that_returns_without_crossing_has_no_overshoot() -> None:
    t = np.arange(0.0, 10.0, DT)
    x = np.where(t >= 1.0, (t - 1.0) * np.exp(-2.0 * (t - 1.0)), 0.0)
    r = impulse_response(t, np.stack((x, x, 0 * x), axis=1), 1.0, 8.0)
    assert r.overshoot == 0.0
    assert r.peak_m == pytest.approx(np.sqrt(2) * 0.5 * np.exp(-1.0), rel=1e-2)


def test_bound_metrics_count_the_time_above_and_the_excess() -> None:
    v = np.zeros((100, 3))
    v[10:20, 1] = 2.0  # 10 samples at 0.5 m/s above a 1.5 m/s bound, on one axis
    v[15, 0] = -1.8  # another axis above at the same sample: counted once in the time
    m = bound_metrics(v, 1.5, DT)
    assert m.peak == 2.0 and not m.held
    assert m.time_above_s == pytest.approx(10 * DT)
    assert m.violation_integral == pytest.approx(10 * 0.5 * DT)
    assert bound_metrics(np.full((5, 3), 1.5), 1.5, DT).held
