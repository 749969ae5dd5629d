"""fit_p2 / fit_joint: truth recovered, calibrated uncertainty, structures, model object."""

from __future__ import annotations

import json

import control
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from workbench.ident import crb_p2, fit_joint, fit_p2, select_structure
from workbench.ident.process import ProcessModel

TS = 0.01


@pytest.fixture(scope="module")
def short_prbs(prbs):
    return prbs(7, 30, 2)  # 7620 samples


def _noisy(ref_sim, u, k, t1, t2, x0, seed, noise=2.0, quant=0.5):
    y0 = ref_sim(k, t1, t2, u, TS, x0=x0)
    y = y0 + noise * np.random.default_rng(seed).standard_normal(u.size)
    return np.round(y / quant) * quant if quant else y


@settings(derandomize=True, deadline=None, max_examples=6)
@given(st.floats(5e3, 2e4), st.floats(0.06, 0.3), st.floats(2.0, 12.0), st.integers(0, 10_000))
def test_identify_simulate_recovers_truth(ref_sim, steady_x0, short_prbs, k, t1, t2, seed):
    u = short_prbs
    y = _noisy(ref_sim, u, k, t1, t2, steady_x0(k, t1, t2, 0.45), seed)
    m = fit_p2(u, y, TS)
    for name, true in (("k", k), ("t1_s", t1), ("t2_s", t2)):
        assert abs(m.params[name] - true) < 5.0 * m.std[name], (name, m.params[name], true, m.std[name])
    assert m.t1_s <= m.t2_s
    assert m.fit_percent > 99.0
    assert m.initial == "estimate"


def test_small_monte_carlo_calibration(ref_sim, steady_x0, short_prbs):
    """20 seeds: z = (estimate - truth) / reported sd must look N(0, 1) (99.9 % bands for 20
    samples) and the reported sd must match the Cramér–Rao bound computed independently of the fit."""
    k, t1, t2 = 1.1e4, 0.13, 6.8
    u = short_prbs
    x0 = steady_x0(k, t1, t2, 0.45)
    noise = float(np.sqrt(2.0**2 + 0.5**2 / 12))
    crb = crb_p2(u, TS, k, t1, t2, noise, x0=x0)
    z = {n: [] for n in ("k", "t1_s", "t2_s")}
    for seed in range(20):
        m = fit_p2(u, _noisy(ref_sim, u, k, t1, t2, x0, 500 + seed), TS)
        for n, true in (("k", k), ("t1_s", t1), ("t2_s", t2)):
            z[n].append((m.params[n] - true) / m.std[n])
            assert abs(m.std[n] / crb.std[n] - 1) < 0.1
    for n, zs in z.items():
        zs = np.array(zs)
        assert abs(zs.mean()) < 3.3 / np.sqrt(zs.size), n     # bias well inside 1 sd
        assert 0.52 < np.sqrt(np.mean(zs**2)) < 1.5, n         # chi2(20) 99.9 % band


def test_initial_zero_vs_estimate(ref_sim, short_prbs):
    k, t1, t2 = 2.0, 0.1, 1.0
    u = short_prbs - 0.45
    y = ref_sim(k, t1, t2, u, TS, x0=[0.7, 3.0]) + 0.001 * np.random.default_rng(1).standard_normal(u.size)
    m_est = fit_p2(u, y, TS, initial="estimate")
    m_zero = fit_p2(u, y, TS, initial="zero")
    assert m_est.initial == "estimate" and m_zero.initial == "zero"
    assert m_zero.x0 == () and len(m_est.x0) == 2
    assert abs(m_est.x0[0] - 0.7) < 1e-3
    assert m_est.fit_percent > m_zero.fit_percent


