"""The compiled closed loop against the stepped one: same samples, noise, stops, events and rig state."""

from __future__ import annotations

import dataclasses

import control
import numpy as np
import pytest

from workbench.design import QftController, controller_dict, filter_from_dict
from workbench.design import discretise_filter as discretise
from workbench.design.paper import paper_f, paper_g
from workbench.design.pid import PidController
from workbench.rig import RigParams, SimulatedRig
from workbench.rig.base import (
    ExportsStateSpace,
    HasEquilibrium,
    RigParamError,
    SupportsCompiledLoop,
    SupportsOpenLoop,
)
from workbench.rig.closed_loop import ControllerStateSpace, LoopCase, run_closed_loop_batch
from workbench.rig.linear import LinearRig
from workbench.rig.loop import run_closed_loop

P30 = dataclasses.replace(RigParams(), stiffness_n_per_m=30e3)
TS = P30.ts_s
LIM = (P30.duty_min, P30.duty_max)
PRELOAD = 5000.0
#: 1 s at the preload, then a large step up and a large step down: the duty saturates both ways
R = np.r_[np.full(100, PRELOAD), np.full(250, 8000.0), np.full(250, 2000.0)]


def _design_qft() -> QftController:
    """A QFT controller as the validate stage builds it from a design's ``controller.json``."""
    s = control.tf("s")
    g = 0.02 * (s / 3 + 1) * (s / 40 + 1) / (s * (s / 80 + 1) * (s / 150 + 1))
    f = 1 / ((s / 4 + 1) * (s / 9 + 1))
    d = controller_dict(g, f, TS)
    return QftController(filter_from_dict(d["G"]["discrete"]), filter_from_dict(d["F"]["discrete"]),
                         duty_limits=LIM, anti_windup=True)


CONTROLLERS = {
    "qft_design": _design_qft,
    "paper": lambda: QftController(discretise(paper_g(), TS), discretise(paper_f(), TS), duty_limits=LIM),
    "qft_no_prefilter_no_aw": lambda: QftController(discretise(paper_g(), TS), None, duty_limits=LIM,
                                                    anti_windup=False),
    # the validate stage's baselines: filtered derivative, conditional integration
    "pid75": lambda: PidController.from_paper("pid75", TS, duty_limits=LIM, derivative_filter_s=0.02,
                                              anti_windup="clamp"),
    "pid30": lambda: PidController.from_paper("pid30", TS, duty_limits=LIM, derivative_filter_s=0.02,
                                              anti_windup="clamp"),
    "pid30_back_calculation_on_error": lambda: PidController.from_paper(
        "pid30", TS, duty_limits=LIM, derivative_filter_s=0.02, derivative_on="error"),
}
#: the QFT realisations are direct forms summed like numpy's dot: bit-identical
EXACT = {"qft_design", "paper", "qft_no_prefilter_no_aw"}


def _both(make, r=R, *, seed=4, noise=True, params=P30, **kw):
    rigs, recs = [], []
    for compiled in (False, True):
        rig = SimulatedRig(params, seed=seed, noise=noise)
        recs.append(run_closed_loop(rig, make(), r, preload_n=PRELOAD, compiled=compiled, **kw))
        rigs.append(rig)
    return recs, rigs


def _assert_same(a, b, rigs, *, exact: bool) -> dict[str, float]:
    assert list(a.columns) == list(b.columns)
    assert len(a) == len(b) and a.aborted == b.aborted and a.events == b.events
    assert (a.n_late, a.n_missing) == (b.n_late, b.n_missing)
    diffs = {}
    for name in a.columns:
        x, y = np.asarray(a[name]), np.asarray(b[name])
        assert x.dtype == y.dtype, name
        if exact or name in ("k", "t_s", "setpoint_n"):
            np.testing.assert_array_equal(y, x, err_msg=name)
        else:
            # relative to the channel's scale (the current and the power cross 0)
            scale = max(1.0, float(np.max(np.abs(x))))
            diffs[name] = float(np.max(np.abs(x - y))) / scale
            assert diffs[name] <= 1e-9, (name, diffs[name])
    # the rigs end in the same state, at the same sample, with their generators at the same place
    assert rigs[0].k == rigs[1].k
    np.testing.assert_allclose(rigs[1].state, rigs[0].state, rtol=0 if exact else 1e-9, atol=0)
    assert rigs[0]._rng.standard_normal() == rigs[1]._rng.standard_normal()
    return diffs


