"""Open- and closed-loop runners, checked against closed-form discrete responses from python-control."""

from __future__ import annotations

import control
import numpy as np
import pytest

from workbench.design.pid import PidController
from workbench.rig.base import Recording, RigParamError
from workbench.rig.linear import LinearRig
from workbench.rig.loop import run_closed_loop, run_open_loop
from workbench.rig.replay import ReplayRig

K, T1, T2, TS = 11310.0, 0.13, 6.8, 0.01
PRELOAD = 5000.0


def _clean_rig(**kw) -> LinearRig:
    return LinearRig(K, T1, T2, ts_s=TS, noise_n=0.0, quantum_n=0.0, **kw)


class PController:
    def __init__(self, kp: float) -> None:
        self.kp = kp

    ts_s = TS

    def reset(self, r_n, y_n, u0):
        self.u0 = u0

    def step(self, r_n, y_n):
        return self.u0 + self.kp * (r_n - y_n)


def _plant_zoh() -> control.TransferFunction:
    return control.c2d(control.tf([K], [T1 * T2, T1 + T2, 1.0]), TS, method="zoh")


@pytest.mark.parametrize("delay", [0, 1, 3])
def test_closed_loop_matches_the_discrete_feedback_formula(delay):
    kp = 2e-4
    n = 300
    r = np.full(n, PRELOAD + 400.0)
    rec = run_closed_loop(_clean_rig(), PController(kp), r, preload_n=PRELOAD, compute_delay_samples=delay)
    assert rec.aborted is None and len(rec) == n + 1
    z = control.tf([1.0, 0.0], [1.0], TS)
    loop = kp * _plant_zoh() * z ** (-delay)
    t_cl = control.feedback(loop, 1)
    dev = np.append(r, r[-1]) - PRELOAD  # set-point deviation at each row
    ref = control.forced_response(t_cl, T=np.arange(n + 1) * TS, U=dev).outputs
    np.testing.assert_allclose(rec["force_n"] - PRELOAD, ref, atol=1e-6 * 400)


def test_bumpless_start_holds_the_equilibrium():
    pid = PidController.from_paper("pid75", TS, derivative_filter_s=0.02)
    rig = _clean_rig()
    rec = run_closed_loop(rig, pid, np.full(200, PRELOAD), preload_n=PRELOAD)
    np.testing.assert_allclose(rec["duty"][1:], PRELOAD / K, atol=1e-12)
    np.testing.assert_allclose(rec["force_n"], PRELOAD, atol=1e-9)
    np.testing.assert_allclose(rec["duty_unsat"], PRELOAD / K, atol=1e-12)


def test_recording_carries_setpoint_and_unsaturated_duty():
    pid = PidController(1e-3, 0.0, 0.0, ts_s=TS, duty_limits=(0.0, 0.6))
    r = np.concatenate([np.full(10, PRELOAD), np.full(40, PRELOAD + 2000.0)])
    rec = run_closed_loop(_clean_rig(), pid, r, preload_n=PRELOAD)
    assert set(rec.columns) >= {"setpoint_n", "duty_unsat", "force_n", "duty", "k"}
    np.testing.assert_array_equal(rec["setpoint_n"], np.append(r, r[-1]))
    saturated = rec["duty_unsat"] > 0.6
    assert saturated.any() and np.all(rec["duty"][saturated] == 0.6)
    np.testing.assert_allclose(rec["duty"][~saturated][1:], rec["duty_unsat"][~saturated][1:], atol=1e-15)


def test_realtime_pacing_gives_the_same_samples():
    args = dict(preload_n=PRELOAD)
    r = np.full(15, PRELOAD + 100.0)
    a = run_closed_loop(LinearRig(K, T1, T2, seed=4), PController(2e-4), r, **args)
    b = run_closed_loop(LinearRig(K, T1, T2, seed=4), PController(2e-4), r, realtime=True, **args)
    for name in a.columns:
        np.testing.assert_array_equal(a[name], b[name])


def test_progress_is_reported_up_to_the_end():
    calls: list[tuple[int, int]] = []
    run_open_loop(ReplayRig(_record(50)), np.full(50, 0.5), preload_n=PRELOAD, progress=lambda k, n: calls.append((k, n)))
    assert calls[-1] == (50, 50)
    assert [c[0] for c in calls] == sorted(c[0] for c in calls)


def _record(n: int) -> Recording:
    return run_open_loop(LinearRig(K, T1, T2, seed=2), np.full(n, 0.5), preload_n=PRELOAD)


def test_fast_path_and_stepping_agree():
    duty = 0.44 + 0.05 * np.sin(np.arange(120) / 5.0)
    fast = run_open_loop(LinearRig(K, T1, T2, seed=8), duty, preload_n=PRELOAD)
    stepped = run_open_loop(LinearRig(K, T1, T2, seed=8), duty, preload_n=PRELOAD,
                            supervisor_limits={})  # supervisor on: the stepping path
    for name in fast.columns:
        np.testing.assert_array_equal(fast[name], stepped[name])


