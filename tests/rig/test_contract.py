"""The contract every rig implementation must pass, run UNCHANGED on every rig.

Rigs: in-process (LinearRig, SimulatedRig, ValveRig), over TCP (a ServerThread on 127.0.0.1, port 0,
serving each of them in lockstep), and replay (of a recording made from each with the contract's
duty sequence). A factory takes a seed and returns a fresh rig; rigs are closed by the fixture.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np
import pytest

from workbench.rig.base import Recording, Rig, RigError, Sample
from workbench.rig.linear import LinearRig
from workbench.rig.loop import run_open_loop
from workbench.rig.net import NetworkRig, ServerThread
from workbench.rig.params import RigParams
from workbench.rig.replay import ReplayRig
from workbench.rig.sim import SimulatedRig
from workbench.rig.valve import ValveRig

PRELOAD_N = 5000.0
#: The contract's duty sequence: a square wave about the equilibrium duty (~0.44 at 5 kN).
N_STEPS = 60
DUTY = 0.45 + 0.1 * np.where((np.arange(N_STEPS) // 20) % 2 == 0, 1.0, -1.0)
#: Load-cell noise is ~2 N rms plus a 0.5 N quantum: 25 N is > 10 sigma.
PRELOAD_TOL_N = 25.0


def _linear(seed: int) -> Rig:
    return LinearRig(11310.0, 0.13, 6.8, seed=seed, stiffness_n_per_m=50e3)


def _sim(seed: int) -> Rig:
    return SimulatedRig(RigParams(), seed=seed)


def _valve(seed: int) -> Rig:
    """The valve-controlled system on the hybrid's default cylinder and 50 kN/m spring (u0 = 0.006 at 5 kN)."""
    return ValveRig(RigParams(), seed=seed)


def _factory_from_setup(base: Callable[[int], Rig]) -> Callable[[dict], Rig]:
    def factory(setup: dict) -> Rig:
        unknown = set(setup) - {"seed"}
        if unknown:
            raise ValueError(f"unknown setup keys {sorted(unknown)}")
        return base(int(setup.get("seed", 0)))
    return factory


BASES: dict[str, Callable[[int], Rig]] = {"linear": _linear, "sim": _sim, "valve": _valve}
KINDS = [f"{transport}-{base}" for transport in ("inproc", "tcp", "replay") for base in BASES]


@pytest.fixture(scope="module")
def servers():
    started: dict[str, ServerThread] = {}
    yield started
    for srv in started.values():
        srv.stop()


_recordings: dict[tuple[str, int], Recording] = {}


def _recorded(base: str, seed: int) -> Recording:
    key = (base, seed)
    if key not in _recordings:
        rig = BASES[base](seed)
        samples = [rig.start(PRELOAD_N)] + [rig.step(float(u)) for u in DUTY]
        rig.close()
        _recordings[key] = Recording.from_samples(samples)
    return _recordings[key]


@pytest.fixture(params=KINDS)
def make_rig(request, servers):
    transport, base = request.param.split("-")
    opened: list[Rig] = []

    def make(seed: int = 1) -> Rig:
        if transport == "inproc":
            rig = BASES[base](seed)
        elif transport == "tcp":
            if base not in servers:
                servers[base] = ServerThread(_factory_from_setup(BASES[base])).start()
            rig = NetworkRig(servers[base].url, setup={"seed": seed}, timeout_s=20.0)
        else:
            rig = ReplayRig(_recorded(base, seed))
        opened.append(rig)
        return rig

    yield make
    for rig in opened:
        rig.close()


def _run(rig: Rig) -> list[Sample]:
    return [rig.start(PRELOAD_N)] + [rig.step(float(u)) for u in DUTY]


def test_is_a_rig_with_id_and_period(make_rig):
    rig = make_rig()
    assert isinstance(rig, Rig)
    assert isinstance(rig.rig_id, str) and rig.rig_id
    assert math.isfinite(rig.ts_s) and rig.ts_s > 0


def test_start_gives_sample_zero_at_the_preload(make_rig):
    s0 = make_rig().start(PRELOAD_N)
    assert isinstance(s0, Sample)
    assert s0.k == 0 and s0.t_s == 0.0
    assert abs(s0.force_n - PRELOAD_N) < PRELOAD_TOL_N


def test_sample_zero_carries_the_equilibrium_duty(make_rig):
    """base.Sample: for k = 0 the duty is the one holding the rig at rest (when the rig knows it)."""
    rig = make_rig()
    s0 = rig.start(PRELOAD_N)
    try:
        u0 = rig.equilibrium_duty
    except (AttributeError, RigError):
        pytest.skip(f"{type(rig).__name__} reports no equilibrium duty")
    assert s0.duty == pytest.approx(u0, abs=1e-12)
    assert 0.0 < u0 < 1.0


def test_step_increments_k_and_t_by_ts(make_rig):
    rig = make_rig()
    samples = _run(rig)
    ks = np.array([s.k for s in samples])
    ts = np.array([s.t_s for s in samples])
    np.testing.assert_array_equal(ks, np.arange(N_STEPS + 1))
    np.testing.assert_allclose(np.diff(ts), rig.ts_s, rtol=1e-9)


def test_duty_is_held_over_the_period(make_rig):
    samples = _run(make_rig())
    np.testing.assert_allclose([s.duty for s in samples[1:]], DUTY, rtol=0, atol=1e-12)


def test_samples_carry_every_channel_finite(make_rig):
    for s in _run(make_rig()):
        d = s.as_dict()
        assert tuple(d) == Sample.field_names()
        assert all(math.isfinite(v) for v in d.values()), d


def test_force_follows_the_duty(make_rig):
    """Above the equilibrium duty the force rises; once the duty drops below it, it rises less.

    (A P2 plant with Tp2 of seconds barely moves in 0.2 s: compare block means, 5-sample means
    against 2 N rms noise.)
    """
    f = np.array([s.force_n for s in _run(make_rig())])
    rise_up = f[16:21].mean() - f[0]
    rise_down = f[36:41].mean() - f[16:21].mean()
    assert rise_up > 6.0
    assert rise_down < rise_up - 5.0


def test_same_seed_same_samples(make_rig):
    first = _run_and_close(make_rig(seed=3))
    second = _run_and_close(make_rig(seed=3))
    assert first == second


def test_close_is_idempotent_and_final(make_rig):
    rig = make_rig()
    rig.start(PRELOAD_N)
    rig.step(float(DUTY[0]))
    rig.close()
    rig.close()
    with pytest.raises(RigError):
        rig.step(float(DUTY[1]))


def _run_and_close(rig: Rig) -> list[Sample]:
    """One client at a time on a TCP server: close before the next rig connects."""
    samples = _run(rig)
    rig.close()
    return samples


def test_run_open_loop_equals_stepping(make_rig):
    stepped = _run_and_close(make_rig(seed=5))
    rec = run_open_loop(make_rig(seed=5), DUTY, preload_n=PRELOAD_N)
    assert rec.aborted is None and len(rec) == N_STEPS + 1
    np.testing.assert_array_equal(rec["k"], [s.k for s in stepped])
    for name in Sample.field_names():
        np.testing.assert_array_equal(rec[name], [getattr(s, name) for s in stepped], err_msg=name)


def test_open_loop_behind_supervisor_equals_stepping(make_rig):
    stepped = _run_and_close(make_rig(seed=6))
    rec = run_open_loop(make_rig(seed=6), DUTY, preload_n=PRELOAD_N,
                        supervisor_limits={"force_max_n": 1e6})
    assert rec.aborted is None
    np.testing.assert_array_equal(rec["force_n"], [s.force_n for s in stepped])
