"""Benchmark: automatic loop shaping for the paper's problem, against
scipy.optimize.differential_evolution on the same structure, bounds and cost; then the prefilter
and the full check. Writes benchmarks/results/design_loopshape.json."""

from __future__ import annotations

import json
import os
import platform
import time
from pathlib import Path

import numpy as np
from workbench.design import FeedbackCost, bounds, check, loopshape, prefilter, templates
from workbench.design.paper import paper_f, paper_family, paper_g, paper_spec


def _rows(report):
    return {r.spec: {"passed": r.passed, "value": r.value, "limit": r.limit, "omega_rad_s": r.omega_rad_s}
            for r in report.rows if r.checked}


def main() -> dict:
    fam, spec = paper_family(), paper_spec()
    tpl = templates(fam, spec.omegas_rad_s, max_refine=0)
    t0 = time.perf_counter()
    b = bounds(tpl, spec)
    t_bounds = time.perf_counter() - t0
    cost = FeedbackCost(fam, spec.ts_s)
    g_cost, g_hf = cost(np.asarray(paper_g().num[0][0]), np.asarray(paper_g().den[0][0]))
    out = {"what": "loopshape() on the paper's family and spec (structure 'paper' = Eq. 8), "
                   "cost = RMS noise-to-duty gain of the Tustin-discretised loop at Ts = 0.01 s",
           "machine": {"platform": platform.platform(), "processor": platform.processor(),
                       "python": platform.python_version(), "cpu_count": os.cpu_count(),
                       "load_average_1min": os.getloadavg()[0]},
           "n_template_points": tpl.n_points, "bounds_s": t_bounds,
           "paper_G": {"cost_duty_per_n": g_cost, "hf_gain_duty_per_n": g_hf,
                       "check_feedback_only": _rows(check(fam, paper_g(), None, spec)),
                       "check_with_paper_F": _rows(check(fam, paper_g(), paper_f(), spec))}}
    # search only (same bounds set, no verification rounds): ours vs differential evolution
    for method in ("sobol_nm", "es", "de"):
        t0 = time.perf_counter()
        r = loopshape(b, fam, spec, structure="paper", seed=0, method=method, verify=False)
        elapsed = time.perf_counter() - t0
        if method == "de":  # and with a tighter budget, as a second reference point
            r2 = loopshape(b, fam, spec, structure="paper", seed=0, method=method, verify=False,
                           de_options={"maxiter": 300, "tol": 1e-8, "polish": False})
            out["search_de_maxiter300"] = {"search_s": r2.extra["search_s"], "cost_duty_per_n": r2.cost,
                                           "n_evals": r2.n_evals}
        out[f"search_{method}"] = {"elapsed_s": elapsed, "search_s": r.extra["search_s"],
                                   "cost_duty_per_n": r.cost,
                                   "hf_gain_duty_per_n": r.hf_gain, "n_evals": r.n_evals}
    # the extra single-plant bounds between the design frequencies are built once per call for both
    out["speedup_vs_de_search"] = out["search_de"]["search_s"] / out["search_sobol_nm"]["search_s"]
    out["speedup_vs_de_total"] = out["search_de"]["elapsed_s"] / out["search_sobol_nm"]["elapsed_s"]
    out["speedup_es_vs_de_search"] = out["search_de"]["search_s"] / out["search_es"]["search_s"]
    out["cost_ratio_ours_over_de"] = out["search_sobol_nm"]["cost_duty_per_n"] / out["search_de"]["cost_duty_per_n"]
    # the full automatic design: feedback-only QFT, and with a closed-loop decay-rate intent + prefilter
    for label, decay in (("qft_only", 0.0), ("with_decay_3.3", 3.3)):
        t0 = time.perf_counter()
        r = loopshape(b, fam, spec, structure="paper", seed=0, min_decay_rate_1_s=decay)
        t_ls = time.perf_counter() - t0
        entry = {"loopshape_s": t_ls, "rounds": r.rounds, "cost_duty_per_n": r.cost, "hf_gain_duty_per_n": r.hf_gain,
                 "G_num": list(map(float, r.G.num[0][0])), "G_den": list(map(float, r.G.den[0][0])),
                 "check_passed": r.check.passed, "check": _rows(r.check)}
        t0 = time.perf_counter()
        pf = prefilter(fam, r.G, spec)
        entry.update(prefilter_s=time.perf_counter() - t0, F_num=list(map(float, pf.F.num[0][0])),
                     F_den=list(map(float, pf.F.den[0][0])), full_check_passed=pf.check.passed,
                     full_check=_rows(pf.check))
        out[label] = entry
    out["goal_loopshape_s"] = 30.0
    path = Path(__file__).parent / "results" / "design_loopshape.json"
    path.write_text(json.dumps(out, indent=2))
    return out


if __name__ == "__main__":
    print(json.dumps(main(), indent=2))
