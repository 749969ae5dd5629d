"""Discretisation, controller.json content, and the anti-windup realisation."""

import json

import control
import numpy as np
import pytest
from scipy import signal

from workbench.design import QftController, SpecError, controller_dict, discretise_filter, filter_from_dict
from workbench.design.discrete import inverse_tustin
from workbench.design.paper import paper_f, paper_g
from workbench.rig.base import Controller


def test_tustin_and_zoh_match_control():
    g = paper_g()
    for method in ("tustin", "zoh"):
        d = discretise_filter(g, 0.01, method)
        ref = control.sample_system(g, 0.01, method=method)
        w = np.array([0.1, 1.0, 10.0])
        z = np.exp(1j * w * 0.01)
        got = np.polyval(d.b[::-1], 1 / z) / np.polyval(d.a[::-1], 1 / z)
        want = control.frequency_response(ref, w).complex.ravel()
        assert np.allclose(got, want, rtol=1e-9)
    f = discretise_filter(paper_f(), 0.01)
    assert f.dc_gain() == pytest.approx(1.0, rel=1e-9)
    pw = discretise_filter(paper_g(), 0.01, prewarp_rad_s=20.0)
    z = np.exp(1j * 20.0 * 0.01)
    got = np.polyval(pw.b[::-1], 1 / z) / np.polyval(pw.a[::-1], 1 / z)
    want = control.frequency_response(paper_g(), [20.0]).complex[0, 0] if False else \
        np.polyval(paper_g().num[0][0], 20j) / np.polyval(paper_g().den[0][0], 20j)
    assert abs(got - want) < 1e-9 * abs(want)   # prewarping is exact at its frequency
    with pytest.raises(SpecError):
        discretise_filter(paper_g(), 0.01, "euler")


def test_controller_dict_is_json_safe():
    d = controller_dict(paper_g(), paper_f(), 0.01, structure_params={"structure": "paper"})
    text = json.dumps(d)
    back = json.loads(text)
    g = filter_from_dict(back["G"]["discrete"])
    assert g.a[0] == 1.0 and len(g.b) == len(g.a)
    assert back["G"]["continuous"]["den"][-1] == 0.0   # the integrator


def _linear_signals(n=3000, seed=0):
    rng = np.random.default_rng(seed)
    return rng.normal(size=n) * 2.0, rng.normal(size=n)


def test_linear_range_equals_lfilter():
    g, f = discretise_filter(paper_g(), 0.01), discretise_filter(paper_f(), 0.01)
    r, y = _linear_signals()
    for aw in (True, False):
        c = QftController(g, f, duty_limits=(-1e6, 1e6), anti_windup=aw)
        c.reset(0.0, 0.0, 0.0)
        u = np.array([c.step(a, b) for a, b in zip(r, y, strict=True)])
        e = signal.lfilter(f.b, f.a, r) - y
        ref = signal.lfilter(g.b, g.a, e)
        assert np.max(np.abs(u - ref)) <= 1e-12 * max(1.0, np.max(np.abs(ref)))


def test_protocol_and_bumpless_reset():
    c = QftController(discretise_filter(paper_g(), 0.01), discretise_filter(paper_f(), 0.01))
    assert isinstance(c, Controller) and c.ts_s == 0.01
    c.reset(5000.0, 5000.0, 0.37)
    u = [c.step(5000.0, 5000.0) for _ in range(500)]
    assert np.allclose(u, 0.37, atol=1e-9)


def _p2_closed_loop(controller, r_n, n, k=10000.0, t1=0.2, t2=5.0, ts=0.01):
    """ZOH-exact P2 plant under the controller; returns force and duty."""
    plant = control.sample_system(control.tf([k], np.polymul([t1, 1], [t2, 1])), ts, method="zoh")
    ss = control.ss(plant)
    x = np.zeros((ss.A.shape[0], 1))
    ys, us = [], []
    controller.reset(0.0, 0.0, 0.0)
    y = 0.0
    for _ in range(n):
        u = controller.step(r_n, y)
        x = ss.A @ x + ss.B * u
        y = float((ss.C @ x + ss.D * u)[0, 0])
        ys.append(y)
        us.append(u)
    return np.array(ys), np.array(us)


def test_anti_windup_prevents_windup_overshoot():
    # a set-point the duty limit cannot reach quickly: the duty saturates for a long time
    g = discretise_filter(paper_g() * 10, 0.01)
    lim = (-0.3, 0.3)
    r = 2500.0
    y_aw, u_aw = _p2_closed_loop(QftController(g, None, duty_limits=lim, anti_windup=True), r, 3000)
    y_plain, _ = _p2_closed_loop(QftController(g, None, duty_limits=lim, anti_windup=False), r, 3000)
    assert np.any(u_aw == lim[1])                      # it did saturate
    os_aw = (y_aw.max() - r) / r
    os_plain = (y_plain.max() - r) / r
    assert os_plain > 0.1                              # the plain realisation winds up
    assert os_aw < 0.02                                # the anti-windup one does not
    assert abs(y_aw[-1] - r) / r < 0.01                # and still reaches the set-point


