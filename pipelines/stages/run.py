"""``workbench run``: the whole campaign, acquire -> identify -> design -> validate -> report.

Every stage is looked up in the store first: with its inputs, parameters and code unchanged it is
a cache hit and nothing is recomputed, so a second run costs a few catalog lookups; changing one
parameter recomputes only the stages that depend on it; ``force`` recomputes the named stages (and,
because their outputs then get new content but the same ids, nothing downstream needs to change
unless the content did). A run killed mid-way resumes from the last published version, because
every published version is a cache hit the next time.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING

from workbench.pipelines.config.campaign import Campaign
from workbench.pipelines.errors import PipelineError
from workbench.pipelines.stages import warmup
from workbench.pipelines.stages.engine import StageResult

if TYPE_CHECKING:
    from workbench.datasets import Store

log = logging.getLogger(__name__)

STAGES = ("acquire", "identify", "design", "validate", "report")


@dataclass
class RunSummary:
    campaign: str
    results: list[StageResult] = field(default_factory=list)
    timings_s: dict[str, float] = field(default_factory=dict)
    report_path: Path | None = None
    summary_rows: list[dict] = field(default_factory=list)

    @property
    def n_computed(self) -> int:
        return sum(not r.cached for r in self.results)


def preflight(campaign: Campaign) -> None:
    """Resolve everything ``campaign`` refers to before anything runs, so that a typo fails in
    under a second rather than after minutes of acquisition: the rig (URL form, replay file), the
    rig-parameter file, the spec file, the loop-shaping structure, the scenario set and the
    baselines. Raises :class:`PipelineError` (or the library's own error) naming the field."""
    from workbench.pipelines.config.scenarios import load_scenarios
    from workbench.pipelines.stages.acquire import check_size, load_rig_params, parse_rig_ref
    from workbench.pipelines.stages.design import spec_key
    from workbench.pipelines.stages.validate import BASELINES

    where = f"campaign {campaign.name!r}"
    parse_rig_ref(campaign.acquire.rig)
    if campaign.acquire.rig_params and not Path(campaign.acquire.rig_params).is_file():
        raise PipelineError(f"{where}: acquire.rig_params: no such file {campaign.acquire.rig_params!r}")
    check_size(campaign.acquire, load_rig_params(campaign.acquire.rig_params).ts_s)
    spec_key(campaign.design.spec)
    if campaign.design.spec != "paper":
        from workbench.pipelines.stages.design import load_spec

        load_spec(campaign.design.spec)
    if campaign.design.structure != "paper":
        from workbench.pipelines.stages.design import structure_names

        names = structure_names()
        if campaign.design.structure not in names:
            raise PipelineError(f"{where}: design.structure {campaign.design.structure!r} is not one of "
                                f"{', '.join(names)}")
    load_scenarios(campaign.validate.scenarios)
    unknown = set(campaign.validate.baselines) - set(BASELINES)
    if unknown:
        raise PipelineError(f"{where}: validate.baselines: unknown {sorted(unknown)}; valid: {', '.join(BASELINES)}")


def run_campaign(store: Store, campaign: Campaign, *, force: tuple[str, ...] = (), progress_factory=None,
                 report_dir: Path | None = None) -> RunSummary:
    """Run every stage of ``campaign``; returns the results with the report's path.

    Everything the campaign refers to is checked first (:func:`preflight`)."""
    unknown = set(force) - set(STAGES)
    if unknown:
        raise PipelineError(f"--force: unknown stage(s) {sorted(unknown)}; stages are {', '.join(STAGES)}")
    preflight(campaign)
    summary = RunSummary(campaign=campaign.name)
    warmup.start()   # a first run on a fresh clone: the design's kernels compile while acquiring
    try:
        return _run(store, campaign, summary, force, progress_factory, report_dir)
    finally:
        warmup.stop()


def _run(store: Store, campaign: Campaign, summary: RunSummary, force: tuple[str, ...], progress_factory,
         report_dir: Path | None) -> RunSummary:
    from workbench.pipelines.stages.acquire import acquire
    from workbench.pipelines.stages.design import design
    from workbench.pipelines.stages.identify import identify
    from workbench.pipelines.stages.report import build_report
    from workbench.pipelines.stages.validate import validate

    def timed(stage, fn):
        t0 = time.perf_counter()
        out = fn()
        summary.timings_s[stage] = summary.timings_s.get(stage, 0.0) + time.perf_counter() - t0
        return out

    acq = timed("acquire", lambda: acquire(store, campaign.acquire, force="acquire" in force,
                                           progress_factory=progress_factory))
    summary.results.extend(acq)
    bad = [r for r in acq if r.status != "complete"]
    if bad:
        raise PipelineError(f"acquisition {bad[0].id} is {bad[0].status} ({bad[0].reason}); "
                            "fix the rig or the plan and run again")
    idn = timed("identify", lambda: identify(store, [r.id for r in acq], campaign.identify,
                                             force="identify" in force, progress_factory=progress_factory))
    summary.results.append(idn)
    dsg = timed("design", lambda: design(store, idn.id, campaign.design, force="design" in force,
                                         progress_factory=progress_factory,
                                         before_compute=lambda: warmup.wait("design")))
    summary.results.append(dsg)
    val = timed("validate", lambda: validate(store, dsg.id, campaign.validate, force="validate" in force,
                                             progress_factory=progress_factory,
                                             before_compute=lambda: warmup.wait("validate")))
    summary.results.append(val)
    if val.status != "complete":
        raise PipelineError(f"validation {val.id} is {val.status}: {val.reason}")
    rep, path = timed("report", lambda: build_report(store, val.id, force="report" in force,
                                                     out_dir=report_dir, progress_factory=progress_factory))
    summary.results.append(rep)
    summary.report_path = path
    summary.summary_rows = _summary_rows(store, val.id)
    return summary


def _summary_rows(store: Store, validate_id: str) -> list[dict]:
    """The validation's own summary (one row per scenario and controller), as dicts.

    Read from ``summary.json`` (no pandas on a cache hit); versions made before it existed have
    only the ``summary`` table."""
    v = store.load(validate_id)
    if "summary" in v.json:
        return list(v.json["summary"])
    return v.tables["summary"].to_dict(orient="records")
