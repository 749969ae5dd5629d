"""The sweep stage: Monte-Carlo validation of controllers over a sample of rig physics, on Dask.

A :class:`~workbench.pipelines.config.sweep.SweepDef` gives the controllers, scenarios and the
distributions of the rig's parameters. The client draws every sample (parameters and a noise seed
per sample), cuts the samples into chunks and submits one task per chunk to Dask distributed: a
``LocalCluster`` (one single-threaded worker process per core by default) or the cluster of a
given scheduler address. A task is the pure function :func:`run_chunk` — the chunk's samples in,
one metrics row per (sample, scenario, controller) out — which runs all of the chunk's closed
loops in one :func:`workbench.rig.run_closed_loop_batch` call. Dask does the scheduling, the
retries of a failed task and the recomputation of the tasks of a lost worker; nothing here queues
or retries by hand.

Each chunk is content-addressed: its key is the sha256 of its samples, everything the runs share
(controllers, scenarios, judging spec, rig defaults) and the stage's code version. A finished
chunk is written by the client (workers only return data) to ``<store>/cache/sweep-chunks/<key>.parquet``,
so a sweep that was killed recomputes only the chunks that are missing. When all are there, the
parts become one ``sweep`` version: ``runs-NNNNN.parquet`` (the partitioned dataset, one part per
chunk in sample order, every sample's parameters in each row; ``pandas.read_parquet`` or
``dask.dataframe.read_parquet`` of the part paths opens it) and the statistics tables
``pass_rates``, ``worst_runs`` and ``sensitivity`` (:mod:`workbench.pipelines.analysis.robustness`).
Results depend on neither the number of workers nor the chunk size (seeds are per sample).
"""

from __future__ import annotations

import contextlib
import dataclasses
import fcntl
import hashlib
import json
import logging
import os
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from workbench.pipelines.config.scenarios import Scenario
from workbench.pipelines.config.sweep import BASELINE_CONTROLLERS, EXTRA_QUANTITIES, SweepDef, quantity_info
from workbench.pipelines.errors import PipelineError
from workbench.pipelines.stages.engine import Artefacts, Stage, StageResult, execute, no_progress

if TYPE_CHECKING:
    import pandas as pd

    from workbench.datasets import Store
    from workbench.rig import ControllerStateSpace

log = logging.getLogger(__name__)

STAGE = "sweep"
STAGE_DEF = Stage(STAGE, __name__)
DEFAULT_CHUNK = 25
#: Dask retries of a chunk whose task raised (a lost worker's tasks are recomputed by Dask anyway).
CHUNK_RETRIES = 2
CACHE_DIR = Path("cache") / "sweep-chunks"
#: Held (shared) by every running sweep; ``workbench gc`` cleans the chunk cache only when it can
#: take it exclusively (no sweep is writing chunks).
CACHE_LOCK = ".in-use.lock"


@dataclass(frozen=True)
class Judge:
    """What every run is judged against (the resolved spec)."""

    overshoot_max: float
    sse_max: float
    settle_s: float
    #: unit step responses of Tl and Tu per scenario name (scenarios with ``envelope_check``)
    envelopes: tuple[tuple[str, np.ndarray, np.ndarray], ...] = ()
    source: str = ""


@dataclass(frozen=True)
class SweepCommon:
    """Everything the chunks of one sweep share (shipped to the workers with each task)."""

    base_params: dict[str, float]
    controllers: tuple[tuple[str, ControllerStateSpace], ...]
    scenarios: tuple[Scenario, ...]
    judge: Judge
    param_names: tuple[str, ...]

    def digest(self) -> str:
        return hashlib.sha256(_canonical(self).encode()).hexdigest()


def _plain(obj: Any) -> Any:
    if dataclasses.is_dataclass(obj) and not isinstance(obj, type):
        return {f.name: _plain(getattr(obj, f.name)) for f in dataclasses.fields(obj)}
    if isinstance(obj, np.ndarray):
        return {"dtype": str(obj.dtype), "shape": list(obj.shape), "data": obj.ravel().tolist()}
    if isinstance(obj, dict):
        return {str(k): _plain(v) for k, v in obj.items()}
    if isinstance(obj, tuple | list):
        return [_plain(v) for v in obj]
    if isinstance(obj, np.generic):
        return obj.item()
    return obj


