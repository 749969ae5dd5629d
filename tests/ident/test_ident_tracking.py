"""filterpy estimators: load-cell smoothing and drift tracking."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.linalg

from workbench.ident import smooth_force, track_plant

TS = 0.01
K, T1 = 1.1e4, 0.13


def _sim_switch(u, t2a, t2b, n_switch, seed, noise=2.0):
    """P2 whose slow time constant jumps at sample n_switch (state carried over)."""
    def disc(t2):
        A = np.array([[-1 / T1, 0.0], [1 / t2, -1 / t2]])   # x = [motor-like lag, force / K]
        b = np.array([1 / T1, 0.0])
        M = np.zeros((3, 3))
        M[:2, :2], M[:2, 2] = A * TS, b * TS
        E = scipy.linalg.expm(M)
        return E[:2, :2], E[:2, 2]
    pa, ga = disc(t2a)
    pb, gb = disc(t2b)
    x = np.array([0.45, 0.45])
    y = np.empty(u.size)
    for k in range(u.size):
        y[k] = K * x[1]
        phi, g = (pa, ga) if k < n_switch else (pb, gb)
        x = phi @ x + g * u[k]
    return y + noise * np.random.default_rng(seed).standard_normal(u.size)


@pytest.fixture(scope="module")
def u(prbs):
    return prbs(8, 30, 3)


def test_midrun_stiffness_change_is_flagged_near_the_change(u):
    n_sw = u.size // 2
    y = _sim_switch(u, 6.8, 4.5, n_sw, seed=1)
    tr = track_plant(u, y, TS)
    assert tr.drift_detected
    t_sw = n_sw * TS
    assert t_sw - 2.0 <= tr.drift_time_s <= t_sw + 20.0
    assert tr.t2_ref_s == pytest.approx(6.8, rel=0.1)
    assert np.nanmedian(tr.t2_s[-50:]) == pytest.approx(4.5, rel=0.1)


@pytest.mark.parametrize("t2", [4.5, 11.3])
def test_constant_plant_is_not_flagged(u, t2):
    y = _sim_switch(u, t2, t2, u.size, seed=2)
    tr = track_plant(u, y, TS)
    assert not tr.drift_detected
    assert not np.any(tr.flagged)


def test_smoother_reduces_load_cell_noise(u):
    clean = _sim_switch(u, 6.8, 6.8, u.size, seed=0, noise=0.0)[:4000]
    noise = 50.0
    y = clean + noise * np.random.default_rng(3).standard_normal(clean.size)
    sm = smooth_force(y, TS, meas_std=noise)
    rms_raw = np.sqrt(np.mean((y - clean) ** 2))
    rms_f = np.sqrt(np.mean((sm.filtered - clean)[100:] ** 2))
    rms_s = np.sqrt(np.mean((sm.smoothed - clean)[100:] ** 2))
    assert rms_s < rms_f < rms_raw
    assert rms_s < 0.5 * rms_raw
