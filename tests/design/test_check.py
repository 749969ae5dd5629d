"""The verification report on the paper's own design (Eqs. 8 and 9): computed and consistent."""

import functools
import json

import numpy as np
import pytest

from workbench.design import check
from workbench.design.paper import paper_f, paper_family, paper_g, paper_spec


@functools.lru_cache(maxsize=1)
def paper_report():
    return check(paper_family(), paper_g(), paper_f(), paper_spec())


def test_report_is_internally_consistent():
    rep = paper_report()
    assert rep.n_omega >= 500
    names = [r.spec for r in rep.rows]
    for n in ("robust_stability", "sensitivity", "tracking", "closed_loop_stability", "step_envelope",
              "overshoot", "settling_time"):
        assert n in names
    assert rep.passed == all(r.passed for r in rep.rows if r.checked)
    for r in rep.rows:
        if r.checked and np.isfinite(r.margin):
            assert r.passed == (r.margin >= 0), r
    d = json.loads(rep.to_json())
    assert d["passed"] == rep.passed and len(d["rows"]) == len(rep.rows)


def test_worst_cases_reproduce_where_reported():
    rep = paper_report()
    spec = paper_spec()
    fam = paper_family()
    g = paper_g()
    for name in ("robust_stability", "sensitivity"):
        row = rep.row(name)
        w = np.array([row.omega_rad_s])
        p = fam.response(w, {k: np.array([v]) for k, v in row.params.items()})[0, 0]
        gw = np.polyval(g.num[0][0], 1j * w[0]) / np.polyval(g.den[0][0], 1j * w[0])
        L = gw * p
        value = 20 * np.log10(abs(L / (1 + L)) if name == "robust_stability" else abs(1 / (1 + L)))
        assert abs(value - row.value) < 1e-9
        limit = spec.robust_stability_m if name == "robust_stability" else spec.sensitivity.value
        assert abs(row.limit - 20 * np.log10(limit)) < 1e-12
    # the published design is stable over the box but, checked densely, misses some of its specs
    assert rep.row("closed_loop_stability").passed
    assert not rep.passed
    per_f = rep.per_frequency
    assert len(per_f) == rep.n_omega
    assert np.isclose(per_f.t_max_db.max(), rep.row("robust_stability").value)


def test_batched_closed_loop_poles_are_np_roots_per_plant():
    from workbench.design._check import closed_loop_poles_max_real

    rng = np.random.default_rng(3)
    num_g, den_g = np.array([2.0, 3.0, 1.0]), np.array([1.0, 4.0, 2.0, 0.0])
    num_p = rng.uniform(0.5, 3.0, (50, 1))
    den_p = np.c_[rng.uniform(0.1, 2.0, (50, 2)), np.ones(50)]
    den_p[7, 0] = 0.0   # a lower-order plant: leading zero, the np.roots path
    got = closed_loop_poles_max_real(num_g, den_g, num_p, den_p)
    for i in range(50):
        char = np.trim_zeros(np.polyadd(np.polymul(den_g, den_p[i]), np.polymul(num_g, num_p[i])), "f")
        assert got[i] == np.max(np.real(np.roots(char)))


def test_a_precomputed_grid_gives_the_same_report():
    from workbench.design import CheckGrid
    from workbench.design.errors import SpecError

    fam, spec = paper_family(), paper_spec()
    grid = CheckGrid.of(fam, spec)
    a = check(fam, paper_g(), None, spec, grid=grid)
    b = check(fam, paper_g(), None, spec)
    assert a.to_dict() == b.to_dict()
    assert a.per_frequency.equals(b.per_frequency)
    with pytest.raises(SpecError):
        check(paper_family(), paper_g(), None, spec, grid=grid)   # another family object