@pytest.mark.parametrize("delay", [0, 1, 3])
@pytest.mark.parametrize("name", sorted(CONTROLLERS))
def test_compiled_equals_stepped_with_saturation(name, delay):
    (a, b), rigs = _both(CONTROLLERS[name], compute_delay_samples=delay)
    assert a.aborted is None and len(a) == len(R) + 1
    # the duty saturated at both limits and the controller's output went beyond them
    assert np.any(a["duty"] == LIM[1]) and np.any(a["duty"] == LIM[0])
    assert np.max(a["duty_unsat"]) > LIM[1] and np.min(a["duty_unsat"]) < LIM[0]
    _assert_same(a, b, rigs, exact=name in EXACT)


def test_anti_windup_is_active_in_the_compiled_loop():
    """Without anti-windup the integrator winds up during the saturated transit (the unsaturated
    output grows far beyond the limit and the force overshoots); the exports carry the difference."""
    def pid(aw):
        return lambda: PidController.from_paper("pid75", TS, duty_limits=LIM, derivative_filter_s=0.02,
                                                anti_windup=aw)
    r = np.r_[np.full(50, PRELOAD), np.full(600, 6500.0)]
    n_saturated, overshoot = {}, {}
    for aw in ("clamp", "back_calculation", None):
        (a, b), rigs = _both(pid(aw), r, noise=False)
        _assert_same(a, b, rigs, exact=False)
        n_saturated[aw] = int(np.sum(b["duty"] == LIM[1]))
        overshoot[aw] = float(np.max(b["force_n"]) - 6500.0)
    assert overshoot[None] > 100.0 and overshoot["clamp"] < 0.0 and overshoot["back_calculation"] < 0.0
    assert n_saturated[None] > n_saturated["clamp"] > n_saturated["back_calculation"] > 100


def test_noise_off_and_a_second_experiment_on_the_same_rig():
    make = CONTROLLERS["paper"]
    for noise in (False, True):
        rigs, recs = [], []
        for compiled in (False, True):
            rig = SimulatedRig(P30, seed=7, noise=noise)
            first = run_closed_loop(rig, make(), R[:200], preload_n=PRELOAD, compiled=compiled)
            second = run_closed_loop(rig, make(), R[:300], preload_n=PRELOAD, compiled=compiled)
            rigs.append(rig)
            recs.append((first, second))
        for i in range(2):
            _assert_same(recs[0][i], recs[1][i], rigs, exact=True)


@pytest.mark.parametrize("name", ["paper", "pid75"])
@pytest.mark.parametrize("delay", [0, 2])
def test_safety_stop_is_the_same(name, delay):
    limits = {"force_max_n": 5800.0, "pressure_max_pa": 7.0e6}
    (a, b), rigs = _both(CONTROLLERS[name], compute_delay_samples=delay, supervisor=limits)
    assert a.aborted == "force_limit" and len(a) < len(R)
    assert [e["kind"] for e in b.events] == ["force_limit", "safe_stop"]
    assert b["duty"][-1] == 0.0 and b["duty_unsat"][-1] == 0.0 and b["force_n"][-2] > 5800.0
    _assert_same(a, b, rigs, exact=name in EXACT)


def test_pressure_and_stroke_limits_and_a_breach_at_start():
    for limits, reason in (({"pressure_max_pa": 5.0e6}, "pressure_limit"),
                           ({"stroke_max_m": 0.2}, "stroke_limit"),
                           ({"force_max_n": 4000.0}, "force_limit")):
        (a, b), rigs = _both(CONTROLLERS["pid30"], supervisor=limits)
        assert a.aborted == reason, (limits, a.aborted)
        _assert_same(a, b, rigs, exact=False)
    assert len(a) == 2  # breach at the start sample, then the safe stop