def _canonical(obj: Any) -> str:
    # floats as repr (exact round trip): equal inputs give equal text, different inputs differ
    return json.dumps(_plain(obj), sort_keys=True, separators=(",", ":"), allow_nan=True)


def chunk_key(common_digest: str, code_version: str, samples: pd.DataFrame) -> str:
    """The content address of a chunk: its samples, the shared inputs and the code version."""
    rows = {c: samples[c].tolist() for c in samples.columns}
    text = _canonical({"code_version": code_version, "common": common_digest, "samples": rows})
    return hashlib.sha256(text.encode()).hexdigest()


# --- the task ---------------------------------------------------------------------------------

def run_chunk(common: SweepCommon, samples: pd.DataFrame) -> pd.DataFrame:
    """The runs of one chunk: one row per (sample, scenario, controller), in that order.

    Pure: the result is a function of the arguments only (each sample's noise seed is in
    ``samples``). Runs single-threaded (Dask gives each worker thread one chunk).
    """
    import numba
    import pandas as pd

    from workbench.pipelines.analysis.metrics import Limits
    from workbench.pipelines.analysis.robustness import infeasible_row, run_row
    from workbench.pipelines.stages.validate import scenario_limits
    from workbench.rig import (
        LoopCase,
        RigError,
        RigParamError,
        RigParams,
        SimulatedRig,
        run_closed_loop_batch,
    )

    numba.set_num_threads(1)
    base = RigParams.from_dict(common.base_params)
    fields = [n for n in common.param_names if n not in EXTRA_QUANTITIES]
    envelopes = {name: (yl, yu) for name, yl, yu in common.judge.envelopes}
    cases: list[LoopCase] = []
    infeasible: list[dict[str, Any]] = []
    meta: list[tuple[dict[str, Any], Scenario, str, Any]] = []
    for row in samples.to_dict(orient="records"):
        over = {f: float(row[f]) for f in fields}
        # a sampled rig may be light and sticky enough that RK4 at the default step is unstable on
        # its stiction mode: integrate it with a shorter step (same physics; dt_s is in the row)
        params = dataclasses.replace(base, **over).with_stable_step()
        delay = int(row.get("compute_delay_samples", 0))
        for sc in common.scenarios:
            rig_params = params if "stiffness_n_per_m" in over else dataclasses.replace(
                params, stiffness_n_per_m=sc.stiffness_n_per_m)
            r, steps = sc.setpoint(rig_params.ts_s)
            base_row = {"sample": int(row["sample"]), "seed": int(row["seed"]),
                        **{n: row[n] for n in common.param_names},
                        "stiffness_n_per_m": rig_params.stiffness_n_per_m, "compute_delay_samples": delay,
                        "dt_s": rig_params.dt_s,
                        "scenario": sc.name}
            try:  # can this rig hold the scenario's preload at all (a steady state inside the stroke)?
                SimulatedRig(rig_params, noise=False).start(sc.preload_n)
            except (RigError, RigParamError) as exc:  # no: no run is possible
                infeasible.extend({**base_row, "controller": name, **infeasible_row(len(steps), str(exc))}
                                  for name, _ in common.controllers)
                continue
            transit = [_transit(rig_params, a, b, sc.step_duration_s) for _, a, b in steps]
            limits = Limits(duty_min=rig_params.duty_min, duty_max=rig_params.duty_max,
                            relief_pressure_pa=rig_params.relief_pressure_pa, stroke_m=rig_params.stroke_m,
                            overshoot_max=common.judge.overshoot_max, sse_max=common.judge.sse_max)
            for name, ss in common.controllers:
                cases.append(LoopCase(params=rig_params, controller=ss, setpoint_n=r, preload_n=sc.preload_n,
                                      seed=int(row["seed"]), noise=sc.noise, compute_delay_samples=delay,
                                      limits=scenario_limits(sc, rig_params)))
                meta.append(({**base_row, "controller": name}, sc, name, (steps, transit, limits)))
    recs = run_closed_loop_batch(cases)
    out = list(infeasible)
    for rec, (base_row, sc, _name, (steps, transit, limits)) in zip(recs, meta, strict=True):
        env = envelopes.get(sc.name)
        env_fn = None if env is None else _prefix_envelope(env[0], env[1])
        out.append({**base_row, **run_row(rec, steps, ts_s=base.ts_s, limits=limits, settle_s=common.judge.settle_s,
                                          min_transit_s=transit, envelope_check=sc.envelope_check,
                                          envelope=env_fn)})
    order = {name: i for i, (name, _) in enumerate(common.controllers)}
    scen = {sc.name: i for i, sc in enumerate(common.scenarios)}
    out.sort(key=lambda r: (r["sample"], scen[r["scenario"]], order[r["controller"]]))
    return pd.DataFrame(out)


