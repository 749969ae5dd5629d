"""Speed of one P2 fit of a 23 000-sample record (and the other structures), wall clock.

A linear P2 (K 1.1e4, T1 0.13 s, T2 6.8 s), 8-bit PRBS, 0.3 s bits, 3 periods at 0.01 s, 2 N noise.
Each fit is timed ``--repeat`` times; min and median reported. BLAS threads are left as the
environment sets them (``blas_threads`` in the JSON); on this 2-core machine under load from other
jobs, a multi-threaded OpenBLAS call on 23 000 x 6 matrices can cost 10x more than single-threaded,
so run it with ``OPENBLAS_NUM_THREADS=1`` as well (``--label``).

Run: python benchmarks/ident_speed.py [--repeat 5] [--label default]
Writes benchmarks/results/ident_speed.json (one entry per label).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path

import numpy as np

from workbench.ident import discretise_zoh, fit_p2, prbs_input, steady_state_x0
from workbench.ident.structures import ModelStructure, denominator, numerator


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=5)
    ap.add_argument("--label", default="default")
    args = ap.parse_args()
    ts = 0.01
    u = prbs_input(ts_s=ts)
    k, t1, t2 = 1.1e4, 0.13, 6.8
    dm = discretise_zoh(numerator(k), denominator(ModelStructure.parse("P2"), {"t1_s": t1, "t2_s": t2}), ts)
    y = dm.forced(u) + dm.free(steady_state_x0(k, t1, t2, 0.45), u.size)
    y = y + 2.0 * np.random.default_rng(0).standard_normal(u.size)
    fit_p2(u[:2000], y[:2000], ts)  # warm-up (imports, caches)
    res = {}
    for st in ("P2", "P1", "P2Z", "P2U", "P2D"):
        times = []
        for _ in range(args.repeat if st == "P2" else max(1, args.repeat // 2)):
            t0 = time.perf_counter()
            m = fit_p2(u, y, ts, structure=st)
            times.append(time.perf_counter() - t0)
        res[st] = {"min_s": min(times), "median_s": float(np.median(times)), "n": len(times), "nfev": m.nfev}
    entry = {"what": "wall time of fit_p2 on a 22 950-sample record (grid + least squares + covariance)",
             "n_samples": int(u.size), "fits": res, "p2_under_1s": res["P2"]["median_s"] < 1.0,
             "blas_threads": os.environ.get("OPENBLAS_NUM_THREADS", "default"),
             "machine": {"platform": platform.platform(), "processor": platform.processor(),
                         "python": platform.python_version(), "cpu_count": os.cpu_count(),
                         "load_avg": os.getloadavg()}}
    path = Path(__file__).parent / "results" / "ident_speed.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    data = json.loads(path.read_text()) if path.exists() else {}
    data[args.label] = entry
    path.write_text(json.dumps(data, indent=2))
    print(json.dumps(entry, indent=2))


if __name__ == "__main__":
    main()