def test_dispatch_and_forcing():
    make = CONTROLLERS["pid75"]
    ctrl = make()
    run_closed_loop(SimulatedRig(P30, seed=1), ctrl, R[:50], preload_n=PRELOAD)
    assert ctrl.duty_unsat == 0.0 and ctrl._x_prev is None  # compiled by default: never stepped
    ctrl = make()
    run_closed_loop(SimulatedRig(P30, seed=1), ctrl, R[:50], preload_n=PRELOAD, compiled=False)
    assert ctrl._x_prev is not None
    linear = LinearRig(11310.0, 0.13, 6.8, ts_s=TS)
    with pytest.raises(RigParamError, match="compiled"):
        run_closed_loop(linear, make(), R[:50], preload_n=PRELOAD, compiled=True)
    with pytest.raises(RigParamError, match="compiled"):
        run_closed_loop(SimulatedRig(P30), make(), R[:50], preload_n=PRELOAD, compiled=True,
                        supervisor={"watchdog_s": 10.0})
    with pytest.raises(RigParamError, match="compiled"):
        run_closed_loop(SimulatedRig(P30), make(), R[:50], preload_n=PRELOAD, compiled=True, realtime=True)
    # the stepped path on the linear rig still works by default
    assert run_closed_loop(linear, make(), R[:50], preload_n=PRELOAD).aborted is None


def test_capability_protocols():
    rig = SimulatedRig(P30)
    assert isinstance(rig, SupportsCompiledLoop) and isinstance(rig, SupportsOpenLoop)
    rig.start(PRELOAD)
    assert isinstance(rig, HasEquilibrium)
    linear = LinearRig(11310.0, 0.13, 6.8, ts_s=TS)
    assert not isinstance(linear, SupportsCompiledLoop) and isinstance(linear, SupportsOpenLoop)
    for make in CONTROLLERS.values():
        assert isinstance(make(), ExportsStateSpace)


def test_batch_equals_single_runs():
    p75 = dataclasses.replace(RigParams(), stiffness_n_per_m=75e3)
    cases = [
        LoopCase(P30, CONTROLLERS["paper"](), R, PRELOAD, seed=1),
        LoopCase(p75, CONTROLLERS["pid75"](), R[:400], PRELOAD, seed=2, compute_delay_samples=1),
        LoopCase(P30, CONTROLLERS["qft_design"](), R[:300], PRELOAD, seed=3, noise=False),
        LoopCase(p75, CONTROLLERS["pid30"](), R, PRELOAD, seed=4, limits={"force_max_n": 5800.0}),
        LoopCase(P30, CONTROLLERS["pid30"](), R, PRELOAD, seed=5, limits={"force_max_n": 4000.0}),
    ]
    batch = run_closed_loop_batch(cases)
    assert [r.aborted for r in batch] == [None, None, None, "force_limit", "force_limit"]
    for case, rec in zip(cases, batch, strict=True):
        rig = SimulatedRig(case.params, seed=case.seed, noise=case.noise)
        ref = run_closed_loop(rig, case.controller, case.setpoint_n, preload_n=case.preload_n,
                              compute_delay_samples=case.compute_delay_samples, supervisor=case.limits,
                              compiled=True)
        assert rec.events == ref.events and rec.aborted == ref.aborted
        for name in ref.columns:
            np.testing.assert_array_equal(rec[name], ref[name], err_msg=name)


def test_state_space_mapping_is_declared_and_rejected_by_name():
    d = dict(CONTROLLERS["paper"]().to_state_space())
    ss = ControllerStateSpace.from_mapping(d)
    assert ss.n_states == 9 and ss.n_prefilter_states == 6
    with pytest.raises(RigParamError, match="b_vv"):
        ControllerStateSpace.from_mapping({**d, "b_vv": d["b_v"]})
    with pytest.raises(RigParamError, match="x_min"):
        ControllerStateSpace.from_mapping({k: v for k, v in d.items() if k != "x_min"})
    with pytest.raises(RigParamError, match="shape"):
        ControllerStateSpace.from_mapping({**d, "a": np.zeros((2, 2))})
    with pytest.raises(RigParamError, match="non-finite"):
        ControllerStateSpace.from_mapping({**d, "c": np.full_like(d["c"], np.nan)})
    with pytest.raises(RigParamError, match="ts_s"):
        ControllerStateSpace.from_mapping({**CONTROLLERS["pid75"]().to_state_space(), "ts_s": -1.0})


def test_kernel_products_sum_like_the_stepped_controllers():
    """The QFT's bit-identity rests on this: the kernel's products are summed exactly as the
    stepped controllers sum theirs (in index order, no fused multiply-add, no BLAS), so it holds
    on every CPU; and that order is plain IEEE arithmetic, a Python loop over floats."""
    from workbench.design.discrete import ordered_dot
    from workbench.rig.closed_loop import _dot

    rng = np.random.default_rng(0)
    for n in range(1, 10):
        for _ in range(200):
            row, x = rng.standard_normal(n), rng.standard_normal(n) * 1e3
            acc = 0.0
            for a, b in zip(row.tolist(), x.tolist(), strict=True):
                acc = acc + a * b
            assert _dot(row, x, 0.0) == ordered_dot(row, x) == acc