def test_delay_and_zero_structures(ref_sim, prbs):
    """P2D recovers a fractional delay; P2Z recovers a zero; AIC prefers the true structure."""
    from workbench.ident import ModelStructure, discretise_zoh
    from workbench.ident.structures import denominator, numerator

    u = prbs(6, 10, 3) - 0.45
    ts = 0.05
    rng = np.random.default_rng(3)
    den = denominator(ModelStructure.parse("P2"), {"t1_s": 0.2, "t2_s": 1.3})
    y = discretise_zoh(numerator(1.5), den, ts, 0.17).forced(u) + 0.002 * rng.standard_normal(u.size)
    md = fit_p2(u, y, ts, structure="P2D", max_delay_s=0.5)
    assert abs(md.td_s - 0.17) < 5 * md.std["td_s"] + 1e-4
    m2 = fit_p2(u, y, ts, structure="P2")
    assert select_structure([m2, md]) is md
    yz = discretise_zoh(numerator(1.5, 0.6, True), den, ts).forced(u) + 0.002 * rng.standard_normal(u.size)
    mz = fit_p2(u, yz, ts, structure="P2Z")
    assert abs(mz.tz_s - 0.6) < 5 * mz.std["tz_s"] + 1e-4
    assert mz.aic < fit_p2(u, yz, ts, structure="P2").aic


def test_p2u_agrees_with_p2_on_real_poles(ref_sim, short_prbs):
    u = short_prbs
    y = ref_sim(3.0, 0.2, 0.9, u, TS) + 0.001 * np.random.default_rng(2).standard_normal(u.size)
    mu = fit_p2(u, y, TS, structure="P2U")
    m = fit_p2(u, y, TS)
    assert mu.zeta == pytest.approx(m.zeta, rel=1e-3)
    assert mu.wn_rad_s == pytest.approx(m.wn_rad_s, rel=1e-3)
    assert mu.t1_s == pytest.approx(0.2, rel=1e-2) and mu.t2_s == pytest.approx(0.9, rel=1e-2)


def test_coincident_poles_warn_and_aggregate(ref_sim, short_prbs):
    u = short_prbs
    y = ref_sim(2.0, 0.5, 0.5, u, TS) + 0.01 * np.random.default_rng(4).standard_normal(u.size)
    m = fit_p2(u, y, TS)
    assert any(w.startswith("near_coincident_poles") for w in m.warnings)
    assert m.derived["t_sum_s"] == pytest.approx(1.0, rel=1e-3)
    assert m.derived["t_prod_s2"] == pytest.approx(0.25, rel=1e-3)
    assert m.derived["t_sum_s_std"] < m.std["t1_s"] + m.std["t2_s"]


def test_model_object(ref_sim, short_prbs):
    u = short_prbs
    y = ref_sim(4.0, 0.1, 2.0, u, TS, x0=[1.0, 0.0], offset=3.0) + 0.01 * np.random.default_rng(5).standard_normal(
        u.size)
    m = fit_p2(u, y, TS)
    tf = m.to_tf()
    assert isinstance(tf, control.TransferFunction)
    assert control.dcgain(tf) == pytest.approx(m.k)
    np.testing.assert_allclose(np.sort(tf.poles().real), np.sort([-1 / m.t1_s, -1 / m.t2_s]), rtol=1e-9)
    # simulate(x0='fit') reproduces the fit; compare() on the same data gives the same fit %
    y_hat = m.simulate(u, x0="fit")
    fit_same = 100 * (1 - np.linalg.norm(y - y_hat) / np.linalg.norm(y - y.mean()))
    assert fit_same == pytest.approx(m.fit_percent, abs=1e-9)
    assert m.compare(u, y)[0] == pytest.approx(m.fit_percent, abs=1e-6)
    # frequency response: continuous at low frequency equals K
    assert abs(m.frequency_response(np.array([1e-6]))[0] - m.k) < 1e-5 * m.k
    d = json.loads(json.dumps(m.to_dict()))
    m2 = ProcessModel.from_dict(d)
    assert m2.k == m.k and m2.std == m.std and m2.warnings == m.warnings
    np.testing.assert_array_equal(m2.covariance, m.covariance)
    assert m.covariance.flags.writeable is False
    assert set(("fpe", "aic", "aicc", "bic")) <= set(m.to_dict())
    assert m.aicc > m.aic


def test_delay_to_tf_pade(ref_sim, short_prbs):
    u = short_prbs
    from workbench.ident import ModelStructure, discretise_zoh
    from workbench.ident.structures import denominator, numerator

    y = discretise_zoh(numerator(2.0), denominator(ModelStructure.parse("P2"), {"t1_s": 0.1, "t2_s": 1.0}), TS,
                   0.05).forced(u) + 1e-3 * np.random.default_rng(0).standard_normal(u.size)
    m = fit_p2(u, y, TS, structure="P2D")
    tf3 = m.to_tf(pade_order=3)
    assert len(tf3.poles()) == 5
    assert len(m.to_tf(pade_order=0).poles()) == 2
    w = np.array([2.0])
    exact = m.frequency_response(w)[0]
    pade = complex(tf3(1j * w[0]))
    assert abs(exact - pade) < 1e-6 * abs(exact)


