"""Benchmark: the dense check of the paper's problem, now and before it was batched.

The dense check (``workbench.design.check``: 600 frequencies over the paper's family of 444
plants, closed-loop poles of each, step responses of F T for 60 of them) is what ``workbench
design check --json``, the studio's ``POST /api/check`` and the design stage run. Timed here in
process through ``check_controllers`` (what the CLI and the studio call: the family and spec
loaded, the grid built, the check) for the paper's G and F, median of N, and split by part
(the family on the grid, the closed-loop poles, the step responses, the rest: the frequency
rows). "Before" is the per-plant implementation of ``design/_check.py`` at ``--before`` (a git
commit; skipped when git or the commit is missing), loaded from git into this process and timed
the same way, under the same load; its report is compared with today's (the JSON of ``design
check --json``, the per-frequency table and the curves). Also the first check in a fresh process
(it fills the tracking models' step responses, kept per spec) and ``workbench design check
--json`` end to end (interpreter start and imports included). Load averages before and after
(2 shared cores: read the numbers with them). Run with ``nice``.

Run: nice python benchmarks/design_check.py [--n 20] [--before f356af3] → benchmarks/results/design_check.json
"""

from __future__ import annotations

import argparse
import contextlib
import functools
import importlib.util
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
RESULTS = ROOT / "benchmarks" / "results" / "design_check.json"
COLD = """
import time
t0 = time.perf_counter()
from workbench.design import check
from workbench.design.paper import paper_f, paper_family, paper_g, paper_spec
fam, G, F, spec = paper_family(), paper_g(), paper_f(), paper_spec()
t1 = time.perf_counter()
check(fam, G, F, spec)
t2 = time.perf_counter()
check(fam, G, F, spec)
t3 = time.perf_counter()
print((t1 - t0) * 1000, (t2 - t1) * 1000, (t3 - t2) * 1000)
"""


def load_before(commit: str):
    """design/_check.py at ``commit`` as a module of its own (its imports are the package's)."""
    try:
        src = subprocess.run(["git", "-C", str(ROOT), "show", f"{commit}:design/_check.py"], check=True,
                             capture_output=True, text=True).stdout
    except (OSError, subprocess.CalledProcessError):
        return None
    name = "workbench.design._check_before"
    spec = importlib.util.spec_from_loader(name, loader=None)
    assert spec is not None
    mod = importlib.util.module_from_spec(spec)
    sys.modules[name] = mod
    exec(compile(src, f"{commit}:design/_check.py", "exec"), mod.__dict__)
    return mod


class Parts:
    """Wall time spent in named module functions while it is active (module attributes wrapped)."""

    def __init__(self, mod, names: dict[str, str]):
        self.mod, self.names, self.acc = mod, names, dict.fromkeys(names.values(), 0.0)

    def __enter__(self):
        self.saved = {}
        for attr, label in self.names.items():
            owner, _, leaf = attr.rpartition(".")
            obj = getattr(self.mod, owner) if owner else self.mod
            f = obj.__dict__[leaf]
            self.saved[attr] = (obj, leaf, f)
            inner = f.__func__ if isinstance(f, classmethod) else f

            def timed(*a, _f=inner, _label=label, **k):
                t0 = time.perf_counter()
                try:
                    return _f(*a, **k)
                finally:
                    self.acc[_label] += time.perf_counter() - t0
            timed = functools.wraps(inner)(timed)
            setattr(obj, leaf, classmethod(timed) if isinstance(f, classmethod) else timed)
        return self

    def __exit__(self, *exc):
        for obj, leaf, f in self.saved.values():
            setattr(obj, leaf, f)


def stats_ms(xs: list[float]) -> dict[str, float]:
    ys = sorted(1000 * x for x in xs)
    return {"n": len(ys), "median": statistics.median(ys), "min": ys[0], "max": ys[-1]}


@contextlib.contextmanager
def using(check_fn):
    """``workbench.design.check`` is ``check_fn`` meanwhile (check_controllers imports it when called)."""
    import workbench.design as design

    saved = design.check
    design.check = check_fn
    try:
        yield
    finally:
        design.check = saved


def time_impl(check_fn, run, n: int) -> tuple[list[float], list[float]]:
    with using(check_fn):
        run()                      # warm-up: imports, the tracking models' responses
        wall, cpu = [], []
        for _ in range(n):
            t0, c0 = time.perf_counter(), time.process_time()
            run()
            wall.append(time.perf_counter() - t0)
            cpu.append(time.process_time() - c0)
        return wall, cpu


