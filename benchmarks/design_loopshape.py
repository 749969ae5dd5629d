"""Benchmark: automatic loop shaping for the paper's problem against
scipy.optimize.differential_evolution on the same structure, bounds and cost; then the full
automatic designs (prefilter and dense check). Writes benchmarks/results/design_loopshape.json.

The search comparison is on the pure frequency-domain QFT problem (``min_decay_rate_1_s=0``,
structure "paper" = Eq. 8, no verification rounds, the same bound set for both):

* ours (``method="sobol_nm"``): seeds 0..4, search time and cost;
* DE at scipy's default settings (popsize 15, maxiter 1000, tol 0.01, polish): seeds 0..4;
* DE's time to target: tol = 0, maxiter unlimited, no polishing, stopped at the first generation
  whose best cost is <= the target or after ``DE_BUDGET_S`` seconds; the target is the *worst*
  of our five costs (the most lenient target for DE) and, second, our median cost.

Speed-ups are DE time / our time on the search alone (the extra single-plant bounds that
``loopshape`` builds between the design frequencies take the same time for both and are left out).
"""

from __future__ import annotations

import json
import os
import platform
import time
from pathlib import Path

import numpy as np

from workbench.design import FeedbackCost, bounds, check, loopshape, prefilter, templates
from workbench.design.paper import paper_f, paper_family, paper_g, paper_spec

SEEDS = (0, 1, 2, 3, 4)
DE_BUDGET_S = 30.0


def _rows(report):
    return {r.spec: {"passed": r.passed, "value": r.value, "limit": r.limit, "omega_rad_s": r.omega_rad_s}
            for r in report.rows if r.checked}


def _time_to(trace, target):
    """First (time, evaluations) of the DE trace at which the best cost is <= target, or None."""
    for t, f, n in trace:
        if f <= target:
            return t, n
    return None