def _transit(params: Any, r_from_n: float, r_to_n: float, window_s: float) -> float:
    """The fastest transit of a step (``min_transit_time_s``), searched only as far as the step
    lasts (a longer one makes the step slew-limited whatever its length); ``inf`` when the rig
    cannot even rest at the step's start (beyond the stroke, no steady state)."""
    from workbench.pipelines.stages.validate import min_transit_time_s
    from workbench.rig import RigError, RigParamError

    try:
        return min_transit_time_s(params, r_from_n, r_to_n, window_s)
    except (RigError, RigParamError):
        return float("inf")


def _prefix_envelope(yl: np.ndarray, yu: np.ndarray) -> Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]:
    def envelope(t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        n = len(t_s)
        if n > len(yl):
            raise PipelineError(f"envelope of {len(yl)} samples asked for {n}")
        return yl[:n], yu[:n]

    return envelope


# --- resolving the sweep ------------------------------------------------------------------------

def _controllers(store: Store, sweep: SweepDef, ts_s: float, duty: tuple[float, float]):
    from workbench.pipelines.stages.validate import controller_factories, controller_from_dict
    from workbench.rig import ControllerStateSpace

    out: list[tuple[str, ControllerStateSpace]] = []
    designs: list[tuple[str, Any]] = []
    refs = sweep.design_refs
    for ref in refs:
        design_id = store.resolve(ref)
        info = store.show(design_id)
        if info["stage"] != "design" or "controller.json" not in {a["name"] for a in info["artefacts"]}:
            raise PipelineError(f"controller {ref!r} is {design_id}, a {info['stage']} version; a sweep's "
                                f"controllers are design versions or one of {', '.join(BASELINE_CONTROLLERS)}")
        designs.append((design_id, store.load(design_id)))
    baselines = tuple(c for c in sweep.controllers if c in BASELINE_CONTROLLERS)
    factories = controller_factories(None, baselines, ts_s, duty)
    for c in sweep.controllers:
        if c in BASELINE_CONTROLLERS:
            ctrl = factories[c]()
            name = c
        else:
            design_id, version = designs[refs.index(c)]
            ctrl = controller_from_dict(version.json["controller"], duty_limits=duty)
            name = "qft" if len(refs) == 1 else design_id
        out.append((name, ControllerStateSpace.from_mapping(ctrl.to_state_space())))
    return tuple(out), designs


def _judge(sweep: SweepDef, designs, ts_s: float) -> Judge:
    from workbench.design import Spec
    from workbench.design.paper import paper_spec
    from workbench.pipelines.analysis.metrics import DEFAULT_SETTLE_S, envelope_responses

    src = sweep.spec.source
    if src == "design":
        if not designs:
            raise PipelineError("spec.source = 'design' needs a design controller; give spec.source = 'paper' "
                                "or a spec TOML")
        spec = Spec.from_dict(designs[0][1].json["spec"])
        where = f"design {designs[0][0]}"
    elif src == "paper":
        spec, where = paper_spec(ts_s), "paper"
    else:
        if not Path(src).is_file():
            raise PipelineError(f"spec.source: no such file {src!r}")
        spec, where = Spec.from_toml(Path(src)), src
    tr = spec.tracking
    overshoot = sweep.spec.overshoot_max or (tr.overshoot_max if tr and tr.overshoot_max else 0.10)
    sse = sweep.spec.steady_state_error_max or (tr.steady_state_error_max if tr and tr.steady_state_error_max
                                                else 0.01)
    settle = sweep.spec.settling_time_s or (tr.settling_time_s if tr and tr.settling_time_s else DEFAULT_SETTLE_S)
    envelopes = []
    if tr is not None:
        for sc in sweep.scenarios:
            if sc.envelope_check:
                n = int(round(sc.step_duration_s / ts_s)) + 1
                yl, yu = envelope_responses(tr.tl(), tr.tu(), np.arange(n) * ts_s)
                envelopes.append((sc.name, yl, yu))
    return Judge(overshoot_max=float(overshoot), sse_max=float(sse), settle_s=float(settle),
                 envelopes=tuple(envelopes), source=where)


# --- the cluster --------------------------------------------------------------------------------

@dataclass(frozen=True)
class ClusterOptions:
    """Where the chunks run: a ``LocalCluster`` of ``n_workers`` processes (default one per core)
    or the cluster of ``scheduler`` (``tcp://HOST:PORT``)."""

    scheduler: str | None = None
    n_workers: int | None = None
    chunk_size: int = DEFAULT_CHUNK

    def __post_init__(self) -> None:
        if not isinstance(self.chunk_size, int) or self.chunk_size < 1:
            raise PipelineError(f"chunk size must be an integer >= 1, got {self.chunk_size!r}")
        if self.n_workers is not None and (not isinstance(self.n_workers, int) or self.n_workers < 1):
            raise PipelineError(f"workers must be an integer >= 1, got {self.n_workers!r}")
        if self.scheduler is not None and self.n_workers is not None:
            raise PipelineError("give either a scheduler address or a number of local workers, not both")


class _client:
    """``with _client(options) as client``: a Dask client on a LocalCluster or a given scheduler."""

    def __init__(self, options: ClusterOptions) -> None:
        self.options = options
        self.cluster: Any = None
        self.client: Any = None

    def __enter__(self) -> Any:
        import logging

        from distributed import Client, LocalCluster

        # Dask's scheduler and connections log at INFO through their own handler: keep them to
        # warnings unless the user asked for debugging output (-vv)
        root = logging.getLogger().getEffectiveLevel()
        logging.getLogger("distributed").setLevel(root if root <= logging.DEBUG else max(root, logging.WARNING))
        o = self.options
        try:
            if o.scheduler is None:
                n = o.n_workers or (os.cpu_count() or 1)
                self.cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                            host="127.0.0.1", dashboard_address=":0")
                self.client = Client(self.cluster)
            else:
                self.client = Client(o.scheduler, timeout="30s")
        except OSError as exc:
            self.__exit__(None, None, None)
            raise PipelineError(f"cannot reach the Dask scheduler {o.scheduler}: {exc}") from exc
        return self.client

    def __exit__(self, *exc: object) -> None:
        if self.client is not None:
            self.client.close()
        if self.cluster is not None:
            self.cluster.close()


