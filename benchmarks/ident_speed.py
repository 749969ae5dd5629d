"""Speed of one process-model fit of a 22 950-sample record, per structure, wall clock and CPU time.

The record the identify stage fits: the default PRBS of the acquire stage
(``workbench.rig.signals.prbs``: 8 bits, 0.3 s bits, 3 periods, 0.45 +/- 0.5 duty at 0.01 s) into
a linear P2 (K 1.1e4 N/duty, T1 0.13 s, T2 6.8 s) starting at rest at duty 0.45, plus 2 N white
noise. Each fit (grid + least squares + covariance + residual tests) is timed ``--repeat`` times
after a warm-up; median and min of the wall time and of the process CPU time are reported with
the load average before and after. BLAS is single-threaded unless ``OPENBLAS_NUM_THREADS`` is set
(on a 2-core machine shared with other jobs a multi-threaded OpenBLAS call on a 23 000 x 6 matrix
can cost 10x more). On a loaded machine the CPU time is the steadier number.

Run: python benchmarks/ident_speed.py [--repeat 7] [--label default]
Writes benchmarks/results/ident_speed.json (one entry per label).
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

from workbench.ident import discretise_zoh, fit_p2, steady_state_x0  # noqa: E402
from workbench.ident.structures import ModelStructure, denominator, numerator  # noqa: E402
from workbench.rig.signals import prbs  # noqa: E402

STRUCTURES = ("P2", "P2D", "P1", "P2Z", "P2U")
TS_S = 0.01
K, T1_S, T2_S, NOISE_N = 1.1e4, 0.13, 6.8, 2.0


def record() -> tuple[np.ndarray, np.ndarray]:
    u = prbs(ts_s=TS_S)
    dm = discretise_zoh(numerator(K), denominator(ModelStructure.parse("P2"), {"t1_s": T1_S, "t2_s": T2_S}), TS_S)
    y = dm.forced(u) + dm.free(steady_state_x0(K, T1_S, T2_S, 0.45), u.size)
    return u, y + NOISE_N * np.random.default_rng(0).standard_normal(u.size)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=7)
    ap.add_argument("--label", default="default")
    args = ap.parse_args()
    u, y = record()
    fit_p2(u[:3000], y[:3000], TS_S)  # warm-up (imports, caches)
    load_before = os.getloadavg()
    res = {}
    for st in STRUCTURES:
        wall, cpu = [], []
        for _ in range(args.repeat):
            t0, c0 = time.perf_counter(), time.process_time()
            m = fit_p2(u, y, TS_S, structure=st)
            wall.append(time.perf_counter() - t0)
            cpu.append(time.process_time() - c0)
        res[st] = {"wall_median_s": float(np.median(wall)), "wall_min_s": min(wall),
                   "cpu_median_s": float(np.median(cpu)), "cpu_min_s": min(cpu), "n": len(wall), "nfev": m.nfev,
                   "k": m.k, "t1_s": m.t1_s, "t2_s": m.t2_s, "fit_percent": m.fit_percent}
    entry = {"what": "time of fit_p2 on the identify stage's default record (grid + least squares + covariance)",
             "n_samples": int(u.size), "fits": res,
             "targets": {"P2_wall_median_below_0.2_s": res["P2"]["wall_median_s"] < 0.2,
                         "P2D_wall_median_below_0.5_s": res["P2D"]["wall_median_s"] < 0.5},
             "blas_threads": os.environ.get("OPENBLAS_NUM_THREADS", "default"),
             "machine": {"platform": platform.platform(), "processor": platform.processor(),
                         "python": platform.python_version(), "cpu_count": os.cpu_count(),
                         "load_avg_before": load_before, "load_avg_after": os.getloadavg()}}
    path = Path(__file__).parent / "results" / "ident_speed.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    data = json.loads(path.read_text()) if path.exists() else {}
    data[args.label] = entry
    path.write_text(json.dumps(data, indent=2))
    print(json.dumps(entry, indent=2))


if __name__ == "__main__":
    main()