def test_a_given_supervisor_records_the_compiled_run():
    from workbench.rig.safety import SafetySupervisor

    recs, sups = [], []
    for compiled in (False, True):
        rig = SimulatedRig(P30, seed=9)
        sup = SafetySupervisor.from_limits(rig, {"force_max_n": 5800.0})
        recs.append(run_closed_loop(sup, CONTROLLERS["paper"](), R, preload_n=PRELOAD, compiled=compiled))
        sups.append(sup)
    assert recs[0].aborted == recs[1].aborted == "force_limit"
    assert sups[0].events == sups[1].events and sups[0].stop_sample == sups[1].stop_sample
    assert sups[0].breach_sample == sups[1].breach_sample and sups[1].tripped is not None
    for name in recs[0].columns:
        np.testing.assert_array_equal(recs[1][name], recs[0][name], err_msg=name)


# --- the open loop behind a supervisor runs in the same kernel (feedforward "controller") ---------

def _open_both(duty, limits, *, seed=7, noise=True):
    from workbench.rig.loop import run_open_loop

    rigs, recs = [], []
    for compiled in (False, True):
        rig = SimulatedRig(P30, seed=seed, noise=noise)
        recs.append(run_open_loop(rig, duty, preload_n=PRELOAD, supervisor_limits=limits, compiled=compiled))
        rigs.append(rig)
    return recs, rigs


def test_supervised_open_loop_is_compiled_and_equals_stepping():
    from workbench.rig.signals import prbs

    duty = prbs(7, amplitude=0.5, bit_period_s=0.1, n_periods=1, offset=0.45, limits=None)
    duty = np.r_[duty, np.full(50, 3.0), np.full(50, -3.0)]   # beyond the rig's duty limits too
    (a, b), rigs = _open_both(duty, {"force_max_n": 1e6})
    assert a.aborted is None and len(a) == len(duty) + 1
    assert "setpoint_n" not in b.columns and "duty_unsat" not in b.columns
    _assert_same(a, b, rigs, exact=True)
    assert b["duty"].max() == P30.duty_max and b["duty"].min() == P30.duty_min


def test_supervised_open_loop_safety_stop_is_the_same():
    duty = np.r_[np.full(100, 0.45), np.full(400, 1.0)]
    for limits, reason in (({"force_max_n": 5800.0}, "force_limit"), ({"pressure_max_pa": 5.0e6}, "pressure_limit"),
                           ({"force_max_n": 4000.0}, "force_limit")):
        (a, b), rigs = _open_both(duty, limits)
        assert a.aborted == reason and len(a) < len(duty), (limits, a.aborted)
        assert [e["kind"] for e in b.events] == [reason, "safe_stop"] and b["duty"][-1] == 0.0
        _assert_same(a, b, rigs, exact=True)


def test_supervised_open_loop_dispatch():
    """Behind a supervisor the simulated rig runs compiled (one progress call, at the end); a watchdog
    (wall clock) or a rig without the compiled loop steps (a progress call every few samples);
    the samples are the same either way."""
    from workbench.rig.loop import run_open_loop

    duty = np.full(300, 0.5)

    def run(rig, limits, **kw):
        calls = []
        rec = run_open_loop(rig, duty, preload_n=PRELOAD, supervisor_limits=limits,
                            progress=lambda k, n: calls.append(k), **kw)
        return rec, len(calls)

    linear, n_linear = run(LinearRig(1e4, 0.1, 0.01, seed=2), {})
    assert n_linear > 10
    sim, n_sim = run(SimulatedRig(P30, seed=3), {})
    assert n_sim == 1
    watchdog, n_watchdog = run(SimulatedRig(P30, seed=3), {"watchdog_s": 60.0})
    stepped, n_stepped = run(SimulatedRig(P30, seed=3), {}, compiled=False)
    assert n_watchdog > 10 and n_stepped > 10
    np.testing.assert_array_equal(sim["force_n"], stepped["force_n"])
    np.testing.assert_array_equal(watchdog["force_n"], stepped["force_n"])
    assert len(linear) == len(duty) + 1
