"""Bounds: closed forms for single-point templates, brute force for the paper's problem, bad input."""

import functools
import math

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from workbench.design import (
    DesignInfeasibleError,
    FrfFamily,
    ParametricFamily,
    Spec,
    bounds,
    p2_family,
    templates,
)
from workbench.design.paper import paper_family, paper_spec


def point_family(k=2.0, t=1.0):
    """A family with one plant k/(t s + 1) (degenerate box): its template is a single point."""
    def build(p):
        return p["k"][:, None], np.stack([p["t"], np.ones_like(p["t"])], axis=1)
    return ParametricFamily("point", {"k": (k, k), "t": (t, t)}, build=build)


def single_point_bounds(spec):
    fam = point_family()
    tpl = templates(fam, spec.omegas_rad_s, n_edge=2, n_interior=0, max_refine=0)
    return bounds(tpl, spec)


def test_robust_stability_closed_form_at_minus_180():
    # L = -g: |L/(1+L)| = g/|1-g| <= M  <=>  g outside (M/(M+1), M/(M-1))
    m = 1.4
    b = single_point_bounds(Spec(omegas_rad_s=(1.0,), robust_stability_m=m))
    i = int(np.argmin(np.abs(b.phases_deg + 180)))
    (lo, hi), = b.at("robust_stability", 0, i)
    assert hi == pytest.approx(20 * math.log10(m / (m - 1)), abs=1e-9)
    assert lo == pytest.approx(20 * math.log10(m / (m + 1)), abs=1e-9)


def test_sensitivity_closed_form_at_minus_180():
    # |1/(1-g)| <= W  <=>  |1-g| >= 1/W  <=>  g outside (1 - 1/W, 1 + 1/W)
    w = 1.2
    b = single_point_bounds(Spec(omegas_rad_s=(1.0,), sensitivity=w))
    i = int(np.argmin(np.abs(b.phases_deg + 180)))
    (lo, hi), = b.at("sensitivity", 0, i)
    assert hi == pytest.approx(20 * math.log10(1 + 1 / w), abs=1e-9)
    assert lo == pytest.approx(20 * math.log10(1 - 1 / w), abs=1e-9)


def test_input_disturbance_and_effort_closed_forms():
    # single plant P, L = g e^{j phi}: |P/(1+L)| <= W at phi = -180 <=> |1-g| >= |P|/W
    w_id = 3.0
    spec = Spec(omegas_rad_s=(1.0,), input_disturbance=w_id)
    fam = point_family()
    tpl = templates(fam, spec.omegas_rad_s, n_edge=2, n_interior=0, max_refine=0)
    b = bounds(tpl, spec)
    p_abs = abs(tpl.nominal_response[0])
    i = int(np.argmin(np.abs(b.phases_deg + 180)))
    (lo, hi), = b.at("input_disturbance", 0, i)
    assert hi == pytest.approx(20 * math.log10(1 + p_abs / w_id), abs=1e-9)
    # |G/(1+L)| = (g/|P|)/|1-g| <= W  <=>  g <= c |1-g| with c = W |P|: forbidden g > c/(1+c) below 1,
    # and above 1 every g when c <= 1, else g < c/(c-1)
    for w_ce in (0.001, 0.2):   # c = 0.5 and c = 100 for |P| = 506 N/duty
        spec = Spec(omegas_rad_s=(1.0,), control_effort=w_ce)
        ivs = bounds(tpl, spec).at("control_effort", 0, i)
        c = w_ce * p_abs
        assert len(ivs) == 1
        assert ivs[0][0] == pytest.approx(20 * math.log10(c / (1 + c)), abs=1e-9)
        if c <= 1:
            assert ivs[0][1] == math.inf
        else:
            assert ivs[0][1] == pytest.approx(20 * math.log10(c / (c - 1)), abs=1e-9)


@functools.lru_cache(maxsize=1)
def paper_bounds():
    fam, spec = paper_family(), paper_spec()
    tpl = templates(fam, spec.omegas_rad_s, max_refine=0)   # >= 5000 points per frequency
    return tpl, bounds(tpl, spec)