def main() -> dict:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--n", type=int, default=20, help="timed checks per implementation (before: n // 4, >= 3)")
    ap.add_argument("--before", default="f356af3", help="git commit of the per-plant implementation ('' skips)")
    ap.add_argument("--out", type=Path, default=RESULTS)
    args = ap.parse_args()
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

    import workbench.design._check as after
    from workbench.datasets import Store
    from workbench.pipelines.stages.design import check_controllers, paper_controllers

    out: dict = {"what": "the dense check of the paper's problem (paper family, paper spec, the paper's G and F, "
                         "600 frequencies) through check_controllers, as design check --json and POST /api/check",
                 "machine": {"platform": platform.platform(), "python": platform.python_version(),
                             "cpu_count": os.cpu_count(), "loadavg_at_start": os.getloadavg()}}
    store = Store(Path(tempfile.mkdtemp(prefix="check_bench_")) / "store")
    G, F = paper_controllers()
    report: dict = {}

    def run():
        report["r"] = check_controllers(store, family="paper", G=G, F=F, spec="paper", n_omega=600)

    wall, cpu = time_impl(after.check, run, args.n)
    out["after_ms"] = stats_ms(wall)
    out["after_cpu_ms"] = stats_ms(cpu)
    rep_after = report["r"]
    with Parts(after, {"CheckGrid.of": "family_on_grid", "closed_loop_poles_max_real": "closed_loop_poles",
                       "step_responses": "step_responses", "_step_rows": "step_rows_total"}) as parts:
        n_p = max(3, args.n // 2)   # (the wrappers add a little)
        t0 = time.perf_counter()
        for _ in range(n_p):
            run()
        total = (time.perf_counter() - t0) / n_p
    out["after_parts_ms"] = {k: 1000 * v / n_p for k, v in parts.acc.items()} | {"total": 1000 * total}
    before = load_before(args.before) if args.before else None
    if before is not None:
        out["before_commit"] = args.before
        wall, cpu = time_impl(before.check, run, max(3, args.n // 4))
        out["before_ms"] = stats_ms(wall)
        out["before_cpu_ms"] = stats_ms(cpu)
        rep_before = report["r"]
        with Parts(before, {"CheckGrid.of": "family_on_grid", "closed_loop_poles_max_real": "closed_loop_poles",
                            "step_response": "step_responses", "_step_rows": "step_rows_total"}) as parts, \
                using(before.check):
            t0 = time.perf_counter()
            run()
            total = time.perf_counter() - t0
        out["before_parts_ms"] = {k: 1000 * v for k, v in parts.acc.items()} | {"total": 1000 * total}
        out["speedup_median"] = out["before_ms"]["median"] / out["after_ms"]["median"]
        curves_equal = sorted(rep_before.curves) == sorted(rep_after.curves) and all(
            np.array_equal(rep_before.curves[k], rep_after.curves[k], equal_nan=True) for k in rep_after.curves)
        out["same_results"] = {"design_check_json_identical": rep_before.to_json() == rep_after.to_json(),
                               "per_frequency_identical": bool(rep_before.per_frequency.equals(rep_after.per_frequency)),
                               "curves_identical": bool(curves_equal)}
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1"}
    cold = subprocess.run([sys.executable, "-c", COLD], check=True, capture_output=True, text=True, env=env)
    imp, first, second = (float(v) for v in cold.stdout.split())
    out["fresh_process_ms"] = {"imports_and_problem": imp, "first_check": first, "second_check": second}
    t0 = time.perf_counter()
    cli = subprocess.run([sys.executable, "-m", "workbench.pipelines", "--store", str(store.root), "design", "check",
                          "--json"], capture_output=True, text=True, env=env)
    out["cli_design_check_json_s"] = {"wall": time.perf_counter() - t0, "exit_code": cli.returncode,
                                      "same_json_as_in_process": json.loads(cli.stdout) == rep_after.to_dict()}
    out["grid"] = {"n_plants": rep_after.n_plants, "n_omega": rep_after.n_omega, "passed": rep_after.passed}
    out["goal_ms"] = 300.0
    out["machine"]["loadavg_at_end"] = os.getloadavg()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(out, indent=2) + "\n")
    return out


if __name__ == "__main__":
    print(json.dumps(main(), indent=2))
