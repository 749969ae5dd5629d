"""Compare two records of benchmarks/design_equality_record.py: EQUAL or the differences."""
import json
import sys

a = json.load(open(sys.argv[1]))
b = json.load(open(sys.argv[2]))



def cmp(k):
    print(f"{k:22s}", "EQUAL" if a.get(k) == b.get(k) else f"DIFF\n  before {a.get(k)}\n  after  {b.get(k)}")
for k in ("templates_hash", "bounds_hash", "bounds2_hash", "check_paper", "check_paper_perfreq", "check_paper_curves",
          "check2_nof", "check2_perfreq", "prefilter"):
    if k == "prefilter" and k in a and k in b:
        for kk in ("F", "objective", "check"):
            print(f"prefilter.{kk:12s}", "EQUAL" if a[k][kk] == b[k][kk] else f"DIFF {a[k][kk]} {b[k][kk]}")
        continue
    cmp(k)
ra = {(r["method"], r["seed"]): r for r in a["loopshape"]}
for r in b["loopshape"]:
    o = ra.get((r["method"], r["seed"]))
    if o is None:
        continue
    same = {k: o[k] == r[k] for k in ("cost", "hf_gain", "gain", "G", "n_evals", "rounds", "check")}
    print(r["method"], r["seed"], "ALL EQUAL" if all(same.values()) else same,
          f"cost {o['cost']:.12g} -> {r['cost']:.12g}  gain {o['gain']:.12g} -> {r['gain']:.12g}  n_evals {o['n_evals']} -> {r['n_evals']}  "
          f"t {o['elapsed_s']:.1f} -> {r['elapsed_s']:.1f} s")