def _brute_edges(q, phase_deg, violates, g_lo=-120.0, g_hi=140.0, step=0.25):
    """Transitions of the predicate along the magnitude axis: dense grid + bisection."""
    grid = np.arange(g_lo, g_hi, step)
    v = np.array([violates(q, phase_deg, g) for g in grid])
    edges = []
    for j in np.nonzero(v[1:] != v[:-1])[0]:
        a, b = grid[j], grid[j + 1]
        va = v[j]
        for _ in range(40):
            mid = 0.5 * (a + b)
            if violates(q, phase_deg, mid) == va:
                a = mid
            else:
                b = mid
        edges.append(0.5 * (a + b))
    return edges, bool(v[0]), bool(v[-1])


def _closed(q, phase_deg, g):
    return q * 10 ** (g / 20) * np.exp(1j * math.radians(phase_deg))


@pytest.mark.parametrize("spec_name", ["robust_stability", "sensitivity", "tracking"])
def test_paper_bounds_match_brute_force(spec_name):
    spec = paper_spec()
    fam = paper_family()
    tpl, b = paper_bounds()
    assert tpl.n_points >= 5000
    dense = templates(fam, spec.omegas_rad_s, n_edge=1500, n_interior=300, max_refine=0,
                      rng=np.random.default_rng(11))
    q_all = dense.ratio()
    m = spec.robust_stability_m
    w_s = spec.sensitivity.value

    for i, om in enumerate(spec.omegas_rad_s):
        q = q_all[i]
        delta = float(spec.tracking.delta_db(np.array([om]))[0])

        def violates(q, ph, g, delta=delta):
            L = _closed(q, ph, g)
            if spec_name == "robust_stability":
                return bool(np.max(np.abs(L / (1 + L))) > m)
            if spec_name == "sensitivity":
                return bool(np.max(np.abs(1 / (1 + L))) > w_s)
            t_db = 20 * np.log10(np.abs(L / (1 + L)))
            return bool(t_db.max() - t_db.min() > delta)

        for ph in (-270.0, -200.0, -180.0, -150.0, -90.0):
            edges, first, last = _brute_edges(q, ph, violates)
            j = int(np.argmin(np.abs(b.phases_deg - ph)))
            ivs = b.at(spec_name, i, j)
            engine = sorted(e for iv in ivs for e in iv if np.isfinite(e))
            assert len(engine) == len(edges), (om, ph, ivs, edges)
            assert np.max(np.abs(np.array(engine) - np.array(edges)), initial=0.0) < 0.05, (om, ph, ivs, edges)
            assert (len(ivs) > 0 and ivs[0][0] == -math.inf) == first
            assert (len(ivs) > 0 and ivs[-1][1] == math.inf) == last


def test_bounds_table_and_nominal():
    tpl, b = paper_bounds()
    df = b.to_frame()
    assert list(df.columns) == ["omega_rad_s", "phase_deg", "spec", "lo_db", "hi_db"]
    assert set(df.spec) == {"robust_stability", "sensitivity", "tracking", "combined"}
    assert np.all(df.lo_db < df.hi_db)
    assert np.isneginf(df.lo_db).any()   # open intervals are kept as -inf
    # at 0.01 rad/s the tracking bound reaches more than 80 dB
    top = df[(df.spec == "tracking") & (df.omega_rad_s == 0.01)].hi_db.max()
    assert top > 80
    nom = b.nominal_frame()
    assert np.allclose(nom.k, tpl.nominal_params["k"])
    assert np.allclose(10 ** (nom.p0_mag_db / 20), np.abs(tpl.nominal_response))
    # combined is the union: every spec's interval lies inside some combined interval
    for spec in ("robust_stability", "sensitivity", "tracking"):
        for i in range(len(b.omegas_rad_s)):
            for j in range(0, len(b.phases_deg), 37):
                comb = b.at("combined", i, j)
                for lo, hi in b.at(spec, i, j):
                    assert any(c0 <= lo and hi <= c1 for c0, c1 in comb)


def test_templates_convergence_is_reported():
    tpl = templates(paper_family(), [0.5, 5.0], n_edge=20, n_interior=10, tol_db=0.05, max_refine=4)
    assert tpl.hull_change_db.shape == (2,)
    assert tpl.converged == bool(tpl.hull_change_db.max() < 0.05)
    frame = tpl.to_frame()
    assert {"omega_rad_s", "phase_deg", "mag_db", "k", "t1", "t2"} <= set(frame.columns)
    assert len(frame) == 2 * tpl.n_points


