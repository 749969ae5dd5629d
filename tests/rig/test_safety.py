"""SafetySupervisor: every limit stops with duty 0 commanded and the event recorded."""

from __future__ import annotations

import math
import time

import numpy as np
import pytest

from workbench.rig.base import Rig, RigError, RigParamError, SafetyAbort, Sample
from workbench.rig.linear import LinearRig
from workbench.rig.loop import run_closed_loop, run_open_loop
from workbench.rig.safety import SafetyLimits, SafetySupervisor

TS = 0.01
LIMITS = {"force_max_n": 9000.0, "pressure_max_pa": 7.0e6, "stroke_min_m": 0.01, "stroke_max_m": 0.29,
          "force_min_n": 100.0}
NOMINAL = {"t_s": 0.0, "duty": 0.0, "force_n": 5000.0, "pressure_a_pa": 4e6, "pressure_b_pa": 2e5,
           "current_a": 8.0, "speed_rad_s": 0.0, "position_m": 0.12, "supply_power_w": 90.0}


class ScriptedRig:
    """Returns nominal samples, except the overrides scripted for given k; records every command."""

    def __init__(self, script: dict[int, dict] | None = None) -> None:
        self.script = script or {}
        self.commands: list[float] = []
        self.k = 0
        self.closed = False

    ts_s = TS
    rig_id = "scripted"

    def _sample(self, duty: float) -> Sample:
        values = dict(NOMINAL, t_s=self.k * TS, duty=duty)
        values.update(self.script.get(self.k, {}))
        return Sample(k=self.k, **values)

    def start(self, preload_n: float) -> Sample:
        self.k = 0
        return self._sample(0.0)

    def step(self, duty: float) -> Sample:
        self.commands.append(duty)
        self.k += 1
        return self._sample(duty)

    def close(self) -> None:
        self.closed = True


def _supervised(script, **kw):
    rig = ScriptedRig(script)
    return rig, SafetySupervisor(rig, **{**LIMITS, **kw})


BREACHES = [
    ("force_limit", {"force_n": 9000.5}),
    ("force_limit", {"force_n": 99.0}),
    ("pressure_limit", {"pressure_a_pa": 7.1e6}),
    ("pressure_limit", {"pressure_b_pa": 7.1e6}),
    ("stroke_limit", {"position_m": 0.2901}),
    ("stroke_limit", {"position_m": 0.0099}),
    ("non_finite", {"force_n": math.nan}),
    ("non_finite", {"current_a": math.inf}),
]


@pytest.mark.parametrize(("reason", "override"), BREACHES)
def test_each_limit_stops_with_duty_zero_and_an_event(reason, override):
    rig, sup = _supervised({3: override})
    assert isinstance(sup, Rig)
    sup.start(5000.0)
    sup.step(0.5)
    sup.step(0.6)
    with pytest.raises(SafetyAbort) as info:
        sup.step(0.7)
    assert info.value.reason == reason and info.value.k == 3
    assert rig.commands == [0.5, 0.6, 0.7, 0.0]  # the safe stop is the last command
    kinds = [e["kind"] for e in sup.events]
    assert kinds == [reason, "safe_stop"]
    assert sup.events[0]["k"] == 3 and sup.events[0]["t_s"] == pytest.approx(3 * TS)
    assert sup.events[1]["duty"] == 0.0 and sup.stop_sample.duty == 0.0
    assert sup.breach_sample.k == 3


def test_within_limits_samples_pass_unchanged():
    rig, sup = _supervised({})
    direct = ScriptedRig({})
    assert sup.start(5000.0) == direct.start(5000.0)
    for u in np.linspace(-1, 1, 7):
        assert sup.step(float(u)) == direct.step(float(u))
    assert sup.events == []


def test_trip_is_latched_and_never_swallowed():
    rig, sup = _supervised({2: {"force_n": 1e5}})
    sup.start(5000.0)
    sup.step(0.5)
    with pytest.raises(SafetyAbort):
        sup.step(0.5)
    n_commands = len(rig.commands)
    for _ in range(3):
        with pytest.raises(SafetyAbort) as info:
            sup.step(0.5)
        assert info.value.reason == "force_limit"
    with pytest.raises(SafetyAbort):
        sup.start(5000.0)
    assert len(rig.commands) == n_commands  # nothing reached the rig after the safe stop


