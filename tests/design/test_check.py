"""The verification report on the paper's own design (Eqs. 8 and 9): computed and consistent."""

import functools
import json

import numpy as np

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