def test_tracking_with_tl_above_tu_is_infeasible():
    spec = Spec(omegas_rad_s=(0.1, 2.0), tracking={"tu_num": [1.0], "tu_den": [1.0, 1.0],
                                                   "tl_num": [10.0], "tl_den": [1.0, 10.0]})
    tpl = templates(p2_family((1, 2), (0.1, 0.2), (1, 2)), spec.omegas_rad_s, n_edge=10, n_interior=0, max_refine=0)
    with pytest.raises(DesignInfeasibleError) as exc:
        bounds(tpl, spec)
    assert exc.value.spec == "tracking"
    assert exc.value.omega_rad_s == 0.1
    assert "0.1 rad/s" in str(exc.value)
    assert isinstance(exc.value, ValueError)


def test_frf_family_gives_the_bounds_of_its_plants():
    # 8 "experiments" = the corners of the paper's box, measured on a dense grid
    fam = paper_family()
    corners = fam.samples(n_edge=2, n_interior=0)
    grid = np.geomspace(1e-3, 1e3, 3000)
    resp = fam.response(grid, corners).T
    nominal = int(np.nonzero((corners["k"] == fam.nominal["k"]) & (corners["t1"] == fam.nominal["t1"])
                             & (corners["t2"] == fam.nominal["t2"]))[0][0])
    frf = FrfFamily("corners", grid, resp, nominal_index=nominal)
    spec = paper_spec()
    b_frf = bounds(templates(frf, spec.omegas_rad_s, max_refine=0), spec)
    b_par = bounds(templates(fam, spec.omegas_rad_s, n_edge=2, n_interior=0, max_refine=0), spec)
    for name in ("robust_stability", "sensitivity", "tracking"):
        a, b = b_frf.intervals[name], b_par.intervals[name]
        assert np.array_equal(np.isnan(a), np.isnan(b))
        fin = np.isfinite(a)
        assert np.array_equal(fin, np.isfinite(b))
        assert np.max(np.abs(a[fin] - b[fin])) < 0.02


@functools.lru_cache(maxsize=1)
def small_problem():
    fam = p2_family((1.0, 3.0), (0.05, 0.2), (1.0, 5.0))
    spec = Spec(omegas_rad_s=(0.3, 3.0, 30.0), robust_stability_m=1.3, sensitivity=1.5, input_disturbance=0.8,
                tracking={"settling_time_s": 2.0, "overshoot_max": 0.1})
    tpl = templates(fam, spec.omegas_rad_s, n_edge=60, n_interior=20, max_refine=0)
    return fam, spec, tpl, bounds(tpl, spec, merge_gap_db=0.0)


@settings(derandomize=True, deadline=None, max_examples=150)
@given(i_w=st.integers(0, 2), i_ph=st.integers(0, 720), g_db=st.floats(-40, 60),
       spec_name=st.sampled_from(["robust_stability", "sensitivity", "input_disturbance", "tracking"]))
def test_inside_a_forbidden_interval_iff_the_spec_is_violated(i_w, i_ph, g_db, spec_name):
    fam, spec, tpl, b = small_problem()
    ivs = b.at(spec_name, i_w, i_ph)
    assume(all(min(abs(g_db - lo), abs(g_db - hi)) > 1e-4 for lo, hi in ivs))
    forbidden = any(lo < g_db < hi for lo, hi in ivs)
    q = tpl.ratio()[i_w]
    L = q * 10 ** (g_db / 20) * np.exp(1j * np.radians(b.phases_deg[i_ph]))
    om = spec.omegas_rad_s[i_w]
    if spec_name == "robust_stability":
        violated = np.max(np.abs(L / (1 + L))) > spec.robust_stability_m
    elif spec_name == "sensitivity":
        violated = np.max(np.abs(1 / (1 + L))) > spec.sensitivity.value
    elif spec_name == "input_disturbance":
        violated = np.max(np.abs(tpl.response[i_w] / (1 + L))) > spec.input_disturbance.value
    else:
        t_db = 20 * np.log10(np.abs(L / (1 + L)))
        violated = t_db.max() - t_db.min() > spec.tracking.delta_db(np.array([om]))[0]
    assert forbidden == violated
