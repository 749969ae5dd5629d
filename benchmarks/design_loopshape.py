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

* ``method="fast"`` (opt-in; settings ``FAST_DEFAULTS``): seeds 0..4 against DE at its default
  settings seed by seed (``fast_vs_de_default``: the same or a lower cost in <= 1/10 of the time).
  DE keeps the objective it always had (the shared sequential objective is not changed); the fast
  method's advantages are algorithmic: the gain solved exactly per shape (DE searches it as a
  sixth variable), every population evaluated in one vectorised call over the bound tables, a
  coarse (128-point) cost grid during the search, and an exact Nelder-Mead polish at the end.

Speed-ups are DE time / our time on the search alone (the extra single-plant bounds that
``loopshape`` builds between the design frequencies take the same time for both and are left out).

``python benchmarks/design_loopshape.py --only fast,de_default`` reruns only those parts and
merges them into the existing JSON (parts: ours, fast, de_default, de_time_to_target, designs).
"""

from __future__ import annotations

import json
import os
import platform
import sys
import time
from pathlib import Path

import numpy as np

from workbench.design import FeedbackCost, bounds, check, loopshape, prefilter, templates
from workbench.design.loopshape_search import FAST_DEFAULTS
from workbench.design.paper import paper_f, paper_family, paper_g, paper_spec

SEEDS = (0, 1, 2, 3, 4)
PARTS = ("ours", "fast", "de_default", "de_time_to_target", "designs")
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


def main(parts: tuple[str, ...] = PARTS) -> dict:
    path = Path(__file__).parent / "results" / "design_loopshape.json"
    prev = json.loads(path.read_text()) if set(parts) != set(PARTS) and path.exists() else {}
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

    if "ours" not in parts:
        out["ours"] = prev["ours"]
        costs = np.array([o["cost_duty_per_n"] for o in out["ours"]["runs"]])
        times = np.array([o["search_s"] for o in out["ours"]["runs"]])
    ours = [] if "ours" not in parts else None
    for seed in SEEDS if ours is not None else ():
        t0 = time.perf_counter()
        r = loopshape(b, fam, spec, seed=seed, method="sobol_nm", **kw)
        ours.append({"seed": seed, "search_s": r.extra["search_s"], "elapsed_s": time.perf_counter() - t0,
                     "cost_duty_per_n": r.cost, "n_evals": r.n_evals})
    if ours is not None:
        costs = np.array([o["cost_duty_per_n"] for o in ours])
        times = np.array([o["search_s"] for o in ours])
        out["ours"] = {"method": "sobol_nm (defaults: n_init 1024, n_starts 6, maxfev 1500)", "runs": ours,
                       "cost_min": float(costs.min()), "cost_median": float(np.median(costs)),
                       "cost_max": float(costs.max()), "search_s_median": float(np.median(times)),
                       "search_s_max": float(times.max())}

    if "fast" in parts:
        # untimed warm-up (first-call costs: lazy imports, allocator); DE runs after it, warm as well
        for _ in range(2):
            loopshape(b, fam, spec, seed=99, method="fast", **kw)
        fast = []
        for seed in SEEDS:
            r = loopshape(b, fam, spec, seed=seed, method="fast", **kw)
            fast.append({"seed": seed, "search_s": r.extra["search_s"], "cost_duty_per_n": r.cost,
                         "n_evals": r.n_evals})
        fc = np.array([f["cost_duty_per_n"] for f in fast])
        ft = np.array([f["search_s"] for f in fast])
        out["fast"] = {"method": f"fast (FAST_DEFAULTS: {FAST_DEFAULTS})", "runs": fast,
                       "cost_min": float(fc.min()), "cost_median": float(np.median(fc)), "cost_max": float(fc.max()),
                       "search_s_median": float(np.median(ft)), "search_s_max": float(ft.max())}
    else:
        out["fast"] = prev.get("fast")

    de_default = [] if "de_default" in parts else None
    for seed in SEEDS if de_default is not None else ():
        r = loopshape(b, fam, spec, seed=seed, method="de", **kw)
        de_default.append({"seed": seed, "search_s": r.extra["search_s"], "cost_duty_per_n": r.cost,
                           "n_evals": r.n_evals})
    if de_default is None:
        out["de_default"] = prev["de_default"]
        de_default = out["de_default"]["runs"]
    dcost = np.array([d["cost_duty_per_n"] for d in de_default])
    dtime = np.array([d["search_s"] for d in de_default])
    if "de_default" in parts:
        out["de_default"] = {"settings": "scipy defaults (popsize 15, maxiter 1000, tol 0.01, polish True)",
                             "runs": de_default, "cost_min": float(dcost.min()),
                             "cost_median": float(np.median(dcost)), "search_s_median": float(np.median(dtime)),
                             "n_seeds_as_good_as_our_worst": int(np.sum(dcost <= costs.max()))}
    if out["fast"] is not None:
        per_seed = []
        for f, d in zip(out["fast"]["runs"], de_default, strict=True):
            per_seed.append({"seed": f["seed"], "fast_s": f["search_s"], "fast_cost": f["cost_duty_per_n"],
                             "de_s": d["search_s"], "de_cost": d["cost_duty_per_n"],
                             "speedup_de_over_fast": d["search_s"] / f["search_s"],
                             "cost_le_de": bool(f["cost_duty_per_n"] <= d["cost_duty_per_n"]),
                             "goal_met": bool(f["cost_duty_per_n"] <= d["cost_duty_per_n"]
                                              and 10 * f["search_s"] <= d["search_s"])})
        fmed = out["fast"]["search_s_median"]
        out["fast_vs_de_default"] = {
            "goal": "the same or a lower cost than DE at scipy defaults in <= 1/10 of its time",
            "fairness": "same bounds, structure and margin; DE keeps its own (unchanged) sequential objective",
            "per_seed": per_seed, "n_seeds_goal_met": sum(p["goal_met"] for p in per_seed),
            "median_speedup": float(np.median(dtime)) / fmed,
            "median_cost_fast": out["fast"]["cost_median"], "median_cost_de": float(np.median(dcost)),
            "median_goal_met": bool(out["fast"]["cost_median"] <= np.median(dcost)
                                    and 10 * fmed <= np.median(dtime))}

    if "de_time_to_target" in parts:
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
    else:
        out["de_time_to_target"] = prev["de_time_to_target"]
    out["goal"] = "DE needs >= 10x our search time to reach a cost as low as ours"

    if "designs" in parts:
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
    else:
        out.update({k: prev[k] for k in ("qft_only", "with_decay_3.3")})
    out["goal_loopshape_s"] = 30.0
    out["machine"]["load_average_1min_end"] = os.getloadavg()[0]
    out["parts_rerun"] = list(parts)
    if set(parts) != set(PARTS):
        out["parts_kept_from_previous_run"] = [p for p in PARTS if p not in parts]
    path.write_text(json.dumps(out, indent=2))
    return out


if __name__ == "__main__":
    only = sys.argv[sys.argv.index("--only") + 1].split(",") if "--only" in sys.argv else list(PARTS)
    unknown = [p for p in only if p not in PARTS]
    if unknown:
        raise SystemExit(f"unknown parts {unknown}; choose from {', '.join(PARTS)}")
    print(json.dumps(main(tuple(only)), indent=2))
