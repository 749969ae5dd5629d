"""The sweep stage on real Dask clusters: a LocalCluster, and a `dask scheduler` with two `dask worker`
processes on 127.0.0.1. Same results bit for bit whatever the cluster, the chunking, a killed worker
or an interrupted sweep."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time

import pandas as pd
import pytest

from workbench.datasets import Store
from workbench.pipelines.config.sweep import sweep_from_mapping
from workbench.pipelines.stages import STAGE_PREFIXES
from workbench.pipelines.stages.sweep import CACHE_DIR, ChunkStats, ClusterOptions, load_runs, sweep

pytestmark = pytest.mark.filterwarnings("ignore::DeprecationWarning", "ignore::ResourceWarning")

#: a small-step scenario (no saturation: overshoot, settling, sse and the envelope are all judged)
SWEEP = {
    "name": "t", "samples": 200, "sampler": "sobol", "seed": 7, "controllers": ["paper", "pid75"],
    "scenario": [{"name": "small", "stiffness_n_per_m": 50e3, "preload_n": 5000.0, "levels_n": [5300.0],
                  "step_duration_s": 2.0, "lead_s": 0.2, "kind": "small_steps", "envelope_check": True}],
    "spec": {"source": "paper"},
    "params": {"stiffness_n_per_m": {"dist": "uniform", "low": 20e3, "high": 90e3},
               "moving_mass_kg": {"dist": "normal", "mean": 10.0, "std": 1.5},
               "internal_leakage_m3_per_s_pa": {"dist": "lognormal", "median": 3.2e-12, "sigma": 0.5},
               "compute_delay_samples": {"dist": "choice", "values": [0, 1]}},
}


def _def(**changes):
    return sweep_from_mapping({**SWEEP, **changes})


def _store(path):
    return Store(path, stage_prefixes=STAGE_PREFIXES)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class _Cluster:
    """`dask scheduler` + `dask worker` x n as real subprocesses on 127.0.0.1."""

    def __init__(self, n_workers: int = 2):
        port = _free_port()
        self.address = f"tcp://127.0.0.1:{port}"
        env = {**os.environ, "OPENBLAS_NUM_THREADS": "1"}
        dask = [sys.executable, "-m", "dask"]
        self.scheduler = subprocess.Popen([*dask, "scheduler", "--host", "127.0.0.1", "--port", str(port),
                                           "--no-dashboard"], env=env, stdout=subprocess.DEVNULL,
                                          stderr=subprocess.DEVNULL)
        self.workers = [subprocess.Popen([*dask, "worker", self.address, "--nthreads", "1", "--no-nanny",
                                          "--host", "127.0.0.1", "--no-dashboard"], env=env,
                                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
                        for _ in range(n_workers)]
        from distributed import Client

        with Client(self.address, timeout="120s") as c:
            c.wait_for_workers(n_workers, timeout=300)

    def close(self):
        for p in [*self.workers, self.scheduler]:
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        for p in [*self.workers, self.scheduler]:
            try:
                p.wait(timeout=30)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait()


@pytest.fixture(scope="module")
def cluster():
    c = _Cluster(2)
    yield c
    c.close()


@pytest.fixture(scope="module")
def reference(tmp_path_factory):
    """The 200-sample sweep on a LocalCluster of 2 worker processes."""
    store = _store(tmp_path_factory.mktemp("local"))
    res = sweep(store, _def(), ClusterOptions(n_workers=2, chunk_size=25))
    version = store.load(res.id)
    return res, version, load_runs(version)


def _same(a: pd.DataFrame, b: pd.DataFrame) -> None:
    pd.testing.assert_frame_equal(a.reset_index(drop=True), b.reset_index(drop=True), check_exact=True)


def test_local_cluster_200_samples(reference):
    res, version, runs = reference
    assert res.status == "complete" and version.stage == "sweep" and res.id.startswith("swp")
    assert len(runs) == 200 * 2
    assert [n for n in version.tables if n.startswith("runs-")] == [f"runs-{i:05d}" for i in range(8)]
    # every sample's parameters in its rows, inside the distributions
    assert runs["stiffness_n_per_m"].between(20e3, 90e3).all() and runs["sample"].nunique() == 200
    assert set(runs["compute_delay_samples"]) == {0, 1}
    rates = version.tables["pass_rates"]
    assert set(rates["controller"]) == {"paper", "pid75"}
    assert set(rates["spec"]) == {"overshoot", "settling", "sse", "envelope", "safety", "all"}
    allr = rates[rates["spec"] == "all"].set_index("controller")
    for c in ("paper", "pid75"):
        g = runs[runs["controller"] == c]
        assert allr.loc[c, "passed"] == int(g["passed"].sum())
        assert allr.loc[c, "ci_low"] <= allr.loc[c, "pass_rate"] <= allr.loc[c, "ci_high"]
    assert runs["envelope_excess_worst_n"].notna().any()  # the envelope was judged
    assert not version.tables["worst_runs"].empty and not version.tables["sensitivity"].empty
    # the parts open with pandas as one dataset
    parts = sorted(p for n, p in version.files.items() if n.startswith("runs-"))
    assert len(pd.read_parquet(parts[0])) == 25 * 2


def test_a_second_run_is_a_stage_cache_hit(reference, tmp_path):
    res, version, _ = reference
    store = Store(version.files["manifest.json"].parents[2], stage_prefixes=STAGE_PREFIXES)
    again = sweep(store, _def(), ClusterOptions(n_workers=1))
    assert again.cached and again.id == res.id


def test_scheduler_and_two_worker_processes_give_identical_results(reference, cluster, tmp_path):
    store = _store(tmp_path)
    res = sweep(store, _def(), ClusterOptions(scheduler=cluster.address, chunk_size=40))  # other chunking too
    _same(load_runs(store.load(res.id)), reference[2])
    _same(store.load(res.id).tables["pass_rates"], reference[1].tables["pass_rates"])


def test_chunk_size_and_worker_count_do_not_change_the_results(reference, tmp_path):
    store = _store(tmp_path)
    res = sweep(store, _def(samples=30), ClusterOptions(n_workers=1, chunk_size=7))
    _same(load_runs(store.load(res.id)), reference[2][reference[2]["sample"] < 30])


def test_a_killed_worker_costs_only_a_retry(reference, tmp_path):
    c = _Cluster(2)
    killed = []
    try:
        def progress(done, total):
            if done and not killed:
                c.workers[0].kill()  # SIGKILL: its chunks in flight are lost; Dask reruns them
                killed.append(done)

        import contextlib

        @contextlib.contextmanager
        def factory(_d):
            yield progress

        store = _store(tmp_path)
        # the first 60 samples of the reference (the Sobol points and the seeds do not depend on the count)
        res = sweep(store, _def(samples=60), ClusterOptions(scheduler=c.address, chunk_size=6),
                    progress_factory=factory)
        assert killed and killed[0] < 120
        assert c.workers[0].wait(timeout=30) == -signal.SIGKILL
        _same(load_runs(store.load(res.id)), reference[2][reference[2]["sample"] < 60])
    finally:
        c.close()


def test_an_interrupted_sweep_recomputes_only_the_missing_chunks(reference, cluster, tmp_path):
    import contextlib

    store = _store(tmp_path)
    calls = []

    @contextlib.contextmanager
    def interrupting(_d):
        def cb(done, total):
            calls.append(done)
            if done >= 40:  # two chunks of 10 samples x 2 controllers are in the chunk cache
                raise KeyboardInterrupt

        yield cb

    sw = _def(samples=60)
    with pytest.raises(KeyboardInterrupt):
        sweep(store, sw, ClusterOptions(scheduler=cluster.address, chunk_size=10), progress_factory=interrupting)
    assert store.catalog("sweep").empty  # nothing published
    kept = len(list((store.root / CACHE_DIR).glob("*.parquet")))
    assert 2 <= kept < 6
    stats = ChunkStats()
    res = sweep(store, sw, ClusterOptions(scheduler=cluster.address, chunk_size=10), stats=stats)
    assert stats.cached == kept and stats.computed == 6 - kept
    _same(load_runs(store.load(res.id)), reference[2][reference[2]["sample"] < 60])


def test_cli_sweep_json(cluster, tmp_path):
    import json

    from typer.testing import CliRunner

    from workbench.pipelines.cli.app import app

    path = tmp_path / "s.toml"
    path.write_text(
        'name = "cli"\nsamples = 6\ncontrollers = ["pid30"]\n[[scenario]]\nname = "s"\nstiffness_n_per_m = 5e4\n'
        'preload_n = 5000.0\nlevels_n = [5300.0]\nstep_duration_s = 2.0\nlead_s = 0.2\n'
        '[params.air_fraction]\ndist = "uniform"\nlow = 0.001\nhigh = 0.02\n', encoding="utf-8")
    t0 = time.time()
    out = CliRunner().invoke(app, ["--store", str(tmp_path / "store"), "sweep", str(path), "--samples", "4",
                                   "--scheduler", cluster.address, "--chunk", "3", "--json"])
    assert out.exit_code == 0, out.output
    doc = json.loads(out.stdout)
    assert doc["id"].startswith("swp") and time.time() > t0
    allr = [r for r in doc["pass_rates"] if r["spec"] == "all"]
    assert allr[0]["runs"] == 4 and allr[0]["controller"] == "pid30"
    bad = CliRunner().invoke(app, ["--store", str(tmp_path / "store"), "sweep", str(tmp_path / "nope.toml")])
    assert bad.exit_code == 1


def test_a_local_cluster_sweep_keeps_dask_quiet(tmp_path):
    """The local cluster's scheduler runs in the CLI's process: its INFO chatter (connections,
    workers) stays off stderr, which keeps the progress and the result readable."""
    import os
    import sys

    path = tmp_path / "s.toml"
    path.write_text(
        'name = "quiet"\nsamples = 2\ncontrollers = ["pid30"]\n[[scenario]]\nname = "s"\nstiffness_n_per_m = 5e4\n'
        'preload_n = 5000.0\nlevels_n = [5300.0]\nstep_duration_s = 1.0\nlead_s = 0.2\n'
        '[params.air_fraction]\ndist = "uniform"\nlow = 0.001\nhigh = 0.02\n', encoding="utf-8")
    out = subprocess.run([sys.executable, "-m", "workbench.pipelines", "--store", str(tmp_path / "store"), "sweep",
                          str(path), "--workers", "1", "--json"], capture_output=True, text=True,
                         env={**os.environ, "COLUMNS": "200"}, timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    assert "INFO" not in out.stderr and "Receive client connection" not in out.stderr, out.stderr[-2000:]