def test_breach_at_start_stops_too():
    rig, sup = _supervised({0: {"pressure_a_pa": 9e6}})
    with pytest.raises(SafetyAbort) as info:
        sup.start(5000.0)
    assert info.value.reason == "pressure_limit" and info.value.k == 0
    assert rig.commands == [0.0]


def test_non_finite_command_is_not_forwarded():
    rig, sup = _supervised({})
    sup.start(5000.0)
    sup.step(0.4)
    with pytest.raises(SafetyAbort) as info:
        sup.step(math.nan)
    assert info.value.reason == "non_finite" and info.value.k == 2
    assert rig.commands == [0.4, 0.0]


def test_watchdog_with_an_injected_clock():
    now = [0.0]
    rig = ScriptedRig({})
    sup = SafetySupervisor.from_limits(rig, {**LIMITS, "watchdog_s": 0.05}, clock=lambda: now[0], monitor=False)
    sup.start(5000.0)
    now[0] += 0.04
    sup.step(0.3)
    now[0] += 0.049
    sup.step(0.3)
    now[0] += 0.051
    with pytest.raises(SafetyAbort) as info:
        sup.step(0.9)
    assert info.value.reason == "watchdog" and info.value.k == 3
    assert rig.commands == [0.3, 0.3, 0.0]  # the late 0.9 was replaced by the safe stop
    assert sup.events[0]["kind"] == "watchdog"


class StallingPid:
    """A proportional controller that stalls (sleeps) once, at step ``stall_at``."""

    def __init__(self, stall_at: int, stall_s: float) -> None:
        self.stall_at, self.stall_s, self.n = stall_at, stall_s, 0
        self.returned_at: list[float] = []

    ts_s = TS

    def reset(self, r_n, y_n, u0):
        self.u0 = u0

    def step(self, r_n, y_n):
        self.n += 1
        if self.n == self.stall_at:
            time.sleep(self.stall_s)
        self.returned_at.append(time.monotonic())
        return self.u0 + 1e-4 * (r_n - y_n)


class TimedRig(LinearRig):
    """Records when each command reached the rig (monotonic clock)."""

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.command_times: list[tuple[float, float]] = []

    def step(self, duty):
        self.command_times.append((time.monotonic(), duty))
        return super().step(duty)


@pytest.mark.parametrize("monitor", [True, False])
def test_watchdog_fires_on_a_stalled_controller(monitor):
    rig = TimedRig(11310.0, 0.13, 6.8, seed=0)
    sup = SafetySupervisor.from_limits(rig, SafetyLimits(watchdog_s=0.15), monitor=monitor)
    ctrl = StallingPid(stall_at=6, stall_s=0.5)
    rec = run_closed_loop(sup, ctrl, np.full(100, 5000.0), preload_n=5000.0)
    assert rec.aborted == "watchdog"
    assert len(rec) < 10
    assert rec["duty"][-1] == 0.0 and rec["duty_unsat"][-1] == 0.0
    assert [e["kind"] for e in rec.events] == ["watchdog", "safe_stop"]
    t_zero, duty = rig.command_times[-1]
    assert duty == 0.0
    if monitor:  # the thread stopped the rig while the controller was still stalled
        assert t_zero < ctrl.returned_at[-1]
    else:  # detected when the late command arrived, which was not forwarded
        assert t_zero > ctrl.returned_at[-1]


def test_watchdog_thread_is_disarmed_after_a_run():
    rig = TimedRig(11310.0, 0.13, 6.8, seed=0)
    sup = SafetySupervisor.from_limits(rig, SafetyLimits(watchdog_s=0.02))
    rec = run_open_loop(sup, np.full(5, 0.45), preload_n=5000.0)
    assert rec.aborted is None
    time.sleep(0.2)  # no command for 10 watchdog periods: a disarmed watchdog stays quiet
    assert sup.tripped is None and len(rig.command_times) == 5