def _chunks(samples: pd.DataFrame, size: int) -> Iterator[pd.DataFrame]:
    for start in range(0, len(samples), size):
        yield samples.iloc[start:start + size].reset_index(drop=True)


def _write_atomic(df: pd.DataFrame, path: Path) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    df.to_parquet(tmp, index=False)
    os.replace(tmp, path)


@dataclass
class ChunkStats:
    """How a run of the sweep went: chunks found in the chunk cache and chunks computed."""

    cached: int = 0
    computed: int = 0


def run_chunks(common: SweepCommon, samples: pd.DataFrame, *, cache_dir: Path, code_version: str,
               options: ClusterOptions, progress: Callable[[int, int], None] | None = None,
               stats: ChunkStats | None = None) -> list[Path]:
    """Every chunk's parquet part (cached ones reused, missing ones computed on Dask), in order."""

    runs_per_sample = len(common.controllers) * len(common.scenarios)
    total = len(samples) * runs_per_sample
    digest = common.digest()
    parts: list[Path] = []
    todo: dict[str, tuple[pd.DataFrame, Path]] = {}
    done = 0
    for chunk in _chunks(samples, options.chunk_size):
        key = chunk_key(digest, code_version, chunk)
        path = cache_dir / f"{key}.parquet"
        parts.append(path)
        if path.is_file():
            done += len(chunk) * runs_per_sample
        else:
            todo[f"sweep-chunk-{key}"] = (chunk, path)
    stats = stats if stats is not None else ChunkStats()
    stats.cached = len(parts) - len(todo)
    log.info("sweep: %d chunks, %d in the chunk cache, %d to run", len(parts), stats.cached, len(todo))
    if progress:
        progress(done, total)
    if not todo:
        return parts
    from distributed import as_completed

    with _client(options) as client:
        keys = list(todo)
        futures = client.map(run_chunk, [common] * len(keys), [todo[k][0] for k in keys], key=keys,
                             retries=CHUNK_RETRIES, pure=False)
        try:
            for fut in as_completed(futures):
                df = fut.result()
                chunk, path = todo[fut.key]
                if len(df) != len(chunk) * runs_per_sample:
                    raise PipelineError(f"chunk {fut.key} returned {len(df)} runs, expected "
                                        f"{len(chunk) * runs_per_sample}")
                _write_atomic(df, path)
                stats.computed += 1
                done += len(df)
                if progress:
                    progress(done, total)
        except BaseException:
            client.cancel(futures)  # Ctrl-C or a chunk that failed after its retries: stop the rest
            raise
    return parts


