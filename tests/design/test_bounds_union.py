"""Bounds on synthetic templates against the direct definition: a loop magnitude is inside a
forbidden interval iff some template point violates the spec there (every kind of per-point
quadratic, mixed kinds in one template, near-duplicate points; tracking spread)."""

import math

import numpy as np
import pytest

from workbench.design import Spec, bounds
from workbench.design._templates import Templates

P0 = 0.5 * np.exp(-0.7j)   # nominal response at the one design frequency


def cloud_template(seed, n_curve=400, n_cloud=200, log_span=0.6, phase_span=1.2):
    """Template points q = P/P0: a few smooth curves (like the images of box edges), a random
    interior cloud and some near-duplicates, as a Templates at omega = 1 rad/s."""
    rng = np.random.default_rng(seed)
    t = np.linspace(0, 1, n_curve // 4)
    curves = [np.exp(log_span * (t - 0.5) + 1j * phase_span * (0.5 - t) ** 2),
              np.exp(-0.5 * log_span + 1j * phase_span * (t - 0.5)),
              np.exp(0.5 * log_span * np.cos(3 * t) + 1j * phase_span * (t - 0.5) * 0.8),
              np.exp(log_span * (0.5 - t) - 0.25j * phase_span)]
    cloud = np.exp(rng.uniform(-0.5, 0.5, n_cloud) * log_span + 1j * rng.uniform(-0.5, 0.5, n_cloud) * phase_span)
    q = np.concatenate(curves + [cloud])
    q = np.concatenate([q, q[:20] * (1 + 1e-13)])   # near-duplicates
    resp = (q * P0)[None, :]
    return Templates(family_name="cloud", omegas_rad_s=np.array([1.0]), params={"i": np.arange(len(q), dtype=float)},
                     response=resp, nominal_params={"i": 0.0}, nominal_response=np.array([P0]),
                     nominal_phase_deg=np.array([math.degrees(np.angle(P0))]), n_edge=0, n_interior=n_cloud,
                     hull_change_db=np.zeros(1), tol_db=0.05, converged=True)


def violates(name, spec, tpl, phase_deg, g_db):
    """(n_g,) bool: some template point violates ``name`` at L0 = g e^{j phase}."""
    q = tpl.ratio()[0][:, None]
    l0 = 10 ** (g_db[None, :] / 20) * np.exp(1j * math.radians(phase_deg))
    L = q * l0
    if name == "robust_stability":
        v = np.abs(L / (1 + L)) > spec.robust_stability_m
    elif name == "sensitivity":
        v = np.abs(1 / (1 + L)) > spec.sensitivity.mag(np.array([1.0]))[0]
    elif name == "input_disturbance":
        v = np.abs(tpl.response[0][:, None] / (1 + L)) > spec.input_disturbance.mag(np.array([1.0]))[0]
    elif name == "control_effort":
        v = np.abs((l0 / P0) / (1 + L)) > spec.control_effort.mag(np.array([1.0]))[0]
    else:
        t_db = 20 * np.log10(np.abs(L / (1 + L)))
        return t_db.max(axis=0) - t_db.min(axis=0) > spec.tracking.delta_db(np.array([1.0]))[0]
    return v.any(axis=0)


def engine_forbidden(ivs, g_db):
    out = np.zeros(len(g_db), dtype=bool)
    for lo, hi in ivs:
        out |= (g_db > lo) & (g_db < hi)
    return out


CASES = {
    # per-point quadratic A g^2 + B g + C with A > 0, C > 0
    "robust_stability": {"robust_stability_m": 1.3},
    "sensitivity": {"sensitivity": 1.6},
    # C < 0 at every point: [0, root) forbidden (a weight below 1)
    "sensitivity_below_1": {"sensitivity": {"num": [0.7], "den": [1.0]}},
    # |P| straddles W: C > 0 and C < 0 points in one template
    "input_disturbance_mixed": {"input_disturbance": 0.5},
    # W |P| straddles 1: A > 0 and A < 0 points
    "control_effort_mixed": {"control_effort": 2.0},
    # A < 0 at every point: (root, inf) forbidden
    "control_effort_small": {"control_effort": 0.5},
}


@pytest.mark.parametrize("seed", [0, 1])
@pytest.mark.parametrize("case", sorted(CASES))
def test_quadratic_bound_is_the_union_over_the_points(case, seed):
    tpl = cloud_template(seed)
    spec = Spec(omegas_rad_s=(1.0,), **CASES[case])
    name = spec.spec_names[0]
    b = bounds(tpl, spec, merge_gap_db=0.0, check_feasible=False)
    p_abs = np.abs(tpl.response[0])
    if case == "input_disturbance_mixed":
        assert p_abs.min() < 0.5 < p_abs.max()
    if case == "control_effort_mixed":
        assert (2.0 * p_abs).min() < 1 < (2.0 * p_abs).max()
    g_db = np.arange(-60.0, 60.0, 0.173)
    n_checked = 0
    for j in range(0, len(b.phases_deg), 9):
        ivs = b.at(name, 0, j)
        edges = np.array([e for iv in ivs for e in iv if np.isfinite(e)])
        keep = np.ones(len(g_db), dtype=bool) if len(edges) == 0 else \
            np.min(np.abs(g_db[:, None] - edges[None, :]), axis=1) > 1e-6
        want = violates(name, spec, tpl, b.phases_deg[j], g_db[keep])
        got = engine_forbidden(ivs, g_db[keep])
        assert np.array_equal(got, want), (case, b.phases_deg[j], ivs)
        n_checked += int(want.any())
        # every edge is a change of the direct predicate
        for lo, hi in ivs:
            for e, inside in ((lo, 1), (hi, -1)):
                if np.isfinite(e) and e > -1e9:
                    pair = violates(name, spec, tpl, b.phases_deg[j], np.array([e - 1e-5 * inside, e + 1e-5 * inside]))
                    if hi - lo > 1e-3:
                        assert not pair[0] and pair[1], (case, b.phases_deg[j], e)
    assert n_checked > 5   # the bound is not empty


@pytest.mark.parametrize("seed,delta_db", [(0, 3.0), (1, 0.5), (2, 12.0)])
def test_tracking_bound_is_where_the_spread_exceeds_delta(seed, delta_db):
    tpl = cloud_template(seed, log_span=0.3, phase_span=0.6)
    # a first-order Tu/Tl pair with the wanted width at 1 rad/s: |Tu/Tl| = delta
    a = 10 ** (delta_db / 20)
    tl_pole = 1.0 / math.sqrt(2.0 * a * a - 1.0)   # |1/(j + 1)| / |p/(j + p)| = a with Tu = 1/(s + 1)
    spec = Spec(omegas_rad_s=(1.0,), tracking={"tu_num": [1.0], "tu_den": [1.0, 1.0],
                                                "tl_num": [tl_pole], "tl_den": [1.0, tl_pole]})
    assert spec.tracking.delta_db(np.array([1.0]))[0] == pytest.approx(delta_db, rel=1e-9)
    b = bounds(tpl, spec, check_feasible=False)
    g_db = np.arange(-50.0, 70.0, 0.29)
    n_forbidden = 0
    for j in range(0, len(b.phases_deg), 13):
        ivs = b.at("tracking", 0, j)
        edges = np.array([e for iv in ivs for e in iv if np.isfinite(e)])
        keep = np.ones(len(g_db), dtype=bool) if len(edges) == 0 else \
            np.min(np.abs(g_db[:, None] - edges[None, :]), axis=1) > 1e-4
        want = violates("tracking", spec, tpl, b.phases_deg[j], g_db[keep])
        got = engine_forbidden(ivs, g_db[keep])
        assert np.array_equal(got, want), (b.phases_deg[j], ivs)
        n_forbidden += int(want.sum())
        for e in edges:
            pair = violates("tracking", spec, tpl, b.phases_deg[j], np.array([e - 1e-4, e + 1e-4]))
            assert pair[0] != pair[1], (b.phases_deg[j], e, ivs)
    assert n_forbidden > 0