def test_open_loop_matches_zoh_step_response():
    n = 200
    rec = run_open_loop(_clean_rig(), np.full(n, PRELOAD / K + 0.1), preload_n=PRELOAD)
    ref = control.forced_response(_plant_zoh(), T=np.arange(n + 1) * TS, U=np.r_[np.full(n, 0.1), 0.1]).outputs
    np.testing.assert_allclose(rec["force_n"] - PRELOAD, ref, atol=1e-7 * K)


def test_rig_failure_mid_run_keeps_the_samples():
    replay = ReplayRig(_record(30))
    rec = run_open_loop(replay, np.full(50, 0.5), preload_n=PRELOAD)
    assert rec.aborted == "end_of_recording" and len(rec) == 31
    assert rec.events[-1]["kind"] == "rig_error" and rec.events[-1]["k"] == 31


def test_controller_bug_reraises_after_duty_zero():
    class Broken(PController):
        def step(self, r_n, y_n):
            if self.n == 3:
                raise ZeroDivisionError("bug")
            self.n += 1
            return 0.5

    commands: list[float] = []

    class Spy(LinearRig):
        def step(self, duty):
            commands.append(duty)
            return super().step(duty)

    ctrl = Broken(0.0)
    ctrl.n = 0
    with pytest.raises(ZeroDivisionError):
        run_closed_loop(Spy(K, T1, T2), ctrl, np.full(10, PRELOAD), preload_n=PRELOAD)
    assert commands == [0.5, 0.5, 0.5, 0.0]


def test_bad_arguments_raise():
    rig = _clean_rig()
    with pytest.raises(RigParamError):
        run_closed_loop(rig, PidController(1e-3, 0, 0, ts_s=0.02), np.full(5, PRELOAD), preload_n=PRELOAD)
    with pytest.raises(RigParamError):
        run_closed_loop(rig, PController(1e-3), np.array([PRELOAD, np.nan]), preload_n=PRELOAD)
    with pytest.raises(RigParamError):
        run_open_loop(rig, np.ones((3, 2)), preload_n=PRELOAD)
    with pytest.raises(RigParamError):
        run_open_loop(rig, np.full(3, 0.5), preload_n=PRELOAD, supervisor_limits={"force_mx": 1.0})


# --- the LinearRig reference plant itself ---------------------------------------------------

def test_linear_rig_delay_shifts_the_response():
    duty = np.r_[np.full(5, PRELOAD / K), np.full(100, PRELOAD / K + 0.1)]
    plain = run_open_loop(_clean_rig(), duty, preload_n=PRELOAD)["force_n"]
    delayed = run_open_loop(_clean_rig(delay_samples=4), duty, preload_n=PRELOAD)["force_n"]
    np.testing.assert_allclose(delayed[4:], plain[:-4], atol=1e-9)
    np.testing.assert_allclose(delayed[:9], PRELOAD, atol=1e-9)


def test_linear_rig_noise_and_quantisation():
    n = 4000
    noisy = run_open_loop(LinearRig(K, T1, T2, noise_n=2.0, quantum_n=0.5, seed=3), np.full(n, 0.5),
                          preload_n=PRELOAD)["force_n"]
    clean = run_open_loop(_clean_rig(), np.full(n, 0.5), preload_n=PRELOAD)["force_n"]
    np.testing.assert_allclose(noisy / 0.5, np.round(noisy / 0.5), atol=1e-9)
    err = noisy - clean
    assert abs(err.mean()) < 0.2 and 1.8 < err.std() < 2.2  # sqrt(4 + 0.5^2/12) = 2.005 N


def test_linear_rig_rejects_bad_parameters():
    from workbench.rig.base import RigError

    for kwargs, field in (({"t1_s": 0.0}, "t1_s"), ({"noise_n": -1.0}, "noise_n"),
                          ({"delay_samples": -1}, "delay_samples"), ({"stiffness_n_per_m": 0.0}, "stiffness_n_per_m")):
        args = {"k_n_per_duty": K, "t1_s": T1, "t2_s": T2, **kwargs}
        with pytest.raises(RigParamError) as info:
            LinearRig(**args)
        assert info.value.field == field
    rig = _clean_rig()
    with pytest.raises(AttributeError):
        rig.equilibrium_duty  # noqa: B018
    with pytest.raises(RigError):
        rig.step(0.5)
    with pytest.raises(RigParamError):
        rig.start(2 * K)
    rig.start(PRELOAD)
    with pytest.raises(RigError) as info:
        rig.step(float("nan"))
    assert info.value.reason == "bad_command"
    assert rig.step(3.0).duty == 1.0  # saturated, and the applied duty is recorded
