"""`workbench run` (the default, the seed paper's campaign) from an empty store, then again.

Measures, each as a subprocess of the installed ``workbench`` command, in one run of this script:

* the bare CLI start (``workbench --version``, median of several),
* the first run from an empty store (every stage computed) with each stage's share: the median
  of ``--first-repeats`` (3) first runs, each on a new store, each preceded by a fixed pure-Python
  loop whose time shows the speed the machine gave then (it varies by tens of percent here),
* the cached rerun (every stage a cache hit; goal under 1 s and under 3x the bare CLI start),
  median of several,
* a run with one design parameter changed (only design, validate and report recomputed).

``--cold`` points numba at an empty cache folder (``NUMBA_CACHE_DIR``) so that the first run also
pays every compilation, as on a fresh clone; without it the cache next to the sources is used.
``--campaign short`` measures the CI campaign instead. The machine's load average is recorded
before every measurement. Writes ``benchmarks/results/pipeline_run[_cold][_short].json``.

``--cached-only STORE`` measures only the bare CLI start and the cached rerun on a store that
already holds the campaign (populated earlier with ``workbench run``; the script checks that every
stage is a cache hit), so the measurement needs no fresh first run. Writes
``pipeline_run_cached[_short].json``.

``--against REV`` also times the cached rerun of an older commit in the same run: it checks ``REV``
out as a temporary ``git worktree`` (outside the repository), installs it into a venv of its own
(``--system-site-packages``, editable in strict mode), populates a store with that commit's own CLI,
then times the cached rerun of the old and the new commit interleaved (old, new, old, new, ...),
``--repeats`` each, and records both medians, their ratio and the load before every run. ``--work
DIR`` keeps the worktree, venv and store there (reused when present) instead of a temporary folder.
Writes ``pipeline_run_against_<REV>[_short].json``.

Run: ``python benchmarks/pipeline_run.py [--cold] [--campaign short] [--cached-only STORE]
[--against REV [--work DIR]]``.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from _calibration import calibration_loop_s  # benchmarks/_calibration.py (this script's folder)

RESULTS = Path(__file__).parent / "results"
REPO = Path(__file__).resolve().parents[1]


def workbench_command() -> list[str]:
    exe = Path(sys.executable).with_name("workbench")
    return [str(exe)] if exe.exists() else [sys.executable, "-m", "workbench.pipelines"]


def timed(args: list[str], env: dict[str, str]) -> tuple[float, float, str]:
    """(wall s, 1-min load average before, stdout) of one subprocess."""
    load = os.getloadavg()[0]
    t0 = time.perf_counter()
    out = subprocess.run(args, env=env, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if out.returncode != 0:
        raise SystemExit(f"{' '.join(args)} failed ({out.returncode}):\n{out.stderr[-3000:]}")
    return wall, load, out.stdout


def machine() -> dict:
    return {"python": platform.python_version(), "machine": platform.machine(), "cpus": os.cpu_count()}


def _write(name: str, result: dict) -> None:
    RESULTS.mkdir(exist_ok=True)
    (RESULTS / f"{name}.json").write_text(json.dumps(result, indent=2) + "\n")
    print(json.dumps(result, indent=2))


def _cached(wb: list[str], campaign: list[str], env: dict[str, str]) -> tuple[float, float]:
    """(wall s, load) of one ``workbench run`` that must be all cache hits."""
    wall, load, out = timed([*wb, "-q", "run", *campaign, "--json"], env)
    computed = json.loads(out)["computed"]
    if computed:
        raise SystemExit(f"{' '.join(wb)} run: {computed} stage(s) computed; the store is not populated "
                         "for this code (run `workbench run` on it first)")
    return wall, load


def cached_only(args: argparse.Namespace, store: Path) -> dict:
    """The bare CLI start and the cached rerun on an already populated ``store``."""
    wb = workbench_command()
    env = {**os.environ, "WORKBENCH_STORE": str(store), "COLUMNS": "200"}
    campaign = [args.campaign] if args.campaign else []
    _cached(wb, campaign, env)  # warm-up (page cache), and the check that every stage is a hit
    version = [timed([*wb, "--version"], env)[:2] for _ in range(args.repeats)]
    cached = [_cached(wb, campaign, env) for _ in range(args.repeats)]
    version_s = statistics.median(v[0] for v in version)
    cached_s = statistics.median(c[0] for c in cached)
    return {
        "what": f"workbench run {args.campaign or 'paper (default)'}: cached reruns on a populated store "
                "against the bare CLI start (workbench --version); subprocess wall time of the installed command",
        "machine": machine(),
        "cli_start_s": {"median": version_s, "all": [v[0] for v in version], "load_avg_1min": [v[1] for v in version]},
        "cached_run_s": {"median": cached_s, "all": [c[0] for c in cached], "load_avg_1min": [c[1] for c in cached]},
        "cached_over_cli_start": cached_s / version_s,
        "goals": {"cached_run_s": 1.0, "cached_over_cli_start": 3.0},
    }


def _git(*argv: str) -> str:
    return subprocess.run(["git", "-C", str(REPO), *argv], capture_output=True, text=True, check=True).stdout.strip()


def prepare_old(rev: str, work: Path) -> tuple[list[str], str]:
    """A worktree of ``rev`` under ``work`` with its own venv (reused when present): its command."""
    full = _git("rev-parse", "--verify", f"{rev}^{{commit}}")
    tree = work / "tree"
    if not tree.exists():
        _git("worktree", "add", "--detach", str(tree), full)
    venv = work / "venv"
    exe = venv / "bin" / "workbench"
    if not exe.exists():
        subprocess.run([sys.executable, "-m", "venv", "--system-site-packages", str(venv)], check=True)
        subprocess.run([str(venv / "bin" / "python"), "-m", "pip", "install", "-q", "--no-deps", "-e", str(tree),
                        "--config-settings", "editable_mode=strict"], check=True, cwd=tree)
    return [str(exe)], full


def against(args: argparse.Namespace, new_store: Path | None, work: Path) -> dict:
    """Cached reruns of ``args.against`` and of this commit, interleaved, each on its own store."""
    old_wb, old_rev = prepare_old(args.against, work)
    new_wb = workbench_command()
    campaign = [args.campaign] if args.campaign else []
    base = {k: v for k, v in os.environ.items() if k not in ("VIRTUAL_ENV", "PYTHONPATH")}
    old_env = {**base, "WORKBENCH_STORE": str(work / "store"), "COLUMNS": "200"}
    new_env = {**base, "WORKBENCH_STORE": str(new_store or work / "store-new"), "COLUMNS": "200"}
    populate = {}
    for label, wb, env in (("old", old_wb, old_env), ("new", new_wb, new_env)):
        wall, load, out = timed([*wb, "-q", "run", *campaign, "--json"], env)  # a hit when already populated
        populate[label] = {"wall_s": wall, "load_avg_1min": load, "computed": json.loads(out)["computed"]}
    old, new = [], []
    for _ in range(args.repeats):
        old.append(_cached(old_wb, campaign, old_env))
        new.append(_cached(new_wb, campaign, new_env))
    old_s = statistics.median(o[0] for o in old)
    new_s = statistics.median(n[0] for n in new)
    return {
        "what": f"cached workbench run {args.campaign or 'paper (default)'} of {old_rev[:7]} and of this commit, "
                "interleaved (old, new, ...) in one run, each on a store populated by its own CLI",
        "machine": machine(),
        "old_commit": old_rev,
        "new_commit": _git("rev-parse", "HEAD"),
        "new_tree_dirty": bool(_git("status", "--porcelain", "--untracked-files=no")),
        "populate": populate,
        "old_cached_run_s": {"median": old_s, "all": [o[0] for o in old], "load_avg_1min": [o[1] for o in old]},
        "new_cached_run_s": {"median": new_s, "all": [n[0] for n in new], "load_avg_1min": [n[1] for n in new]},
        "new_over_old": new_s / old_s,
        "goal": "new_over_old <= 1 (no slower than before)",
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cold", action="store_true", help="empty numba cache: the first run compiles")
    ap.add_argument("--campaign", default=None, help="campaign name or TOML (default: the paper's)")
    ap.add_argument("--repeats", type=int, default=5, help="repeats of the cached rerun and --version")
    ap.add_argument("--first-repeats", type=int, default=3,
                    help="first runs, each from an empty store (and cache, with --cold); the median is reported")
    ap.add_argument("--cached-only", type=Path, default=None, metavar="STORE",
                    help="only the cached rerun and --version, on this already populated store")
    ap.add_argument("--against", default=None, metavar="REV",
                    help="also time the cached rerun of this older commit, interleaved with this one")
    ap.add_argument("--work", type=Path, default=None, metavar="DIR",
                    help="folder for --against's worktree, venv and store (kept and reused; default a temp folder)")
    args = ap.parse_args()
    suffix = f"_{args.campaign}" if args.campaign else ""
    if args.cached_only is not None and not args.cached_only.is_dir():
        raise SystemExit(f"--cached-only: no store at {args.cached_only}")
    if args.cached_only is not None:
        _write(f"pipeline_run_cached{suffix}", cached_only(args, args.cached_only))
    if args.against is not None:
        work = args.work or Path(tempfile.mkdtemp(prefix="wb-against-"))
        try:
            result = against(args, args.cached_only, work)
            name = args.against.replace("/", "_")
            _write(f"pipeline_run_against_{name}{suffix}", result)
        finally:
            if args.work is None:
                subprocess.run(["git", "-C", str(REPO), "worktree", "remove", "--force", str(work / "tree")],
                               capture_output=True)
                shutil.rmtree(work, ignore_errors=True)
    if args.cached_only is not None or args.against is not None:
        return

    tmp = Path(tempfile.mkdtemp(prefix="wb-bench-"))
    wb = workbench_command()
    env = {**os.environ, "WORKBENCH_STORE": str(tmp / "store"), "COLUMNS": "200"}
    if args.cold:
        env["NUMBA_CACHE_DIR"] = str(tmp / "numba-cache")
    campaign = [args.campaign] if args.campaign else []
    try:
        version = [timed([*wb, "--version"], env) for _ in range(args.repeats)]
        firsts = []   # (wall s, load, stdout, calibration s) of each first run, each from an empty store
        for i in range(args.first_repeats):
            run_env = {**env, "WORKBENCH_STORE": str(tmp / f"store-{i}")}
            if args.cold:
                run_env["NUMBA_CACHE_DIR"] = str(tmp / f"numba-cache-{i}")
            cal = calibration_loop_s()
            firsts.append((*timed([*wb, "-q", "run", *campaign, "--json"], run_env), cal))
        env["WORKBENCH_STORE"] = str(tmp / "store-0")
        if args.cold:
            env["NUMBA_CACHE_DIR"] = str(tmp / "numba-cache-0")
        order = sorted(range(len(firsts)), key=lambda i: firsts[i][0])
        median_i = order[len(order) // 2]
        first_s, first_load, first_out, _ = firsts[median_i]
        first = json.loads(first_out)
        cached = [timed([*wb, "-q", "run", *campaign, "--json"], env) for _ in range(args.repeats)]
        second = json.loads(cached[-1][2])
        camp = tmp / "seed1.toml"
        base = 'name = "seed1"\n[design]\nseed = 1\n'
        if args.campaign == "short":
            base = ('name = "seed1"\n[acquire.prbs]\nn_bits = 7\n[validate]\nscenarios = "short"\n'
                    'baselines = ["pid75"]\n[design]\nseed = 1\n')
        camp.write_text(base)
        changed_s, changed_load, changed_out = timed([*wb, "-q", "run", str(camp), "--json"], env)
        changed = json.loads(changed_out)
        version_s = statistics.median(v[0] for v in version)
        cached_s = statistics.median(c[0] for c in cached)
        stage_s = first["timings_s"]
        result = {
            "what": f"workbench run {args.campaign or 'paper (default)'}: first run from an empty store, cached "
                    "reruns, one design parameter changed; subprocess wall time of the installed command",
            "numba_cache": "empty (cold: every kernel compiles in the first run)" if args.cold else "warm",
            "machine": machine(),
            "cli_start_s": {"median": version_s, "all": [v[0] for v in version],
                            "load_avg_1min": [v[1] for v in version]},
            "first_run_s": first_s,
            "first_run_note": (f"median of {len(firsts)} first runs, each from an empty store"
                               + (" and an empty numba cache" if args.cold else "")
                               + "; its stage times below"),
            "first_runs_s": [f[0] for f in firsts],
            "first_runs_load_avg_1min": [f[1] for f in firsts],
            "first_runs_calibration_loop_s": [f[3] for f in firsts],
            "first_run_load_avg_1min": first_load,
            "first_run_stage_s": stage_s,
            "first_run_stage_share": {k: v / sum(stage_s.values()) for k, v in stage_s.items()},
            "first_run_computed": first["computed"],
            "cached_run_s": {"median": cached_s, "all": [c[0] for c in cached],
                             "load_avg_1min": [c[1] for c in cached]},
            "cached_run_computed": second["computed"],
            "cached_over_cli_start": cached_s / version_s,
            "goals": {"cached_run_s": 1.0, "cached_over_cli_start": 3.0, "first_run_s": 60.0 if args.cold else 30.0},
            "one_design_param_changed_s": changed_s,
            "one_design_param_changed_load_avg_1min": changed_load,
            "one_design_param_changed_computed": [r["stage"] for r in changed["results"] if not r["cached"]],
        }
        _write("pipeline_run" + ("_cold" if args.cold else "") + suffix, result)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