@contextlib.contextmanager
def _cache_lock(cache_dir: Path, mode: int) -> Iterator[bool]:
    """Yield whether the chunk cache's lock was taken in ``mode`` (``LOCK_SH`` waits, ``LOCK_EX`` does not)."""
    cache_dir.mkdir(parents=True, exist_ok=True)
    fd = os.open(cache_dir / CACHE_LOCK, os.O_RDWR | os.O_CREAT, 0o644)
    try:
        try:
            fcntl.flock(fd, mode)
        except BlockingIOError:
            yield False
            return
        yield True
    finally:
        os.close(fd)  # releases the lock


@contextlib.contextmanager
def chunk_cache_in_use(cache_dir: Path) -> Iterator[None]:
    """Held while a sweep computes chunks: ``gc`` leaves the chunk cache alone meanwhile."""
    with _cache_lock(cache_dir, fcntl.LOCK_SH):
        yield


@dataclass
class ChunkGcReport:
    """What :func:`gc_chunks` removed (or would, ``dry_run``) from ``<store>/cache/sweep-chunks``."""

    dry_run: bool
    all_chunks: bool = False
    chunks: list[str] = dataclasses.field(default_factory=list)  # file names, removed or to remove
    n_bytes: int = 0
    n_kept: int = 0  # chunks a live sweep version holds (kept unless all_chunks)
    in_use: bool = False  # a sweep was running: nothing was touched

    def as_dict(self) -> dict[str, Any]:
        return {"dry_run": self.dry_run, "all_chunks": self.all_chunks, "chunks": list(self.chunks),
                "n_bytes": self.n_bytes, "n_kept": self.n_kept, "in_use": self.in_use}


def _live_chunk_digests(store: Store) -> set[str]:
    """sha256 of every runs part of a sweep version in the catalog (a chunk file is one of them byte for byte)."""
    cat = store.catalog(stage=STAGE)
    out: set[str] = set()
    for vid in cat["id"]:
        out.update(a["sha256"] for a in store.show(vid)["artefacts"] if a["name"].startswith("runs-"))
    return out


def gc_chunks(store: Store, *, all_chunks: bool = False, dry_run: bool = False) -> ChunkGcReport:
    """Clean the sweep chunk cache: the chunks no sweep version in the catalog holds (those of
    removed sweeps, and of sweeps interrupted before they published: a rerun recomputes them), or
    every chunk with ``all_chunks`` (the published sweeps keep their runs; only reuse by a later
    sweep over the same samples is lost). Leftover temporary files of a killed sweep go too.
    Nothing is touched while a sweep is running (``in_use``)."""
    report = ChunkGcReport(dry_run=dry_run, all_chunks=all_chunks)
    cache_dir = Path(store.root) / CACHE_DIR
    if not cache_dir.is_dir():
        return report
    live = set() if all_chunks else _live_chunk_digests(store)
    # (a dry run deletes nothing: it takes no lock, so it also works on a store it may not write)
    lock = contextlib.nullcontext(True) if dry_run else _cache_lock(cache_dir, fcntl.LOCK_EX | fcntl.LOCK_NB)
    with lock as free:
        if not free:
            report.in_use = True
            log.warning("a sweep is running on this store: the sweep chunk cache is left alone")
            return report
        for path in sorted(cache_dir.iterdir()):
            if path.name == CACHE_LOCK or not path.is_file():
                continue
            temp = path.name.startswith(".") and path.name.endswith(".tmp")
            if not temp and path.suffix != ".parquet":
                continue  # not ours
            if not temp and not all_chunks and hashlib.sha256(path.read_bytes()).hexdigest() in live:
                report.n_kept += 1
                continue
            report.chunks.append(path.name)
            report.n_bytes += path.stat().st_size
            if not dry_run:
                path.unlink(missing_ok=True)
    log.info("gc%s: %d sweep chunk(s) (%d bytes), %d kept", " (dry run)" if dry_run else "", len(report.chunks),
             report.n_bytes, report.n_kept)
    return report


