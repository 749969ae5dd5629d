"""Per-step validation metrics against analytic responses."""

from __future__ import annotations

import math

import control
import numpy as np

from workbench.pipelines.analysis.metrics import Limits, step_rows
from workbench.rig.base import Recording

TS = 0.01
LIMITS = Limits(duty_min=-1.0, duty_max=1.0, relief_pressure_pa=7.4e6, stroke_m=0.3)


def _recording(force, duty=None, pressure=1e6, position=0.1):
    n = len(force)
    cols = {
        "k": np.arange(n), "t_s": np.arange(n) * TS, "duty": np.full(n, 0.3) if duty is None else duty,
        "force_n": force, "pressure_a_pa": np.full(n, pressure), "pressure_b_pa": np.full(n, 2e5),
        "current_a": np.full(n, 5.0), "speed_rad_s": np.zeros(n), "position_m": np.full(n, position),
        "supply_power_w": np.full(n, 100.0),
    }
    return Recording(columns=cols)


def test_first_order_step_matches_closed_form():
    tau = 0.3
    n_lead, n_step = 100, 500
    t = np.arange(n_step) * TS
    y = np.concatenate([np.full(n_lead, 1000.0), 1000.0 + 1000.0 * (1 - np.exp(-t / tau))])
    rows = step_rows(_recording(y), [(n_lead, 1000.0, 2000.0)], ts_s=TS, limits=LIMITS)
    (row,) = rows
    assert row["overshoot"] == 0.0
    assert math.isclose(row["settling_time_s"], tau * math.log(50), rel_tol=0.02)
    assert math.isclose(row["rise_time_s"], tau * math.log(9), rel_tol=0.02)
    assert abs(row["sse_n"]) < 1.0
    assert math.isclose(row["energy_j"], 100.0 * (n_step - 1) * TS, rel_tol=1e-9)
    assert row["passed"] and not row["limited"]


def test_overshoot_fails_the_spec_and_saturation_is_flagged_not_failed():
    n_lead, n_step = 50, 400
    t = np.arange(n_step) * TS
    wn, z = 8.0, 0.3
    sys = control.tf([wn**2], [1, 2 * z * wn, wn**2])
    _, s = control.step_response(sys, T=t)
    y = np.concatenate([np.zeros(n_lead), 1000.0 * np.asarray(s)])
    (row,) = step_rows(_recording(y), [(n_lead, 0.0, 1000.0)], ts_s=TS, limits=LIMITS)
    expected = math.exp(-z * math.pi / math.sqrt(1 - z**2))
    assert math.isclose(row["overshoot"], expected, rel_tol=0.02)
    assert not row["passed"] and "overshoot" in row["fail_reason"]

    duty = np.full(len(y), 0.5)
    duty[n_lead + 1:n_lead + 60] = 1.0  # at the limit for 0.59 s of a 4 s window
    # saturating during part of a transit that could be completed: still counted (and still failing)
    (row,) = step_rows(_recording(y, duty=duty), [(n_lead, 0.0, 1000.0)], ts_s=TS, limits=LIMITS,
                       min_transit_s=[0.5], settle_s=1.5)
    assert not row["limited"] and not row["passed"] and "overshoot" in row["fail_reason"]
    assert math.isclose(row["time_saturated_s"], 59 * TS)
    # the same (settled) response is counted even when the physics estimate says it is slow
    (row,) = step_rows(_recording(y, duty=duty), [(n_lead, 0.0, 1000.0)], ts_s=TS, limits=LIMITS,
                       min_transit_s=[3.0], settle_s=1.5)
    assert not row["limited"]
    # a ramp still short of the target at the end: excused only when full duty could not do better
    ramp = np.concatenate([np.zeros(n_lead), 1000.0 * np.minimum(t / 5.0, 1.0)])
    (row,) = step_rows(_recording(ramp, duty=duty), [(n_lead, 0.0, 1000.0)], ts_s=TS, limits=LIMITS,
                       min_transit_s=[3.0], settle_s=1.5)
    assert row["limited"] and "slew-limited" in row["limit_reason"]
    assert not row["passed"] and row["fail_reason"] == ""
    (row,) = step_rows(_recording(ramp, duty=duty), [(n_lead, 0.0, 1000.0)], ts_s=TS, limits=LIMITS,
                       min_transit_s=[0.5], settle_s=1.5)
    assert not row["limited"] and not row["passed"] and "steady-state error" in row["fail_reason"]


def test_envelope_check_detects_a_response_outside():
    tl = control.tf([1.0], [0.5, 1.0])
    tu = control.tf([1.0], [0.1, 1.0])
    n_lead, n_step = 10, 300
    t = np.arange(n_step) * TS
    mid = 1 - np.exp(-t / 0.25)
    y = np.concatenate([np.zeros(n_lead), 500.0 * mid])
    (row,) = step_rows(_recording(y), [(n_lead, 0.0, 500.0)], ts_s=TS, limits=LIMITS, tl=tl, tu=tu,
                       envelope_check=True)
    assert row["envelope_checked"] and row["inside_envelope"]
    slow = 1 - np.exp(-t / 1.0)
    y = np.concatenate([np.zeros(n_lead), 500.0 * slow])
    (row,) = step_rows(_recording(y), [(n_lead, 0.0, 500.0)], ts_s=TS, limits=LIMITS, tl=tl, tu=tu,
                       envelope_check=True)
    assert not row["inside_envelope"] and row["envelope_excess_n"] > 0.02 * 500
    # a downward step uses the mirrored envelope
    y = np.concatenate([np.full(n_lead, 500.0), 500.0 - 500.0 * mid])
    (row,) = step_rows(_recording(y), [(n_lead, 500.0, 0.0)], ts_s=TS, limits=LIMITS, tl=tl, tu=tu,
                       envelope_check=True)
    assert row["inside_envelope"]
