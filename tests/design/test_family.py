"""Plant families: responses, sampling, bad plants, measured-response families."""

import control
import numpy as np
import pytest

from workbench.design import (
    DesignError,
    FrfFamily,
    ParametricFamily,
    integrator_lag_family,
    p2_family,
    second_order_zero_family,
)
from workbench.design.paper import paper_family, plant_gain_paper_to_si


def test_p2_response_matches_control():
    fam = p2_family((9000, 12000), (0.1, 0.3), (3.5, 17))
    pts = fam.samples(n_edge=5, n_interior=3)
    w = np.geomspace(0.01, 100, 7)
    resp = fam.response(w, pts)
    for j in range(len(pts["k"])):
        sample = {k: v[j] for k, v in pts.items()}
        ref = control.frequency_response(fam.tf(sample), w)
        assert np.allclose(resp[:, j], ref.complex.ravel(), rtol=1e-12)
        expected = sample["k"] / ((1 + 1j * w * sample["t1"]) * (1 + 1j * w * sample["t2"]))
        assert np.allclose(resp[:, j], expected, rtol=1e-12)


def test_samples_cover_the_box():
    fam = p2_family((1, 2), (0.1, 0.3), (3.5, 17))
    pts = fam.samples(n_edge=10, n_interior=20, rng=np.random.default_rng(5))
    arr = np.stack([pts[k] for k in fam.param_names], axis=1)
    # 8 corners once each, 12 edges x 8 interior points, 20 interior points
    assert len(arr) == 8 + 12 * 8 + 20
    for k, (lo, hi) in fam.param_ranges.items():
        assert pts[k].min() == lo and pts[k].max() == hi
    assert np.array_equal(arr, np.stack([fam.samples(10, 20, np.random.default_rng(5))[k] for k in fam.param_names], 1))


def test_other_families_analytic():
    w = np.array([0.3, 3.0, 30.0])
    fam = integrator_lag_family((1.0, 2.0), (5.0, 10.0))
    p = {"k": np.array([1.5]), "a": np.array([7.0])}
    s = 1j * w
    assert np.allclose(fam.response(w, p)[:, 0], 1.5 * 7 / (s * (s + 7)))
    fam2 = second_order_zero_family((1, 2), (3, 4), (0.2, 0.5), (1, 2))
    p2 = {"k": np.array([2.0]), "wn": np.array([3.0]), "zeta": np.array([0.3]), "a": np.array([1.5])}
    assert np.allclose(fam2.response(w, p2)[:, 0], 2 * 9 * (s + 1.5) / (s**2 + 2 * 0.3 * 3 * s + 9))


def test_paper_family_is_si():
    fam = paper_family()
    assert fam.param_ranges["k"] == (float(plant_gain_paper_to_si(900.0)), float(plant_gain_paper_to_si(1200.0)))


def test_unstable_family_is_rejected():
    def build(p):
        a = p["a"]
        return np.ones((len(a), 1)), np.stack([np.ones_like(a), -a], axis=1)  # 1/(s - a)
    with pytest.raises(DesignError) as exc:
        ParametricFamily("unstable", {"a": (0.5, 1.0)}, build=build)
    assert exc.value.reason == "unstable_plant"
    ParametricFamily("unstable", {"a": (0.5, 1.0)}, build=build, allow_unstable=True)


def test_improper_family_is_rejected():
    def build(p):
        a = p["a"]
        return np.stack([np.ones_like(a), a, a], axis=1), np.stack([np.ones_like(a), a], axis=1)
    with pytest.raises(DesignError, match="improper") as exc:
        ParametricFamily("improper", {"a": (0.5, 1.0)}, build=build)
    assert exc.value.reason == "improper_plant"


def test_frf_family_interpolates():
    grid = np.geomspace(0.01, 100, 400)
    tfs = [control.tf([k], [t, 1]) for k, t in ((1.0, 1.0), (2.0, 0.5))]
    resp = np.array([control.frequency_response(g, grid).complex.ravel() for g in tfs])
    fam = FrfFamily("measured", grid, resp, nominal_index=1)
    assert np.allclose(fam.response(grid[[3, 100]], fam.samples())[:, 0], resp[0, [3, 100]])
    w = np.array([0.123, 4.56])
    ref = np.array([control.frequency_response(g, w).complex.ravel() for g in tfs]).T
    got = fam.response(w, fam.samples())
    assert np.allclose(np.abs(got), np.abs(ref), rtol=1e-3)
    assert np.allclose(np.angle(got), np.angle(ref), atol=1e-3)
    assert np.allclose(fam.nominal_response(w), ref[:, 1], rtol=1e-3)
    with pytest.raises(DesignError):
        fam.response(np.array([1000.0]), fam.samples())


def test_both_kinds_follow_the_plant_family_protocol():
    from workbench.design import is_frf, is_parametric

    box = paper_family()
    grid = np.geomspace(0.01, 100, 50)
    frf = FrfFamily("measured", grid, np.array([1.0 / (1 + 1j * grid), 2.0 / (1 + 0.5j * grid)]))
    assert is_parametric(box) and not is_frf(box) and box.kind == "parametric"
    assert is_frf(frf) and not is_parametric(frf) and frf.kind == "frf"
    assert box.response_range_rad_s() == (0.0, np.inf)
    assert frf.response_range_rad_s() == (0.01, 100.0)
    pts = box.samples(n_edge=5, n_interior=7)
    mask = box.corner_mask(pts)
    assert mask.sum() == 8 and not mask[-7:].any()   # the 2^3 corners, no interior point
    corners = box.corners()
    assert len(corners["k"]) == 8 and box.corner_mask(corners).all()
    assert not frf.corner_mask(frf.samples()).any()
    with pytest.raises(DesignError):
        frf.nominal_tf()


def test_the_batched_stability_test_is_np_roots_row_by_row():
    """``roots_max_real`` (companion matrices in one eigenvalue call) decides stability as
    ``np.roots`` does plant by plant: random stable and unstable polynomials of degrees 0-5 with
    leading and trailing zeros, a zero row, roots near the imaginary axis."""
    from workbench.design.family import _trimmed_lengths, roots_max_real

    rng = np.random.default_rng(11)
    rows = []
    for _ in range(3000):
        deg = int(rng.integers(0, 6))
        roots = -rng.uniform(0.01, 50, deg) * rng.choice([1.0, 1.0, 1.0, -1.0], deg)
        roots[rng.random(deg) < 0.1] = rng.choice([-1e-10, 1e-10, 2e-9, -2e-9])
        p = np.poly(roots) * rng.uniform(0.1, 10) if deg else np.array([rng.uniform(0.1, 10)])
        lead, trail = int(rng.integers(0, 2)), int(rng.integers(0, 2))
        p = np.r_[np.zeros(lead), p, np.zeros(trail)]
        rows.append(np.r_[np.zeros(8 - len(p)), p])
    rows.append(np.zeros(8))
    den = np.array(rows)
    want = np.array([len(np.trim_zeros(d, "f")) > 0 and bool(np.any(np.real(np.roots(d)) > 1e-9)) for d in den])
    got = roots_max_real(den) > 1e-9
    assert np.array_equal(got, want) and 0 < want.sum() < len(want)
    assert np.array_equal(_trimmed_lengths(den), [len(np.trim_zeros(d, "f")) for d in den])
