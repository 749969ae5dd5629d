"""Benchmark: QFT bounds for the paper's problem (9 frequencies, every spec type, 0.5 deg phases,
>= 5000-point templates). Writes benchmarks/results/design_bounds.json."""

from __future__ import annotations

import json
import math
import os
import platform
import time
from pathlib import Path

import numba
import numpy as np

from workbench.design import Spec, bounds, templates
from workbench.design.paper import paper_family, paper_spec


def main() -> dict:
    fam = paper_family()
    base = paper_spec().to_dict()
    # every spec type: the paper's three plus an input-disturbance and a control-effort bound
    base["input_disturbance"] = 3000.0      # N per duty
    base["control_effort"] = 0.2            # duty per N
    spec = Spec.from_dict(base)
    t0 = time.perf_counter()
    tpl = templates(fam, spec.omegas_rad_s, max_refine=1)
    t_templates = time.perf_counter() - t0
    t0 = time.perf_counter()
    bounds(tpl, spec)  # warm-up (numba compilation, or loading it from the cache), not measured below
    t_first = time.perf_counter() - t0
    times = []
    cpu = []
    per_spec = {}
    for _ in range(5):
        t0, c0 = time.perf_counter(), time.process_time()
        b = bounds(tpl, spec)
        times.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    for name in spec.spec_names:
        best = math.inf
        for _ in range(3):
            t0 = time.perf_counter()
            bounds(tpl, spec, specs=(name,))
            best = min(best, time.perf_counter() - t0)
        per_spec[name] = best
    df = b.to_frame()
    out = {
        "what": "bounds() for the paper's family and spec plus input-disturbance and control-effort bounds: "
                "9 design frequencies, 5 spec types, 0.5 deg phase grid (721 phases)",
        "machine": {"platform": platform.platform(), "processor": platform.processor(),
                    "python": platform.python_version(), "cpu_count": os.cpu_count(),
                    "load_average_1min": os.getloadavg()[0]},
        "method": "exact per-phase intervals; tracking by certified scan + branch-and-bound extremes, quadratic "
                  "specs with leaf pruning (see design/bounds.py); the same results as solving every point",
        "n_template_points": tpl.n_points,
        "template_hull_change_db": float(np.max(tpl.hull_change_db)),
        "templates_s": t_templates,
        "first_call_s": t_first,
        "numba_threads": numba.get_num_threads(),
        "bounds_s_runs": times,
        "bounds_s_best": min(times),
        "bounds_s_median": float(np.median(times)),
        "bounds_cpu_s_runs": cpu,
        "per_spec_s_best_of_3": per_spec,
        "n_intervals": int(len(df)),
        "goal_s": 1.0,
        "tracking_top_at_0.01_rad_s_db": float(df[(df.spec == "tracking") & (df.omega_rad_s == 0.01)].hi_db.max()),
    }
    path = Path(__file__).parent / "results" / "design_bounds.json"
    path.write_text(json.dumps(out, indent=2))
    return out


if __name__ == "__main__":
    print(json.dumps(main(), indent=2))