def main() -> dict:
    fam, spec = paper_family(), paper_spec()
    tpl = templates(fam, spec.omegas_rad_s, max_refine=0)
    bounds(tpl, spec)   # warm-up: numba compilation / cache load
    t0 = time.perf_counter()
    b = bounds(tpl, spec)
    t_bounds = time.perf_counter() - t0
    cost = FeedbackCost(fam, spec.ts_s)
    g_cost, g_hf = cost(np.asarray(paper_g().num[0][0]), np.asarray(paper_g().den[0][0]))
    out = {"what": "loopshape() search on the paper's family and spec (structure 'paper' = Eq. 8, "
                   "min_decay_rate_1_s = 0), ours (Sobol + Nelder-Mead) against scipy differential_evolution "
                   "on the same bounds and cost; cost = RMS noise-to-duty gain of the Tustin-discretised loop "
                   "at Ts = 0.01 s (duty per N). Then the full automatic designs.",
           "machine": {"platform": platform.platform(), "processor": platform.processor(),
                       "python": platform.python_version(), "cpu_count": os.cpu_count(),
                       "load_average_1min_start": os.getloadavg()[0]},
           "n_template_points": tpl.n_points, "bounds_s": t_bounds,
           "paper_G": {"cost_duty_per_n": g_cost, "hf_gain_duty_per_n": g_hf,
                       "check_feedback_only": _rows(check(fam, paper_g(), None, spec)),
                       "check_with_paper_F": _rows(check(fam, paper_g(), paper_f(), spec))}}
    kw = {"structure": "paper", "verify": False, "min_decay_rate_1_s": 0.0}

    ours = []
    for seed in SEEDS:
        t0 = time.perf_counter()
        r = loopshape(b, fam, spec, seed=seed, method="sobol_nm", **kw)
        ours.append({"seed": seed, "search_s": r.extra["search_s"], "elapsed_s": time.perf_counter() - t0,
                     "cost_duty_per_n": r.cost, "n_evals": r.n_evals})
    costs = np.array([o["cost_duty_per_n"] for o in ours])
    times = np.array([o["search_s"] for o in ours])
    out["ours"] = {"method": "sobol_nm (defaults: n_init 1024, n_starts 6, maxfev 1500)", "runs": ours,
                   "cost_min": float(costs.min()), "cost_median": float(np.median(costs)),
                   "cost_max": float(costs.max()), "search_s_median": float(np.median(times)),
                   "search_s_max": float(times.max())}

    de_default = []
    for seed in SEEDS:
        r = loopshape(b, fam, spec, seed=seed, method="de", **kw)
        de_default.append({"seed": seed, "search_s": r.extra["search_s"], "cost_duty_per_n": r.cost,
                           "n_evals": r.n_evals})
    dcost = np.array([d["cost_duty_per_n"] for d in de_default])
    dtime = np.array([d["search_s"] for d in de_default])
    out["de_default"] = {"settings": "scipy defaults (popsize 15, maxiter 1000, tol 0.01, polish True)",
                         "runs": de_default, "cost_min": float(dcost.min()), "cost_median": float(np.median(dcost)),
                         "search_s_median": float(np.median(dtime)),
                         "n_seeds_as_good_as_our_worst": int(np.sum(dcost <= costs.max()))}

    targets = {"our_worst": float(costs.max()), "our_median": float(np.median(costs))}
    de_long = []
    for seed in SEEDS:
        r = loopshape(b, fam, spec, seed=seed, method="de", **kw,
                      de_options={"tol": 0.0, "maxiter": 1_000_000, "polish": False,
                                  "target_cost": targets["our_median"], "time_budget_s": DE_BUDGET_S})
        tr = r.extra["de_trace"]
        entry = {"seed": seed, "search_s": r.extra["search_s"], "best_cost_duty_per_n": tr[-1][1],
                 "n_evals": tr[-1][2]}
        for name, target in targets.items():
            hit = _time_to(tr, target)
            entry[f"time_to_{name}_s"] = None if hit is None else hit[0]
            entry[f"evals_to_{name}"] = None if hit is None else hit[1]
        de_long.append(entry)
    summary = {}
    for name, target in targets.items():
        hits = [e[f"time_to_{name}_s"] for e in de_long]
        reached = [h for h in hits if h is not None]
        # a run that did not reach the target counts as "more than the budget"
        med = float(np.median([h if h is not None else np.inf for h in hits]))
        summary[name] = {"target_cost_duty_per_n": target, "n_seeds_reached": len(reached),
                         "time_to_target_s_median": med if np.isfinite(med) else f"> {DE_BUDGET_S} s (not reached)",
                         "time_to_target_s_min": min(reached) if reached else None,
                         "speedup_median_de_over_ours": (med / float(np.median(times))) if np.isfinite(med)
                         else f"> {DE_BUDGET_S / float(np.median(times)):.3g} (DE did not reach it within the budget)"}
    out["de_time_to_target"] = {"settings": "tol 0, maxiter unlimited, polish False, popsize 15; stopped at the "
                                            f"our-median target or after {DE_BUDGET_S} s",
                                "budget_s": DE_BUDGET_S, "runs": de_long, "summary": summary}
    out["goal"] = "DE needs >= 10x our search time to reach a cost as low as ours"

    # the full automatic design: feedback-only QFT, and with a closed-loop decay-rate intent + prefilter
    for label, decay in (("qft_only", 0.0), ("with_decay_3.3", 3.3)):
        t0 = time.perf_counter()
        r = loopshape(b, fam, spec, structure="paper", seed=0, min_decay_rate_1_s=decay)
        t_ls = time.perf_counter() - t0
        entry = {"loopshape_s": t_ls, "search_s": r.extra["search_s"], "rounds": r.rounds,
                 "cost_duty_per_n": r.cost, "hf_gain_duty_per_n": r.hf_gain,
                 "G_num": list(map(float, r.G.num[0][0])), "G_den": list(map(float, r.G.den[0][0])),
                 "check_passed": r.check.passed, "check": _rows(r.check)}
        t0 = time.perf_counter()
        pf = prefilter(fam, r.G, spec)
        entry.update(prefilter_s=time.perf_counter() - t0, F_num=list(map(float, pf.F.num[0][0])),
                     F_den=list(map(float, pf.F.den[0][0])), full_check_passed=pf.check.passed,
                     full_check=_rows(pf.check))
        out[label] = entry
    out["goal_loopshape_s"] = 30.0
    out["machine"]["load_average_1min_end"] = os.getloadavg()[0]
    path = Path(__file__).parent / "results" / "design_loopshape.json"
    path.write_text(json.dumps(out, indent=2))
    return out


if __name__ == "__main__":
    print(json.dumps(main(), indent=2))
