"""Exactness of the ZOH simulator against closed-form (analytic) responses."""

from __future__ import annotations

import math

import numpy as np
import pytest
import scipy.linalg
from hypothesis import given, settings
from hypothesis import strategies as st

from workbench.ident import IdentDataError, ModelStructure, discretise_zoh
from workbench.ident.structures import denominator, expm_small, numerator, observable_ss


def _step_p2(t, k, t1, t2, tz=0.0):
    t_raw = np.asarray(t, dtype=float)
    t = np.maximum(t_raw, 0.0)
    out = k * (1.0 - ((t1 - tz) * np.exp(-t / t1) - (t2 - tz) * np.exp(-t / t2)) / (t1 - t2))
    return np.where(t_raw >= 0, out, 0.0)


def _step_p1(t, k, t1):
    t = np.asarray(t, dtype=float)
    return np.where(t >= 0, k * (1.0 - np.exp(-np.maximum(t, 0.0) / t1)), 0.0)


def _step_p2u(t, k, wn, zeta):
    t_raw = np.asarray(t, dtype=float)
    t = np.maximum(t_raw, 0.0)
    wd = wn * math.sqrt(1 - zeta**2)
    out = k * (1 - np.exp(-zeta * wn * t) * (np.cos(wd * t) + zeta / math.sqrt(1 - zeta**2) * np.sin(wd * t)))
    return np.where(t_raw >= 0, out, 0.0)


def _superpose(step, u, ts, td):
    """y(k ts) for a held input delayed by td (prehistory u[0], plant at rest at t = 0)."""
    t = np.arange(u.size) * ts
    y = u[0] * step(t)
    du = np.diff(u)
    for j, d in enumerate(du, start=1):
        if d != 0.0:
            y = y + d * step(t - j * ts - td)
    return y


def _input(n=400, seed=0):
    rng = np.random.default_rng(seed)
    return np.repeat(rng.choice([-0.3, 0.2, 0.9], size=n // 8), 8)[:n]


@pytest.mark.parametrize("td", [0.0, 0.03, 0.0437, 0.1])
def test_p2_matches_analytic_step_superposition(td):
    k, t1, t2, ts = 1.1e4, 0.13, 6.8, 0.01
    u = _input()
    dm = discretise_zoh(numerator(k), denominator(ModelStructure.parse("P2"), {"t1_s": t1, "t2_s": t2}), ts, td)
    y = dm.forced(u)
    ref = _superpose(lambda t: _step_p2(t, k, t1, t2), u, ts, td)
    assert np.max(np.abs(y - ref)) <= 1e-12 * np.max(np.abs(ref))


def test_p2z_p1_p2u_match_analytic():
    ts = 0.02
    u = _input(500, 1)
    cases = [
        ("P2Z", numerator(3.0, 0.4, True), denominator(ModelStructure.parse("P2Z"), {"t1_s": 0.2, "t2_s": 1.5}),
         lambda t: _step_p2(t, 3.0, 0.2, 1.5, 0.4)),
        ("P1", numerator(2.0), denominator(ModelStructure.parse("P1"), {"t1_s": 0.7}), lambda t: _step_p1(t, 2.0, 0.7)),
        ("P2U", numerator(1.5), denominator(ModelStructure.parse("P2U"), {"wn_rad_s": 4.0, "zeta": 0.15}),
         lambda t: _step_p2u(t, 1.5, 4.0, 0.15)),
    ]
    for name, num, den, step in cases:
        for td in (0.0, 0.013):
            y = discretise_zoh(num, den, ts, td).forced(u)
            ref = _superpose(step, u, ts, td)
            assert np.max(np.abs(y - ref)) <= 1e-12 * np.max(np.abs(ref)), (name, td)


def test_long_record_with_slow_pole_stays_exact(prbs):
    """23 000 samples, pole at 0.99909: lfilter accumulation still within 1e-12 of the reference."""
    k, t1, t2, ts = 1.1e4, 0.12, 11.0, 0.01
    u = prbs(8, 30, 3)
    dm = discretise_zoh(numerator(k), denominator(ModelStructure.parse("P2"), {"t1_s": t1, "t2_s": t2}), ts)
    y = dm.forced(u)
    # closed form per interval: superposition of the analytic step at the switching instants
    ref = _superpose(lambda t: _step_p2(t, k, t1, t2), u, ts, 0.0)
    assert np.max(np.abs(y - ref)) <= 1e-12 * np.max(np.abs(ref))


def test_free_response_matches_expm():
    A, _ = observable_ss(numerator(5.0), denominator(ModelStructure.parse("P2"), {"t1_s": 0.3, "t2_s": 2.0}))
    x0 = np.array([1.5, -0.7])
    ts = 0.05
    dm = discretise_zoh(numerator(5.0), denominator(ModelStructure.parse("P2"), {"t1_s": 0.3, "t2_s": 2.0}), ts)
    y = dm.free(x0, 300)
    ref = np.array([(scipy.linalg.expm(A * i * ts) @ x0)[0] for i in range(300)])
    assert np.max(np.abs(y - ref)) <= 1e-12 * np.max(np.abs(ref))
    basis = dm.free_basis(300)
    assert np.allclose(basis @ x0, y, rtol=0, atol=1e-13)


@settings(derandomize=True, deadline=None, max_examples=40)
@given(st.floats(-2.5, 1.5), st.floats(-2.5, 1.5), st.floats(-3.0, -0.5), st.floats(-2, 4))
def test_expm_small_matches_scipy(log_t1, log_t2, log_ts, log_k):
    """The augmented matrix of a stable P2 at realistic sample periods."""
    A, b = observable_ss(numerator(10**log_k), denominator(ModelStructure.parse("P2"),
                                                            {"t1_s": 10**log_t1, "t2_s": 10**log_t2}))
    ts = 10**log_ts
    M = np.zeros((3, 3))
    M[:2, :2] = A * ts
    M[:2, 2] = b * ts
    ref = scipy.linalg.expm(M)
    assert np.max(np.abs(expm_small(M) - ref)) <= 1e-12 * np.max(np.abs(ref))


def test_discrete_frequency_response_matches_simulation():
    """A sinusoid at a DFT line: steady-state ratio equals H(e^{jwTs})."""
    ts, n = 0.01, 2000
    dm = discretise_zoh(numerator(2.0), denominator(ModelStructure.parse("P2"), {"t1_s": 0.1, "t2_s": 0.5}), ts, 0.025)
    w = 2 * np.pi * 10 / (n * ts)
    k = np.arange(3 * n)
    u = np.cos(w * k * ts)
    y = dm.forced(u)[-n:]
    Y = np.fft.rfft(y)[10]
    U = np.fft.rfft(u[-n:])[10]
    assert abs(Y / U - dm.frequency_response(np.array([w]))[0]) < 1e-6


def test_structure_parse():
    assert ModelStructure.parse("p2dz").name == "P2DZ"
    assert ModelStructure.parse("P2ZD").name == "P2DZ"
    s = ModelStructure.parse("P1D")
    assert (s.order, s.delay, s.zero) == (1, True, False)
    for bad in ("P3", "P1Z", "P2X", "Q2", "P2DD"):
        with pytest.raises(IdentDataError) as ei:
            ModelStructure.parse(bad)
        assert ei.value.field == "structure"


def test_negative_delay_rejected():
    with pytest.raises(IdentDataError):
        discretise_zoh(numerator(1.0), np.array([1.0, 1.0]), 0.1, -0.1)
