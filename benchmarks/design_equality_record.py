"""Equality record of the design library, to run before and after a refactor on the same machine.

Hashes of the paper family's templates, the bounds (paper family and an identified-like p2
family), the check reports of the paper's G/F; the loop-shaping results (cost, gain, controller
coefficients, evaluations, check) of method "sobol_nm" (the default; seeds 0..2 with ``full``,
else seed 0) and "fast" (seeds 0..2), and the prefilter of the default design; machine load.
Usage: ``python benchmarks/design_equality_record.py OUT.json [full|quick]`` (``quick``: fast
only), then ``python benchmarks/design_equality_compare.py BEFORE.json AFTER.json``.
"""
import hashlib
import json
import os
import sys
import time

import numpy as np

import workbench.design as D
from workbench.design.paper import paper_f, paper_family, paper_g, paper_spec


def h(a):
    a = np.ascontiguousarray(np.asarray(a, dtype=float))
    return hashlib.sha256(a.tobytes()).hexdigest()[:16]

def coeffs(G):
    return [list(map(float, G.num[0][0])), list(map(float, G.den[0][0]))]

out = {}
fam, spec = paper_family(), paper_spec()
t = time.perf_counter()
tpl = D.templates(fam, spec.omegas_rad_s)
out["templates_s"] = time.perf_counter() - t
out["templates_hash"] = h(np.c_[tpl.response.real, tpl.response.imag])
t = time.perf_counter()
bnd = D.bounds(tpl, spec)
out["bounds_s"] = time.perf_counter() - t
out["bounds_hash"] = {k: h(v) for k, v in bnd.intervals.items()}
# identified-like family
fam2 = D.p2_family((3000.0, 14000.0), (0.05, 0.4), (2.0, 20.0), name="ident_like")
tpl2 = D.templates(fam2, spec.omegas_rad_s)
bnd2 = D.bounds(tpl2, spec)
out["bounds2_hash"] = {k: h(v) for k, v in bnd2.intervals.items()}
# check of the paper controller
rep = D.check(fam, paper_g(), paper_f(), spec)
out["check_paper"] = rep.to_dict()
out["check_paper_perfreq"] = h(rep.per_frequency.to_numpy(dtype=float))
out["check_paper_curves"] = {k: h(v) for k, v in sorted(rep.curves.items())}
rep2 = D.check(fam2, paper_g(), None, spec)
out["check2_nof"] = rep2.to_dict()
out["check2_perfreq"] = h(rep2.per_frequency.to_numpy(dtype=float))
runs = []
methods = ["fast"] if "quick" in sys.argv else ["sobol_nm", "fast"]
for method in methods:
    for seed in (0, 1, 2):
        if method == "sobol_nm" and seed > 0 and "full" not in sys.argv:
            continue
        t = time.perf_counter()
        r = D.loopshape(bnd, fam, spec, seed=seed, method=method)
        el = time.perf_counter() - t
        runs.append({"method": method, "seed": seed, "cost": r.cost, "hf_gain": r.hf_gain, "gain": r.gain,
                     "G": coeffs(r.G), "n_evals": r.n_evals, "rounds": r.rounds, "elapsed_s": el,
                     "check": r.check.to_dict() if r.check else None})
        print(method, seed, r.cost, r.gain, r.n_evals, el, flush=True)
        if method == "sobol_nm" and seed == 0:
            t = time.perf_counter()
            pf = D.prefilter(fam, r.G, spec, seed=0)
            out["prefilter"] = {"F": coeffs(pf.F), "objective": pf.objective, "s": time.perf_counter() - t,
                                "check": pf.check.to_dict()}
            print("prefilter", pf.objective, flush=True)
out["loopshape"] = runs
out["loadavg"] = os.getloadavg()
json.dump(out, open(sys.argv[1], "w"), indent=1, sort_keys=True)