def test_force_limit_on_the_linear_rig_keeps_samples_until_the_breach():
    rig = LinearRig(11310.0, 0.13, 6.8, seed=0, noise_n=0.0, quantum_n=0.0)
    rec = run_open_loop(rig, np.full(500, 1.0), preload_n=5000.0, supervisor_limits={"force_max_n": 6000.0})
    assert rec.aborted == "force_limit"
    f = rec["force_n"]
    assert np.all(f[:-2] <= 6000.0) and f[-2] > 6000.0  # rows: ..., breach, safe stop
    assert rec["duty"][-1] == 0.0 and np.all(rec["duty"][1:-1] == 1.0)
    np.testing.assert_array_equal(rec["k"], np.arange(len(rec)))
    assert rec.events[0]["kind"] == "force_limit" and rec.events[0]["k"] == len(rec) - 2


def test_pressure_limit_on_the_simulated_rig():
    sim = pytest.importorskip("workbench.rig.sim", reason="workbench.rig.sim not available")
    rec = run_open_loop(sim.SimulatedRig(seed=0), np.full(300, 0.9), preload_n=5000.0,
                        supervisor_limits={"pressure_max_pa": 4.5e6})
    assert rec.aborted == "pressure_limit"
    assert rec["pressure_a_pa"][-2] > 4.5e6 and np.all(rec["pressure_a_pa"][:-2] <= 4.5e6)
    assert rec["duty"][-1] == 0.0


def test_limits_reject_unknown_keys_and_bad_ranges():
    with pytest.raises(RigParamError) as info:
        SafetyLimits.from_mapping({"force_max": 1.0})
    assert info.value.field == "force_max"
    with pytest.raises(RigParamError) as info:
        SafetyLimits(stroke_min_m=0.3, stroke_max_m=0.1)
    assert info.value.field == "stroke_min_m"
    with pytest.raises(RigParamError):
        SafetyLimits(watchdog_s=0.0)
    with pytest.raises(RigParamError):
        SafetyLimits(force_max_n=math.nan)


def test_safe_stop_failure_still_raises_the_abort():
    class DeadRig(ScriptedRig):
        def step(self, duty):
            if duty == 0.0:
                raise RigError("connection lost", reason="connection_lost")
            return super().step(duty)

    rig = DeadRig({1: {"force_n": 1e5}})
    sup = SafetySupervisor(rig, **LIMITS)
    sup.start(5000.0)
    with pytest.raises(SafetyAbort):
        sup.step(0.5)
    assert [e["kind"] for e in sup.events] == ["force_limit", "safe_stop_failed"]


@pytest.mark.parametrize(("reason", "override"), BREACHES)
def test_accept_checks_an_outside_sample_like_step(reason, override):
    """``accept`` (used by the compiled loop) trips on the same samples, with the same stop."""
    rig, sup = _supervised({})
    sup.start(5000.0)
    sup.accept(Sample(k=1, **dict(NOMINAL, t_s=TS)))  # within limits: accepted, nothing commanded
    assert rig.commands == [] and sup.events == [] and sup.tripped is None
    bad = Sample(k=2, **dict(NOMINAL, t_s=2 * TS, **override))
    with pytest.raises(SafetyAbort) as exc:
        sup.accept(bad)
    assert exc.value.reason == reason and exc.value.k == 2
    assert rig.commands == [0.0] and sup.breach_sample is bad and sup.stop_sample is not None
    assert [e["kind"] for e in sup.events] == [reason, "safe_stop"]
    with pytest.raises(SafetyAbort):
        sup.accept(Sample(k=3, **dict(NOMINAL, t_s=3 * TS)))  # latched


def test_capabilities_pass_through_the_supervisor():
    rig = LinearRig(11310.0, 0.13, 6.8, ts_s=TS)
    sup = SafetySupervisor.from_limits(rig, {})
    with pytest.raises(AttributeError):
        _ = sup.equilibrium_duty  # LinearRig knows it only after start
    sup.start(5000.0)
    assert sup.equilibrium_duty == rig.equilibrium_duty
    assert (sup.n_late, sup.n_missing, sup.paced) == (0, 0, False)
    scripted = SafetySupervisor.from_limits(ScriptedRig(), {})
    with pytest.raises(AttributeError, match="no equilibrium_duty"):
        _ = scripted.equilibrium_duty