def load_runs(version: Any) -> pd.DataFrame:
    """The runs table of a sweep version (its ``runs-*`` parts, concatenated in order)."""
    from workbench.pipelines.analysis.robustness import runs_table

    return runs_table(version.tables)


def sweep(store: Store, definition: SweepDef, options: ClusterOptions | None = None, *, force: bool = False,
          progress_factory=None, stats: ChunkStats | None = None) -> StageResult:
    """Run (or find in the cache) the sweep ``definition``; one ``sweep`` version with the runs and
    the statistics. ``options`` (cluster, chunk size) change where it runs, never its results."""
    from workbench.pipelines.stages.acquire import load_rig_params

    options = options or ClusterOptions()
    base = load_rig_params("")
    duty = (base.duty_min, base.duty_max)
    controllers, designs = _controllers(store, definition, base.ts_s, duty)
    judge = _judge(definition, designs, base.ts_s)
    samples = definition.samples_table(base)  # refuses an invalid sample before anything runs
    param_names = tuple(c for c in samples.columns if c not in ("sample", "seed"))
    common = SweepCommon(base_params=base.to_dict(), controllers=controllers, scenarios=definition.scenarios,
                         judge=judge, param_names=param_names)
    params = {"sweep": definition.to_dict(), "rig_params": base.digest(),
              "judge": {"overshoot_max": judge.overshoot_max, "sse_max": judge.sse_max,
                        "settle_s": judge.settle_s, "source": judge.source,
                        "envelopes": hashlib.sha256(_canonical(judge.envelopes).encode()).hexdigest()}}
    inputs = [d for d, _ in designs]
    cache_dir = store.root / CACHE_DIR

    def compute() -> Artefacts:
        cv = STAGE_DEF.code_version()
        with (progress_factory or no_progress)(f"sweep {definition.name}") as cb:
            parts = run_chunks(common, samples, cache_dir=cache_dir, code_version=cv, options=options,
                               progress=cb, stats=stats)
        return _artefacts(definition, common, parts)

    with chunk_cache_in_use(cache_dir):  # until the parts are in the store: gc leaves the chunks alone
        return execute(store, STAGE_DEF, params, inputs, compute, force=force, label=definition.name)


def _artefacts(definition: SweepDef, common: SweepCommon, parts: Sequence[Path]) -> Artefacts:
    import pandas as pd

    from workbench.pipelines.analysis.robustness import pass_rates, sensitivity, worst_runs

    runs = pd.concat([pd.read_parquet(p) for p in parts], ignore_index=True)

    def write_parts(d: Any) -> None:
        for i, p in enumerate(parts):
            d.add_file(f"runs-{i:05d}.parquet", p)

    art = Artefacts(writers=[write_parts])
    names = list(common.param_names)
    rates = pass_rates(runs)
    art.table("pass_rates", rates)
    art.table("worst_runs", worst_runs(runs, names))
    art.table("sensitivity", sensitivity(runs, names))
    overall = rates[rates["spec"] == "all"]
    art.json["summary"] = [{k: (None if isinstance(v, float) and not np.isfinite(v) else v)
                            for k, v in r.items()} for r in overall.to_dict(orient="records")]
    art.manifest.update({
        "sweep": definition.name, "samples": definition.samples, "sampler": definition.sampler,
        "controllers": [n for n, _ in common.controllers], "scenarios": [s.name for s in common.scenarios],
        "runs": int(len(runs)), "parts": len(parts), "spec_source": common.judge.source,
        "parameters": names, "parameter_units": {n: quantity_info(n)[1] for n in names},
        "report_tables": ["pass_rates", "worst_runs", "sensitivity"],
    })
    return art
