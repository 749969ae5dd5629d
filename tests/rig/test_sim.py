"""SimulatedRig: the Rig protocol, determinism, fast path == lockstep, batch, errors."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from workbench.rig import (
    CHANNEL_UNITS,
    Recording,
    Rig,
    RigError,
    RigParamError,
    RigParams,
    Sample,
    SimulatedRig,
    operating_point,
    prbs,
    simulate_batch,
)

P = RigParams()
U = prbs(n_bits=6, bit_period_s=0.05, n_periods=1, offset=0.45, amplitude=0.5)[:150]


def test_implements_the_rig_protocol_and_k0_sample() -> None:
    rig = SimulatedRig(P, seed=3)
    assert isinstance(rig, Rig)
    assert rig.ts_s == P.ts_s
    assert rig.rig_id == f"sim-{P.digest()[:12]}"
    s0 = rig.start(5000.0)
    assert isinstance(s0, Sample) and s0.k == 0 and s0.t_s == 0.0
    assert s0.duty == rig.equilibrium_duty == operating_point(P, 5000.0).duty
    assert abs(s0.force_n - 5000.0) < 6 * P.load_cell_noise_n + P.load_cell_quantum_n
    st = rig.state
    assert st.shape == (6,) and not st.flags.writeable and st[5] == 0.0
    s1 = rig.step(0.5)
    assert s1.k == 1 and s1.t_s == pytest.approx(P.ts_s) and s1.duty == 0.5
    assert rig.k == 1
    rig.close()
    with pytest.raises(RigError):
        rig.step(0.5)


def test_load_cell_is_quantised_and_noise_off_is_exact() -> None:
    rig = SimulatedRig(P, seed=0)
    rig.start(5000.0)
    rec = rig.run_open_loop(U)
    q = P.load_cell_quantum_n
    assert np.allclose(rec["force_n"] / q, np.round(rec["force_n"] / q), atol=1e-9)
    clean = SimulatedRig(P, noise=False)
    clean.start(5000.0)
    rc = clean.run_open_loop(U)
    resid = rec["force_n"] - rc["force_n"]
    # noise plus quantisation: rms ~ sqrt(sigma^2 + q^2/12)
    expect = np.sqrt(P.load_cell_noise_n**2 + q**2 / 12)
    assert 0.7 * expect < np.std(resid) < 1.3 * expect
    assert np.array_equal(rec["pressure_a_pa"], rc["pressure_a_pa"])  # noise only touches the reading


def test_same_seed_same_samples_different_seed_differs() -> None:
    def run(seed: int) -> np.ndarray:
        rig = SimulatedRig(P, seed=seed)
        rig.start(5000.0)
        return np.array(rig.run_open_loop(U)["force_n"])

    assert np.array_equal(run(7), run(7))
    assert not np.array_equal(run(7), run(8))
    gen = SimulatedRig(P, rng=np.random.default_rng(7))
    gen.start(5000.0)
    assert np.array_equal(gen.run_open_loop(U)["force_n"], run(7))


def test_open_loop_fast_path_equals_lockstep() -> None:
    fast = SimulatedRig(P, seed=11)
    slow = SimulatedRig(P, seed=11)
    s0 = fast.start(4000.0)
    assert slow.start(4000.0) == s0
    duty = np.concatenate([U, [1.5, -2.0]])  # includes values that get clipped
    rec = fast.run_open_loop(duty)
    steps = [s0] + [slow.step(float(u)) for u in duty]
    ref = Recording.from_samples(steps)
    assert set(rec.columns) == set(CHANNEL_UNITS) | {"k"}
    for name in rec.columns:
        assert np.array_equal(rec[name], ref[name]), name
    assert np.array_equal(fast.state, slow.state)
    assert rec["duty"][-2] == P.duty_max and rec["duty"][-1] == P.duty_min
    # and continuing after a fast chunk with steps stays identical
    assert fast.step(0.3) == slow.step(0.3)


def test_run_open_loop_without_current_sample() -> None:
    rig = SimulatedRig(P, noise=False)
    rig.start(5000.0)
    rec = rig.run_open_loop(U[:10], include_current=False)
    assert len(rec) == 10 and rec["k"][0] == 1 and rec["k"][-1] == 10


def test_duty_limits_from_params_are_applied() -> None:
    p = dataclasses.replace(P, duty_min=0.0, duty_max=0.6)
    rig = SimulatedRig(p, noise=False)
    rig.start(5000.0)
    assert rig.step(0.9).duty == 0.6
    assert rig.step(-0.9).duty == 0.0


def test_errors_before_start_and_bad_commands() -> None:
    rig = SimulatedRig(P)
    with pytest.raises(RigError) as info:
        rig.step(0.5)
    assert info.value.reason == "not_started"
    with pytest.raises(RigError):
        _ = rig.equilibrium_duty
    rig.start(5000.0)
    with pytest.raises(RigError) as info:
        rig.step(float("nan"))
    assert info.value.reason == "bad_command"
    with pytest.raises(RigParamError, match="relief"):
        rig.start(20e3)
    with pytest.raises(TypeError):
        SimulatedRig({"stiffness_n_per_m": 1.0})  # type: ignore[arg-type]


def test_start_again_resets_the_state() -> None:
    rig = SimulatedRig(P, noise=False)
    rig.start(5000.0)
    rig.run_open_loop(np.ones(50))
    s0 = rig.start(3000.0)
    assert s0.k == 0 and s0.force_n == pytest.approx(3000.0)
    assert rig.step(rig.equilibrium_duty).force_n == pytest.approx(3000.0, abs=1e-6)


def test_batch_equals_single_runs() -> None:
    ks = np.array([30e3, 50e3, 75e3])
    batch = simulate_batch({"stiffness_n_per_m": ks}, U, preload_n=5000.0)
    assert batch.shape == (3, len(U) + 1)
    for r, k in enumerate(ks):
        rig = SimulatedRig(dataclasses.replace(P, stiffness_n_per_m=float(k)), noise=False)
        rig.start(5000.0)
        assert np.array_equal(batch[r], rig.run_open_loop(U)["force_n"])
    same = simulate_batch([dataclasses.replace(P, stiffness_n_per_m=float(k)) for k in ks], U, preload_n=5000.0)
    assert np.array_equal(same, batch)


def test_batch_noise_is_seeded_and_limits_per_variant() -> None:
    v = {"internal_leakage_m3_per_s_pa": [3.0e-12, 3.4e-12]}
    a = simulate_batch(v, U[:20], noise=True, seed=1)
    b = simulate_batch(v, U[:20], noise=True, seed=1)
    c = simulate_batch(v, U[:20], noise=True, seed=2)
    assert np.array_equal(a, b) and not np.array_equal(a, c)
    lim = simulate_batch({"duty_max": [1.0, 0.5]}, np.full(20, 0.9))
    assert lim[1, -1] < lim[0, -1]


def test_batch_rejects_bad_variants() -> None:
    with pytest.raises(RigParamError, match="stifness"):
        simulate_batch({"stifness_n_per_m": [1e4]}, U[:5])
    with pytest.raises(RigParamError, match="stiffness_n_per_m"):
        simulate_batch({"stiffness_n_per_m": [-1.0]}, U[:5])
    with pytest.raises(RigParamError, match="dt_s"):
        simulate_batch([P, dataclasses.replace(P, dt_s=1e-4)], U[:5])
    with pytest.raises(ValueError, match="length"):
        simulate_batch({"stiffness_n_per_m": [3e4, 5e4], "moving_mass_kg": [10.0]}, U[:5])


def test_compiled_plant_snapshot_and_commit_are_stepping() -> None:
    """The snapshot pre-draws the generator's next normals without advancing it; committing n steps
    leaves the rig where n ``step`` calls would (state, k, last sample, generator)."""
    from workbench.rig import model
    from workbench.rig.base import SupportsCompiledLoop

    rig = SimulatedRig(P, seed=11)
    assert isinstance(rig, SupportsCompiledLoop)
    with pytest.raises(RigError):
        rig.compiled_plant(5)
    ref = SimulatedRig(P, seed=11)
    rig.start(5000.0)
    ref.start(5000.0)
    snap = rig.compiled_plant(8)
    assert snap.k == 0 and snap.noisy and snap.z.shape == (8,)
    np.testing.assert_array_equal(snap.x, np.r_[rig.state, 0.0])
    samples = [ref.step(0.5) for _ in range(3)]
    # the same kernel calls and noise as step() would make
    x = snap.x.copy()
    for j in range(3):
        model.integrate_period(x, 0.5, snap.params, snap.n_substeps, snap.dt_s)
        y = P.load_cell_quantum_n * np.round((model.env_force(x[4], x[5], snap.params)
                                             + P.load_cell_noise_n * snap.z[j]) / P.load_cell_quantum_n)
        assert y == samples[j].force_n
    rig.commit_compiled(snap, x, 3, samples[-1])
    assert rig.k == ref.k == 3
    np.testing.assert_array_equal(rig.state, ref.state)
    assert rig.step(0.4) == ref.step(0.4)  # same generator position
    with pytest.raises(RigError, match="snapshot"):
        rig.commit_compiled(snap, x, 1, samples[-1])  # stale: the rig moved on


def test_a_light_sticky_rig_gets_a_step_rk4_is_stable_with() -> None:
    """A sampled rig that is light and sticky (5 kg, 120 N breakaway) has a stiction mode faster
    than RK4 at Ts/50 can integrate: ``with_stable_step`` shortens only ``dt_s``, and the result
    then agrees with a much finer step, which the default step's does not."""
    sticky = dataclasses.replace(P, moving_mass_kg=5.0, seal_breakaway_n=120.0)
    assert not sticky.rk4_stable
    stable = sticky.with_stable_step()
    assert stable.rk4_stable and stable.dt_s < sticky.dt_s
    assert dataclasses.replace(stable, dt_s=sticky.dt_s) == sticky  # nothing else changed
    assert P.with_stable_step() is P  # a stable rig is left alone
    fine = dataclasses.replace(sticky, dt_s=P.dt_s / 16)
    duty = prbs(n_bits=6, bit_period_s=0.05, n_periods=2, offset=0.3, amplitude=0.4)

    def velocity(params: RigParams) -> np.ndarray:  # the piston's speed, from its position
        rig = SimulatedRig(params, noise=False)
        rig.start(2000.0)
        return np.diff(np.asarray(rig.run_open_loop(duty)["position_m"])) / params.ts_s

    ref = velocity(fine)
    scale = np.max(np.abs(ref))
    err_stable = np.max(np.abs(velocity(stable) - ref)) / scale
    err_default = np.max(np.abs(velocity(sticky) - ref)) / scale
    assert err_stable < 2e-3
    assert err_default > 20 * err_stable
