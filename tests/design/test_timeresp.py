"""Step-response metrics against closed-form responses."""

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from workbench.design import timeresp


def first_order(tau, t_end=None, n=200001):
    t = np.linspace(0, t_end or 40 * tau, n)
    return t, 1 - np.exp(-t / tau)


def test_first_order_closed_forms():
    tau = 0.7
    t, y = first_order(tau)
    m = timeresp.step_metrics(t, y, 0.0, 1.0)
    assert m.overshoot == 0.0
    assert m.settling_time_s == pytest.approx(tau * math.log(50), rel=1e-4)   # e^{-t/tau} = 0.02
    assert m.rise_time_s == pytest.approx(tau * math.log(9), rel=1e-4)        # ln(0.9/0.1)
    assert m.iae == pytest.approx(tau, rel=1e-4)                              # int e^{-t/tau}
    assert m.steady_state_error < 1e-12


def test_second_order_overshoot_closed_form():
    zeta, wn = 0.3, 2.0
    t = np.linspace(0, 30, 300001)
    wd = wn * math.sqrt(1 - zeta**2)
    y = 1 - np.exp(-zeta * wn * t) * (np.cos(wd * t) + zeta / math.sqrt(1 - zeta**2) * np.sin(wd * t))
    expected = math.exp(-math.pi * zeta / math.sqrt(1 - zeta**2))
    assert timeresp.overshoot(t, y, 0, 1) == pytest.approx(expected, rel=1e-6)


def test_settling_is_inf_when_the_record_ends_outside_the_band():
    t, y = first_order(1.0, t_end=2.0)
    assert timeresp.settling_time(t, y, 0, 1) == math.inf


def test_bad_input():
    with pytest.raises(ValueError):
        timeresp.overshoot(np.array([0.0, 0.0]), np.array([0.0, 1.0]), 0, 1)
    with pytest.raises(ValueError):
        timeresp.overshoot(np.array([0.0, 1.0]), np.array([0.0, 1.0]), 1, 1)


def test_inside_envelope_reports_worst_excursion():
    t = np.linspace(0, 1, 11)
    lo, hi = np.zeros(11), np.ones(11)
    y = np.full(11, 0.5)
    y[7] = 1.25
    inside, excess, t_w = timeresp.inside_envelope(t, y, lo, hi, tol=0.1)
    assert not inside and excess == pytest.approx(0.25) and t_w == pytest.approx(0.7)
    assert timeresp.inside_envelope(t, y, lo, hi, tol=0.3)[0]


@settings(derandomize=True, deadline=None, max_examples=30)
@given(scale=st.floats(0.1, 1e4), offset=st.floats(-1e3, 1e3), tau=st.floats(0.05, 5))
def test_metrics_invariant_to_step_units(scale, offset, tau):
    t, y = first_order(tau, n=20001)
    a = timeresp.step_metrics(t, y, 0, 1)
    b = timeresp.step_metrics(t, offset + scale * y, offset, offset + scale)
    assert b.overshoot == pytest.approx(a.overshoot, abs=1e-9)
    assert b.settling_time_s == pytest.approx(a.settling_time_s, rel=1e-6)
    assert b.rise_time_s == pytest.approx(a.rise_time_s, rel=1e-6)
    assert b.iae == pytest.approx(scale * a.iae, rel=1e-6)