def test_joint_fit_shares_plant_per_record_states(ref_sim, short_prbs):
    k, t1, t2 = 1.1e4, 0.13, 6.8
    u = short_prbs
    rng = np.random.default_rng(9)
    recs = [(u, ref_sim(k, t1, t2, u, TS, x0=[100.0 * i, 0.0], offset=50.0 * i) + 2 * rng.standard_normal(u.size))
            for i in range(3)]
    mj = fit_joint(recs, TS)
    assert mj.n_records == 3 and len(mj.record_offsets) == 3 and len(mj.record_x0) == 3
    for name, true in (("k", k), ("t1_s", t1), ("t2_s", t2)):
        assert abs(mj.params[name] - true) < 5 * mj.std[name]
    singles = [fit_p2(uu, yy, TS) for uu, yy in recs]
    # joint uncertainty is smaller than any single record's
    assert mj.std["t2_s"] < min(s.std["t2_s"] for s in singles)
    np.testing.assert_allclose(mj.record_offsets[1] + mj.record_x0[1][0] - mj.record_offsets[0] - mj.record_x0[0][0],
                               150.0, atol=5.0)


@pytest.mark.parametrize("ar", [0.0, 0.5, 0.97])
def test_robust_covariance_equals_the_lag_sum(ar):
    """The Newey–West covariance (direct for a few lags, FFT for many) equals the Bartlett-weighted
    sum of lagged cross products written out."""
    from scipy.signal import lfilter

    from workbench.ident.process import _robust_covariance

    rng = np.random.default_rng(0)
    n, p = 5000, 5
    J = rng.standard_normal((n, p))
    norms = np.linalg.norm(J, axis=0)
    e = lfilter([1.0], [1.0, -ar], rng.standard_normal(n))
    cov_s = np.linalg.inv((J / norms).T @ (J / norms))
    cov, L = _robust_covariance(J, e, [n], cov_s, norms)
    assert (L <= 32) == (ar < 0.9)
    G = e[:, None] * (J / norms)
    S = G.T @ G
    for lag in range(1, L + 1):
        C = G[: n - lag].T @ G[lag:]
        S += (1 - lag / (L + 1)) * (C + C.T)
    ref = cov_s @ S @ cov_s / np.outer(norms, norms)
    np.testing.assert_allclose(cov, ref, rtol=0, atol=1e-12 * np.max(np.abs(ref)))


@pytest.mark.parametrize(("structure", "initial", "n_records"),
                         [("P2", "estimate", 1), ("P2Z", "estimate", 2), ("P1D", "zero", 1), ("P2D", "estimate", 2)])
def test_vectorised_grid_equals_point_by_point(ref_sim, prbs, structure, initial, n_records):
    """Every grid SSR of the batched real-pole search equals the one-simulation-per-point value."""
    from workbench.ident.process import _delay_grid, _Problem
    from workbench.ident.structures import ModelStructure

    u = prbs(6, 10, 3)
    rng = np.random.default_rng(7)
    recs = [(u, ref_sim(2.0, 0.05, 0.6, u, TS, x0=[0.3 * r, 0.0], offset=0.1 * r) + 0.01 * rng.standard_normal(u.size))
            for r in range(n_records)]
    s = ModelStructure.parse(structure)
    prob = _Problem(s, recs, TS, initial, 0.05 if s.delay else 0.0)
    delays = _delay_grid(5) if s.delay else [0]
    strides = [max(1, uu.size // 4000) for uu, _ in recs]
    rows = [np.arange(0, uu.size, st) for (uu, _), st in zip(recs, strides, strict=True)]
    y_sub = np.concatenate([yy[ix] for (_, yy), ix in zip(recs, rows, strict=True)])
    fast = prob._grid_ssr_real(8, delays, rows, y_sub)
    points = prob._pole_points(8)
    slow = np.array([[prob._grid_point(pp, d, rows, strides, y_sub)[0] for pp in points] for d in delays])
    np.testing.assert_allclose(fast, slow, rtol=1e-8)
    assert np.argmin(fast) == np.argmin(slow)
