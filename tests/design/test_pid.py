"""PID baselines: discretisation against closed forms, bumpless start, anti-windup."""

from __future__ import annotations

import control
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from workbench.design.paper import PAPER_PIDS
from workbench.design.pid import PidController, PidParamError
from workbench.rig.base import Controller
from workbench.rig.linear import LinearRig
from workbench.rig.loop import run_closed_loop

TS = 0.01


def test_from_paper_uses_the_converted_gains():
    for name, pid in PAPER_PIDS.items():
        c = PidController.from_paper(name, TS)
        assert (c.kp, c.ki, c.kd) == pid.gains_si()
        assert isinstance(c, Controller)
    with pytest.raises(PidParamError):
        PidController.from_paper("pid99", TS)
    with pytest.raises(TypeError):
        PidController.from_paper("pid75", TS, anti_windupp="clamp")


@pytest.mark.parametrize(("field", "kwargs"), [
    ("kp", {"kp": -1.0}), ("ki", {"ki": float("nan")}), ("ts_s", {"ts_s": 0.0}),
    ("duty_limits", {"duty_limits": (1.0, -1.0)}), ("derivative_filter_s", {"derivative_filter_s": -0.1}),
    ("derivative_on", {"derivative_on": "setpoint"}), ("anti_windup", {"anti_windup": "magic"}),
    ("tracking_time_s", {"tracking_time_s": 0.0}),
])
def test_bad_parameters_name_the_field(field, kwargs):
    args = {"kp": 1e-3, "ki": 1e-4, "kd": 0.0, "ts_s": TS, **kwargs}
    kp, ki, kd = args.pop("kp"), args.pop("ki"), args.pop("kd")
    with pytest.raises(PidParamError) as info:
        PidController(kp, ki, kd, **args)
    assert info.value.field == field


def test_pi_on_a_constant_error_is_backward_euler():
    kp, ki, u0, e = 2e-3, 5e-4, 0.3, 40.0
    c = PidController(kp, ki, 0.0, ts_s=TS, anti_windup=None)
    c.reset(1000.0, 1000.0, u0)
    got = [c.step(1000.0 + e, 1000.0) for _ in range(10)]
    np.testing.assert_allclose(got, u0 + kp * e + ki * TS * e * np.arange(1, 11), rtol=1e-12)


@pytest.mark.parametrize("tf_s", [None, 0.0, 0.005, 0.05])
def test_derivative_matches_its_discrete_transfer_function(tf_s):
    """D-only on the error: kd (1 - z^-1) / ((Tf + Ts) - Tf z^-1), from the documented law."""
    kd = 3e-4
    c = PidController(0.0, 0.0, kd, ts_s=TS, derivative_filter_s=tf_s, derivative_on="error", anti_windup=None)
    c.reset(0.0, 0.0, 0.0)
    t = np.arange(400) * TS
    e = 50.0 * np.sin(7.0 * t) + 20.0 * (t > 1.0)
    got = np.array([c.step(float(x), 0.0) for x in e])
    tf = tf_s or 0.0
    d = control.tf([kd, -kd], [tf + TS, -tf], TS)  # in z: kd (z - 1) / ((Tf + Ts) z - Tf)
    ref = control.forced_response(d, T=t, U=e).outputs
    np.testing.assert_allclose(got, ref, atol=1e-9)


def test_derivative_on_measurement_has_no_setpoint_kick():
    with_d = PidController(1e-3, 1e-4, 5e-4, ts_s=TS, derivative_filter_s=0.02)
    without_d = PidController(1e-3, 1e-4, 0.0, ts_s=TS)
    for c in (with_d, without_d):
        c.reset(5000.0, 5000.0, 0.4)
    for r in (5000.0, 5500.0, 5500.0, 5500.0):
        assert with_d.step(r, 5000.0) == pytest.approx(without_d.step(r, 5000.0), abs=1e-15)
    kick = PidController(1e-3, 1e-4, 5e-4, ts_s=TS, derivative_on="error", duty_limits=(-100.0, 100.0))
    kick.reset(5000.0, 5000.0, 0.4)
    assert kick.step(5500.0, 5000.0) - with_d.kp * 500.0 - 0.4 == pytest.approx(5e-4 * 500.0 / TS + 1e-4 * TS * 500.0)


