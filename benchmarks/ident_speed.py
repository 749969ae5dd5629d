"""Speed of one process-model fit of a 22 950-sample record, per structure, wall clock and CPU time.

The record the identify stage fits: the default PRBS of the acquire stage
(``workbench.rig.signals.prbs``: 8 bits, 0.3 s bits, 3 periods, 0.45 +/- 0.5 duty at 0.01 s) into
a linear P2 (K 1.1e4 N/duty, T1 0.13 s, T2 6.8 s) starting at rest at duty 0.45, plus 2 N white
noise. Each fit (grid + least squares + covariance + residual tests) is timed ``--repeat`` times
after a warm-up; median and min of the wall time and of the process CPU time are reported with
the load average before and after. BLAS is single-threaded unless ``OPENBLAS_NUM_THREADS`` is set
(on a 2-core machine shared with other jobs a multi-threaded OpenBLAS call on a 23 000 x 6 matrix
can cost 10x more). On a loaded machine the CPU time is the steadier number, and
``--reference-commit REV`` times the ``ident/`` package of that git revision (extracted to a temporary
directory and imported under another name) interleaved with the current one on the same record, so
that both see the same load (``reference`` and ``speedup_cpu`` in the JSON).

Run: python benchmarks/ident_speed.py [--repeat 7] [--label default] [--reference-commit 2fc1ea1]
Writes benchmarks/results/ident_speed.json (one entry per label).
"""

from __future__ import annotations

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")

import argparse  # noqa: E402
import importlib  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable  # noqa: E402
from pathlib import Path  # noqa: E402
from typing import Any  # noqa: E402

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


def reference_fit(rev: str, tmp: Path) -> Callable[..., Any]:
    """``fit_p2`` of the ``ident/`` package at git revision ``rev`` (imported as ``ident_ref``)."""
    root = Path(__file__).resolve().parents[1]
    names = subprocess.run(["git", "ls-tree", "--name-only", rev, "ident/"], cwd=root, check=True,
                           capture_output=True, text=True).stdout.split()
    pkg = tmp / "ident_ref"
    pkg.mkdir()
    for name in names:
        if name.endswith(".py"):
            text = subprocess.run(["git", "show", f"{rev}:{name}"], cwd=root, check=True, capture_output=True,
                                  text=True).stdout
            (pkg / Path(name).name).write_text(text)
    sys.path.insert(0, str(tmp))
    return importlib.import_module("ident_ref").fit_p2


def timed(fit: Callable[..., Any], u: np.ndarray, y: np.ndarray, st: str) -> tuple[float, float, Any]:
    t0, c0 = time.perf_counter(), time.process_time()
    m = fit(u, y, TS_S, structure=st)
    return time.perf_counter() - t0, time.process_time() - c0, m


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=7)
    ap.add_argument("--label", default="default")
    ap.add_argument("--reference-commit", default="", help="also time ident/ of this git revision")
    args = ap.parse_args()
    u, y = record()
    with tempfile.TemporaryDirectory() as tmp:
        ref_fit = reference_fit(args.reference_commit, Path(tmp)) if args.reference_commit else None
        fit_p2(u[:3000], y[:3000], TS_S)  # warm-up (imports, caches)
        if ref_fit is not None:
            ref_fit(u[:3000], y[:3000], TS_S)
        load_before = os.getloadavg()
        res: dict[str, dict[str, Any]] = {}
        for st in STRUCTURES:
            wall, cpu, rwall, rcpu = [], [], [], []
            for _ in range(args.repeat):
                w, c, m = timed(fit_p2, u, y, st)
                wall.append(w)
                cpu.append(c)
                if ref_fit is not None:
                    w, c, mr = timed(ref_fit, u, y, st)
                    rwall.append(w)
                    rcpu.append(c)
            res[st] = {"wall_median_s": float(np.median(wall)), "wall_min_s": min(wall),
                       "cpu_median_s": float(np.median(cpu)), "cpu_min_s": min(cpu), "n": len(wall),
                       "nfev": m.nfev, "k": m.k, "t1_s": m.t1_s, "t2_s": m.t2_s, "fit_percent": m.fit_percent}
            if ref_fit is not None:
                same = all(getattr(m, a) == getattr(mr, a) for a in ("k", "t1_s", "t2_s", "td_s", "tz_s"))
                res[st]["reference"] = {"commit": args.reference_commit, "wall_median_s": float(np.median(rwall)),
                                        "cpu_median_s": float(np.median(rcpu)), "nfev": mr.nfev,
                                        "same_parameters": bool(same)}
                res[st]["speedup_cpu"] = float(np.median(rcpu) / np.median(cpu))
                res[st]["speedup_wall"] = float(np.median(rwall) / np.median(wall))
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
