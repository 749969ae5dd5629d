"""Cramér–Rao bound, PRBS preview, nonparametric FRF and the consistency check."""

from __future__ import annotations

import numpy as np
import pytest

from workbench.ident import (
    ModelStructure,
    check_consistency,
    crb_p2,
    discretise_zoh,
    fit_p2,
    frf_prbs,
    preview_prbs,
)
from workbench.ident.structures import denominator, numerator

TS = 0.01


def test_crb_matches_linear_monte_carlo(prbs, ref_sim):
    """The bound equals the covariance of the linearised LS estimate, computed here by brute force:
    finite-difference sensitivities of an independent simulator and the exact LS projection."""
    u = prbs(6, 10, 2)
    k, t1, t2, noise = 2.0, 0.1, 0.8, 0.01
    crb = crb_p2(u, TS, k, t1, t2, noise, initial="zero")

    def sens():
        cols = []
        base = ref_sim(k, t1, t2, u, TS)
        for dk, d1, d2 in ((1e-6, 0, 0), (0, 1e-7, 0), (0, 0, 1e-6)):
            cols.append((ref_sim(k + dk, t1 + d1, t2 + d2, u, TS) - base) / (dk + d1 + d2))
        cols.append(np.ones(u.size))
        return np.column_stack(cols)

    S = sens()
    cov = noise**2 * np.linalg.inv(S.T @ S)[:3, :3]
    np.testing.assert_allclose(np.sqrt(np.diag(cov)), [crb.std["k"], crb.std["t1_s"], crb.std["t2_s"]], rtol=2e-3)


def test_crb_scales_with_noise(prbs):
    u = prbs(6, 10, 2)
    a = crb_p2(u, TS, 2.0, 0.1, 0.8, 0.01)
    b = crb_p2(u, TS, 2.0, 0.1, 0.8, 0.03)
    for n in ("k", "t1_s", "t2_s"):
        assert b.std[n] == pytest.approx(3 * a.std[n], rel=1e-9)


def test_preview_warns_when_slow_pole_below_lowest_line(prbs):
    u8 = prbs(8, 30, 3)
    ok = preview_prbs((1.1e4, 0.12, 5.0, 2.0), u8, TS, bit_period_s=0.3, period_bits=255)
    assert not any(w.startswith("slow_pole_below_lowest_line") for w in ok.warnings)
    low = preview_prbs((1.1e4, 0.12, 20.0, 2.0), u8, TS, bit_period_s=0.3, period_bits=255)
    assert any(w.startswith("slow_pole_below_lowest_line") for w in low.warnings)
    assert low.lowest_line_rad_s == pytest.approx(2 * np.pi / (255 * 0.3))
    # a slower pole is relatively harder to determine with the same test
    assert low.relative_std["t2_s"] > ok.relative_std["t2_s"]
    # a longer sequence helps the slow pole
    longer = preview_prbs((1.1e4, 0.12, 20.0, 2.0), prbs(9, 30, 3), TS, bit_period_s=0.3, period_bits=511)
    assert longer.relative_std["t2_s"] < low.relative_std["t2_s"]
    assert not any(w.startswith("slow_pole_below_lowest_line") for w in longer.warnings)


def test_preview_starts_at_rest_at_the_offset_and_checks_the_description(prbs, steady_x0):
    """The record starts at rest at the PRBS offset (the middle of its two levels): the same bound as
    crb_p2 with that steady state; a signal that is not whole periods of the description is refused."""
    from workbench.ident import IdentDataError

    u = prbs(6, 10, 2)
    p = preview_prbs((2.0, 0.05, 0.5, 0.01), u, TS, bit_period_s=0.1, period_bits=63, u_rest=0.45)
    ref = crb_p2(u, TS, 2.0, 0.05, 0.5, 0.01, x0=steady_x0(2.0, 0.05, 0.5, 0.45))
    assert p.std == ref.std
    # the default rest input is the middle of the two levels (0.45 up to the rounding of 0.45 -/+ 0.5)
    mid = preview_prbs((2.0, 0.05, 0.5, 0.01), u, TS, bit_period_s=0.1, period_bits=63)
    for n in ("k", "t1_s", "t2_s"):
        assert mid.std[n] == pytest.approx(ref.std[n], rel=1e-9)
    assert p.n_samples == u.size and p.duration_s == pytest.approx(u.size * TS)
    assert any(w.startswith("few_periods: 2 periods") for w in p.warnings)
    assert p.lowest_line_rad_s == pytest.approx(2 * np.pi / (63 * 0.1))
    other = preview_prbs((2.0, 0.05, 0.5, 0.01), u, TS, bit_period_s=0.1, period_bits=63, u_rest=0.0)
    assert other.std != p.std
    with pytest.raises(IdentDataError, match="whole number of sequence periods"):
        preview_prbs((2.0, 0.05, 0.5, 0.01), u[:-1], TS, bit_period_s=0.1, period_bits=63)
    with pytest.raises(IdentDataError, match="multiple of"):
        preview_prbs((2.0, 0.05, 0.5, 0.01), u, TS, bit_period_s=0.105, period_bits=63)


def test_frf_noise_free_equals_discrete_model(ref_sim, prbs):
    u = prbs(6, 10, 4)
    P = 63 * 10
    y = ref_sim(3.0, 0.05, 0.4, u, TS, offset=1.0)
    f = frf_prbs(u, y, TS, P)
    assert f.n_periods_used == 3
    den = denominator(ModelStructure.parse("P2"), {"t1_s": 0.05, "t2_s": 0.4})
    g = discretise_zoh(numerator(3.0), den, TS).frequency_response(f.omega_rad_s)
    # what is left of the start-up transient after one discarded period: exp(-6.3 / 0.4) ~ 1.5e-7
    assert np.max(np.abs(g - f.g)) < 1e-6 * np.max(np.abs(g))
    # the bit-hold nulls (multiples of 63 lines) are dropped
    lines = np.round(f.omega_rad_s * P * TS / (2 * np.pi)).astype(int)
    assert not np.any(lines % 63 == 0)
    assert np.all(f.coherence > 0.999)


def test_consistency_verdicts(ref_sim, prbs):
    u = prbs(7, 10, 5)
    P = 127 * 10
    rng = np.random.default_rng(11)
    y = ref_sim(3.0, 0.05, 0.6, u, TS) + 0.01 * rng.standard_normal(u.size)
    f = frf_prbs(u, y, TS, P)
    good = fit_p2(u, y, TS)
    c = check_consistency(good, f)
    assert c.verdict == "consistent" and c.variance_source == "frf"
    bad = fit_p2(u, y, TS, structure="P1")
    cb = check_consistency(bad, f)
    assert cb.verdict == "inconsistent" and cb.n_exceed > 10 * cb.expected_exceed


def test_frf_errors(prbs):
    from workbench.ident import IdentDataError

    u = prbs(5, 5, 2)
    with pytest.raises(IdentDataError, match="none is left"):
        frf_prbs(u, u, TS, u.size, discard_periods=1)
    u4 = prbs(5, 5, 4)
    with pytest.raises(IdentDataError, match="not periodic"):
        frf_prbs(u4, u4, TS, 31 * 5 - 1)