def test_bumpless_reset():
    c = PidController.from_paper("pid30", TS, derivative_filter_s=0.02)
    c.reset(4000.0, 4000.0, 0.37)
    assert c.step(4000.0, 4000.0) == pytest.approx(0.37, abs=1e-15)
    c.reset(4000.0, 4000.0, 3.0)  # outside the limits: the integrator is clipped
    assert c.step(4000.0, 4000.0) == 1.0


def test_to_tf_is_the_continuous_law():
    c = PidController(2e-3, 4e-4, 1e-4, ts_s=TS, derivative_filter_s=0.02)
    w = 3.0
    expected = 2e-3 + 4e-4 / (1j * w) + 1e-4 * 1j * w / (0.02 * 1j * w + 1)
    assert complex(c.to_tf()(1j * w)) == pytest.approx(expected)


@settings(derandomize=True, deadline=None, max_examples=60)
@given(kp=st.floats(0, 1), ki=st.floats(0, 1), kd=st.floats(0, 0.1),
       aw=st.sampled_from(["back_calculation", "clamp", None]),
       errors=st.lists(st.floats(-1e4, 1e4), min_size=1, max_size=30))
def test_output_never_leaves_the_duty_limits(kp, ki, kd, aw, errors):
    c = PidController(kp, ki, kd, ts_s=TS, duty_limits=(-0.8, 0.9), derivative_filter_s=0.01, anti_windup=aw)
    c.reset(0.0, 0.0, 0.1)
    for e in errors:
        u = c.step(e, 0.0)
        assert -0.8 <= u <= 0.9
        assert u == min(max(c.duty_unsat, -0.8), 0.9)


def _saturating_step(anti_windup):
    """Paper PID (75 kN/m) on the reference plant: a 4 kN step that saturates the duty."""
    pid = PidController.from_paper("pid75", TS, derivative_filter_s=0.02, anti_windup=anti_windup)
    rig = LinearRig(11310.0, 0.13, 6.8, noise_n=0.0, quantum_n=0.0)
    rec = run_closed_loop(rig, pid, np.full(3000, 6000.0), preload_n=2000.0)
    assert np.any(rec["duty"] == 1.0)  # it does saturate
    return rec


def test_windup_shows_a_large_overshoot_and_anti_windup_removes_it():
    step = 4000.0
    windup = _saturating_step(None)
    assert windup["force_n"].max() - 6000.0 > 0.1 * step
    for mode in ("back_calculation", "clamp"):
        rec = _saturating_step(mode)
        f = rec["force_n"]
        assert f.max() - 6000.0 < 0.01 * step, mode
        assert abs(f[-1] - 6000.0) < 0.02 * step, mode


@pytest.mark.parametrize("aw", ["back_calculation", "clamp", None])
@pytest.mark.parametrize("derivative_on", ["measurement", "error"])
@pytest.mark.parametrize("tf", [None, 0.02])
def test_state_space_export_reproduces_step(aw, derivative_on, tf, replay_state_space):
    pid = PidController.from_paper("pid75", TS, duty_limits=(-0.7, 1.0), derivative_filter_s=tf,
                                   derivative_on=derivative_on, anti_windup=aw)
    d = pid.to_state_space()
    rng = np.random.default_rng(5)
    n = 400
    r = 5000.0 + np.repeat(rng.uniform(-3000, 3000, n // 50), 50)
    y = 5000.0 + np.cumsum(rng.normal(0, 30.0, n))
    pid.reset(r[0], y[0], 0.45)
    u_ref = np.array([pid.step(rk, yk) for rk, yk in zip(r, y, strict=True)])
    u, _ = replay_state_space(d, r, y, 0.45)
    assert np.any(u_ref == 1.0) and np.any(u_ref == -0.7)
    np.testing.assert_allclose(u, u_ref, rtol=0, atol=1e-9)