def test_duty_unsat_is_the_unclipped_output():
    # without anti-windup the unsaturated output is exactly the linear filter of the error,
    # whatever the clipping; the returned duty is its clipped value
    g = discretise_filter(paper_g(), 0.01)
    _, y = _linear_signals(n=2000, seed=3)
    y = 400.0 * y
    lim = (-0.2, 0.3)
    c = QftController(g, None, duty_limits=lim, anti_windup=False)
    c.reset(0.0, 0.0, 0.9)
    assert c.duty_unsat == lim[1]          # the clipped initial duty
    c.reset(0.0, 0.0, 0.0)
    u, v = [], []
    for yk in y:
        u.append(c.step(0.0, yk))
        v.append(c.duty_unsat)
        assert c.saturated == (u[-1] != v[-1])
    u, v = np.array(u), np.array(v)
    ref = signal.lfilter(g.b, g.a, -y)
    assert np.max(np.abs(v - ref)) <= 1e-9 * max(1.0, np.max(np.abs(ref)))
    assert np.array_equal(u, np.clip(v, *lim))
    assert np.any(v > lim[1]) and np.any(v < lim[0])   # it did saturate on both sides
    # with anti-windup, duty_unsat is still the v that was clipped into the returned duty
    c = QftController(g, None, duty_limits=lim, anti_windup=True)
    c.reset(0.0, 0.0, 0.0)
    for yk in y[:300]:
        uk = c.step(0.0, yk)
        assert uk == min(max(c.duty_unsat, lim[0]), lim[1])


@pytest.mark.parametrize("anti_windup", [True, False])
@pytest.mark.parametrize("prefilter", [True, False])
def test_state_space_export_reproduces_step(anti_windup, prefilter, replay_state_space):
    ts = 0.01
    c = QftController(discretise_filter(paper_g(), ts), discretise_filter(paper_f(), ts) if prefilter else None,
                      duty_limits=(-0.8, 0.9), anti_windup=anti_windup)
    d = c.to_state_space()
    rng = np.random.default_rng(3)
    n = 400
    r = 5000.0 + np.repeat(rng.uniform(-3000, 3000, n // 50), 50)   # steps that saturate the duty
    y = 5000.0 + 40.0 * rng.standard_normal(n)
    c.reset(r[0], y[0], 0.45)
    u_ref = np.array([c.step(rk, yk) for rk, yk in zip(r, y, strict=True)])
    u, _ = replay_state_space(d, r, y, 0.45)
    assert np.any(u_ref == 0.9) and np.any(u_ref == -0.8)
    np.testing.assert_allclose(u, u_ref, rtol=0, atol=1e-9)
    nf = (len(c._fb) - 1) + (len(c._fa) - 1)
    assert d["f_a"].shape == (nf, nf) and d["a"].shape == (3 * (len(c._a) - 1),) * 2
    assert all(isinstance(v, float) or isinstance(v, np.ndarray) for v in d.values())


def test_inverse_tustin_is_the_inverse_of_tustin():
    for ts in (0.01, 0.1):
        g = control.tf([3.0, 2.0, 50.0], [0.01, 1.0, 4.0, 0.0])
        gd = control.sample_system(g, ts, method="tustin")
        num, den = inverse_tustin(list(gd.num[0][0]), list(gd.den[0][0]), ts)
        scale = den[-2] / 4.0          # the continuous pair is unique up to a common factor
        np.testing.assert_allclose(np.asarray(num) / scale, [0.0, 3.0, 2.0, 50.0][-len(num):], rtol=1e-8, atol=1e-8)
        np.testing.assert_allclose(np.asarray(den) / scale, [0.01, 1.0, 4.0, 0.0], rtol=1e-8, atol=1e-9)
        # and back: its Tustin discretisation is the discrete controller, and the responses agree
        # at the warped frequency
        back = control.sample_system(control.tf(num, den), ts, method="tustin")
        np.testing.assert_allclose(np.asarray(back.num[0][0]) / back.den[0][0][0],
                                   np.asarray(gd.num[0][0]) / gd.den[0][0][0], rtol=1e-8, atol=1e-12)
        w = np.array([0.5, 5.0, 20.0])
        warped = 2 / ts * np.arctan(w * ts / 2)
        np.testing.assert_allclose(control.frequency_response(control.tf(num, den), w).complex.ravel(),
                                   control.frequency_response(gd, warped).complex.ravel(), rtol=1e-8)


def test_inverse_tustin_refuses_a_pole_at_minus_one_and_a_bad_period():
    with pytest.raises(SpecError, match="z = -1"):
        inverse_tustin([1.0], [1.0, 1.0], 0.01)          # 1/(z + 1)
    with pytest.raises(SpecError, match="ts_s"):
        inverse_tustin([1.0], [1.0, -0.5], 0.0)
