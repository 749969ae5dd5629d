"""The design stage: QFT controller G and prefilter F regenerated from a plant family.

Templates of the family at the design frequencies, exact bounds on the Nichols chart, automatic
loop shaping (least cost of feedback meeting every bound), the prefilter, the dense verification
over the whole family, discretisation at Ts with anti-windup coefficients, and the same
verification of the paper's published G and F for comparison. The family is an identify version's
``family.json`` (its envelope box), the seed paper's own family (``paper``), or a family file (a
family TOML with a plant expression, or a CSV of measured responses: :mod:`workbench.pipelines.io.families`).
"""

from __future__ import annotations

import hashlib
import logging
import time
from pathlib import Path
from typing import TYPE_CHECKING

from workbench.pipelines.config.campaign import DesignOptions
from workbench.pipelines.errors import PipelineError
from workbench.pipelines.io.families import family_file_key, is_family_file, load_family_file
from workbench.pipelines.stages.engine import Artefacts, Stage, StageResult, execute, require_memory, steps

if TYPE_CHECKING:
    from workbench.datasets import Store

log = logging.getLogger(__name__)

STAGE = "design"


def family_source(store: Store, ref: str) -> tuple[str, list[str]]:
    """``("paper", [])``, ``("file:NAME:SHA256", [])`` for a family file, or ``(identify id, [id])``:
    which family ``ref`` names, checked without building it (the cache lookup must not pay for
    python-control)."""
    if ref == "paper":
        return "paper", []
    if is_family_file(ref):
        key = family_file_key(ref)
        return f"file:{key['family_file']}:{key['family_sha256']}", []
    vid = store.resolve(ref)
    info = store.show(vid)
    names = {a["name"] for a in info.get("artefacts", [])}
    if info["stage"] != "identify" or "family.json" not in names:
        raise PipelineError(f"{vid} is a {info['stage']} version without a family.json; design takes an "
                            "identify version or 'paper'")
    return vid, [vid]


def load_family(store: Store, ref: str):
    """(family, description dict, input ids) for ``paper`` or an identify version."""
    from workbench.design import p2_family
    from workbench.design.paper import paper_family

    source, inputs = family_source(store, ref)
    if source == "paper":
        return paper_family(), {"source": "paper", "name": "the seed paper's Eq. (2)"}, []
    if source.startswith("file:"):
        family, info = load_family_file(ref)
        return family, info, []
    v = store.load(source)
    fam = v.json["family"]
    env = fam["envelope"]
    nom = fam["nominal_params"]
    family = p2_family(tuple(env["k"]), tuple(env["t1_s"]), tuple(env["t2_s"]),
                       nominal={"k": nom["k"], "t1": nom["t1_s"], "t2": nom["t2_s"]}, name=f"identified_{source}")
    return family, {"source": source, "envelope": env, "nominal": nom, "confidence": fam["confidence"]}, inputs


def spec_key(ref: str) -> dict[str, str]:
    """What identifies a spec in a cache key without parsing it: ``paper`` (its values are code in
    ``workbench.design.paper``, so part of the code version) or the file's name and sha256."""
    if ref == "paper":
        return {"spec": "paper"}
    path = Path(ref)
    if not path.is_file():
        raise PipelineError(f"spec {ref!r}: no such file (use 'paper' or a spec TOML file)")
    return {"spec_file": path.name, "spec_sha256": hashlib.sha256(path.read_bytes()).hexdigest()}


def load_spec(ref: str):
    from workbench.design import Spec
    from workbench.design.paper import paper_spec

    if ref == "paper":
        return paper_spec()
    path = Path(ref)
    if not path.is_file():
        raise PipelineError(f"spec {ref!r}: no such file (use 'paper' or a spec TOML file)")
    return Spec.from_toml(path)


def structure_names() -> tuple[str, ...]:
    """The loop-shaping structures the design library offers."""
    from workbench.design import CONTROLLER_STRUCTURES

    return tuple(CONTROLLER_STRUCTURES)


def paper_controllers():
    from workbench.design.paper import paper_f, paper_g

    return paper_g(), paper_f()


def _feedback_cost(family, G, ts_s: float) -> tuple[float, float]:
    from workbench.design import FeedbackCost, tf_coeffs

    num, den = tf_coeffs(G)
    return FeedbackCost(family, ts_s)(num, den)


STAGE_DEF = Stage(STAGE, __name__)


#: The steps of a design, in order, as its progress lines name them (loop shaping reports its rounds).
DESIGN_STEPS = ("templates", "bounds", "loop shaping", "prefilter", "check")


def design(store: Store, family_ref: str, options: DesignOptions, *, force: bool = False,
           progress_factory=None, before_compute=None) -> StageResult:
    """Design G and F for the family; one store version with bounds, templates, controller and checks
    (the figures are drawn by the report from these tables).

    ``progress_factory`` (see :mod:`workbench.pipelines.stages.engine`) gets one progress line per
    step of :data:`DESIGN_STEPS` (loop shaping one per round: its search and its check).
    ``before_compute()``, if given, is called when the design is computed (not on a cache hit),
    before it starts: ``workbench run`` waits there for the kernels it compiles in the background
    (:mod:`workbench.pipelines.stages.warmup`)."""
    source, inputs = family_source(store, family_ref)
    params = {"family": source, **spec_key(options.spec), "structure": options.structure, "seed": options.seed}
    if options.min_decay_rate_1_s is not None:   # only when given: the keys of earlier designs stay
        params["min_decay_rate_1_s"] = options.min_decay_rate_1_s
    return execute(store, STAGE_DEF, params, inputs,
                   lambda: _compute(store, family_ref, options, progress_factory, before_compute), force=force)


def _compute(store: Store, family_ref: str, options: DesignOptions, progress_factory=None,
             before_compute=None) -> Artefacts:
    if before_compute is not None:
        before_compute()
    with steps(progress_factory, "design") as step:
        return _design(store, family_ref, options, step)


def _design(store: Store, family_ref: str, options: DesignOptions, step) -> Artefacts:
    from workbench.design import CheckGrid, bounds, check, default_workers, loopshape, prefilter, templates

    family, fam_info, _inputs = load_family(store, family_ref)
    spec = load_spec(options.spec)
    timings = {}
    tic = time.perf_counter()
    step("templates")
    tpl = templates(family, spec.omegas_rad_s)
    timings["templates_s"] = time.perf_counter() - tic
    tic = time.perf_counter()
    step("bounds")
    bnd = bounds(tpl, spec)
    timings["bounds_s"] = time.perf_counter() - tic
    tic = time.perf_counter()
    step("loop shaping")
    # the optimiser starts run side by side on every CPU (the result does not depend on it)
    workers = default_workers()
    shaped = loopshape(bnd, family, spec, structure=options.structure, seed=options.seed, workers=workers,
                       min_decay_rate_1_s=options.min_decay_rate_1_s,
                       progress=lambda name, fraction: step(f"loop shaping {name}", fraction))
    timings["loopshape_s"] = time.perf_counter() - tic
    tic = time.perf_counter()
    step("prefilter")
    grid = CheckGrid.of(family, spec)  # the family on the dense check grid, once for every check below
    # a spec without tracking (regulation only) has no prefilter to design: G alone
    pf = (prefilter(family, shaped.G, spec, seed=options.seed, grid=grid, workers=workers)
          if spec.tracking is not None else None)
    timings["prefilter_s"] = time.perf_counter() - tic
    tic = time.perf_counter()
    step("check")
    # the prefilter's own verification is the dense check of (G, F): not computed twice
    F = pf.F if pf is not None else None
    report = pf.check if pf is not None and pf.check is not None else check(family, shaped.G, F, spec, grid=grid)
    timings["check_s"] = time.perf_counter() - tic
    return _artefacts(family, fam_info, spec, tpl, bnd, shaped.G, F, report, grid, timings,
                      feedback_cost=(shaped.cost, shaped.hf_gain),
                      structure_params={"G": shaped.structure_params(),
                                        "F": pf.structure_params() if pf is not None else None},
                      structure=options.structure,
                      extra={"loopshape": {"n_evals": shaped.n_evals, "elapsed_s": shaped.elapsed_s,
                                           "min_decay_rate_1_s": shaped.extra["min_decay_rate_1_s"],
                                           "rounds": shaped.rounds}})


def _artefacts(family, fam_info: dict, spec, tpl, bnd, G, F, report, grid, timings: dict, *,
               feedback_cost: tuple[float, float] | None, structure_params: dict, structure: str,
               extra: dict) -> Artefacts:
    """Every artefact of a design version for controller ``G``, prefilter ``F`` (or None) and their
    dense check ``report``: the tables, controller.json, the check of the paper's controller on the
    same grid and the manifest (shared by the automatic design and the studio's save; the report
    draws the figures from these tables)."""
    import pandas as pd

    from workbench.design import check, controller_dict

    tic = time.perf_counter()
    g_paper, f_paper = paper_controllers()
    report_paper = check(family, g_paper, f_paper, spec, grid=grid)
    timings["check_s"] = timings.get("check_s", 0.0) + time.perf_counter() - tic
    cost, hf = feedback_cost if feedback_cost is not None else _feedback_cost(family, G, spec.ts_s)
    cost_paper, hf_paper = _feedback_cost(family, g_paper, spec.ts_s)
    comparison = pd.DataFrame([
        {"controller": "designed", "passed": report.passed, "n_failed": len(report.failed()),
         "noise_rms_gain_duty_per_n": cost, "hf_gain_duty_per_n": hf},
        {"controller": "paper Eq. (8)/(9)", "passed": report_paper.passed, "n_failed": len(report_paper.failed()),
         "noise_rms_gain_duty_per_n": cost_paper, "hf_gain_duty_per_n": hf_paper},
    ])
    ctrl = controller_dict(G, F, spec.ts_s, structure_params=structure_params)
    art = Artefacts()
    art.table("bounds", bnd.to_frame(), units={"omega_rad_s": "rad/s", "phase_deg": "deg",
                                               "lo_db": "dB", "hi_db": "dB"})
    art.table("nominal", bnd.nominal_frame(), units={})
    art.table("templates", tpl.to_frame(), units={"omega_rad_s": "rad/s", "phase_deg": "deg", "mag_db": "dB"})
    art.table("analysis", report.per_frequency, units={"omega_rad_s": "rad/s"})
    art.table("check", report.to_frame().astype({"params": str}), units={})
    art.table("check_paper", report_paper.to_frame().astype({"params": str}), units={})
    art.table("comparison", comparison, units={"noise_rms_gain_duty_per_n": "duty/N",
                                               "hf_gain_duty_per_n": "duty/N"})
    art.json["controller"] = ctrl
    art.json["spec"] = spec.to_dict()
    art.json["check"] = report.to_dict()
    art.json["check_paper"] = report_paper.to_dict()
    art.manifest.update({
        "family": fam_info,
        "structure": structure,
        "passed": report.passed,
        "failed_specs": [r.spec for r in report.failed()],
        "paper_failed_specs": [r.spec for r in report_paper.failed()],
        "cost": {"designed": [cost, hf], "paper": [cost_paper, hf_paper]},
        **extra,
        "timings_s": timings,
        "report_tables": ["comparison", "check", "check_paper"],
        "notes": _notes(report, report_paper),
    })
    if not report.passed:
        failed = ", ".join(r.spec for r in report.failed())
        log.warning("design: the check failed for %s", failed)
        art.label = "check failed: " + failed
    return art


def _notes(report, report_paper) -> list[str]:
    notes = [f"Designed controller: dense check over {report.n_plants} plants and {report.n_omega} frequencies "
             f"{'passed' if report.passed else 'FAILED'}."]
    failed = report_paper.failed()
    if failed:
        notes.append("The paper's published G and F, checked the same way over this family, fail: " +
                     "; ".join(f"{r.spec} ({r.value:.3g} against {r.limit:.3g} {r.unit})" for r in failed) + ".")
    else:
        notes.append("The paper's published G and F pass the same check over this family.")
    return notes


def check_command(store: Store, *, family: str, controller: str, spec: str, n_omega: int):
    """``workbench design check``: any family with any controller (``paper`` for the published one,
    a design version, or a controller TOML: :mod:`workbench.pipelines.config.controller`)."""
    G, F = controller_pair(store, controller)
    return check_controllers(store, family=family, G=G, F=F, spec=spec, n_omega=n_omega)


def controller_pair(store: Store, ref: str):
    """(G, F or None) of a controller reference as ``workbench design check --controller`` and the
    studio take it: 'paper' (the published G and F), a controller TOML
    (:func:`workbench.pipelines.config.controller.load_controller`; a discrete one by its
    continuous inverse-Tustin form), or a design version."""
    from workbench.pipelines.config.controller import is_controller_file, load_controller

    if ref == "paper":
        return paper_controllers()
    if is_controller_file(ref):
        cf = load_controller(ref)
        return cf.G, cf.F
    return controller_tfs(design_version(store, ref).json["controller"])


def design_version(store: Store, ref: str):
    """The design version ``ref`` (its ``json["controller"]`` has a G); a clear error for any other version."""
    v = store.load(store.resolve(ref))
    cj = v.json.get("controller")
    if not isinstance(cj, dict) or "G" not in cj:
        raise PipelineError(f"{v.id} has no controller.json with a G (a {v.info['stage']} version); "
                            "give a design version")
    return v


def check_controllers(store: Store, *, family: str, G, F, spec: str, n_omega: int):
    """The dense check of controller ``G`` and prefilter ``F`` (or None) over ``family`` ('paper',
    an identify version or a family file) against ``spec`` ('paper' or a TOML file): ``design check``
    and the studio."""
    from workbench.design import check

    if n_omega < 2:
        raise PipelineError(f"--n-omega {n_omega}: give at least 50 frequency points (600 is the default)")
    fam, _info, _ = load_family(store, family)
    # about a dozen complex (n_plants x n_omega) arrays; the family has at most a few thousand plants
    import numpy as np

    n_plants = len(next(iter(fam.samples(n_edge=30, n_interior=100, rng=np.random.default_rng(1)).values())))
    require_memory(f"a dense check over {n_plants} plants x {n_omega} frequencies", 12 * 16.0 * n_plants * n_omega)
    sp = load_spec(spec)
    return check(fam, G, F, sp, n_omega=n_omega)


def design_by_hand(store: Store, family_ref: str, spec_ref: str, G, F, *, structure_params: dict,
                   problem: tuple | None = None, force: bool = False) -> StageResult:
    """A design version for a hand-made ``G`` and ``F`` (or None), as the studio saves it.

    The parameters record the controller (``structure_params``, e.g. the studio's element lists,
    and the coefficients), the lineage points at the family's version; the version is checked
    exactly as the design stage checks its own (the same dense grid, the paper's controller on
    it, the same tables), and carries the check's result (``passed`` in the manifest,
    a ``check failed: ...`` label). ``problem``: the (templates, bounds) of this family and spec
    when the caller has them already (they are a deterministic function of family and spec)."""
    from workbench.design import tf_coeffs

    source, inputs = family_source(store, family_ref)
    coeffs = {"G": [c.tolist() for c in tf_coeffs(G)], "F": None if F is None else [c.tolist() for c in tf_coeffs(F)]}
    params = {"family": source, **spec_key(spec_ref), "structure": "hand", "controller": coeffs,
              "elements": structure_params}
    return execute(store, STAGE_DEF, params, inputs,
                   lambda: _compute_by_hand(store, family_ref, spec_ref, G, F, structure_params, problem),
                   force=force)


def _compute_by_hand(store: Store, family_ref: str, spec_ref: str, G, F, structure_params: dict,
                     problem: tuple | None) -> Artefacts:
    from workbench.design import CheckGrid, bounds, check, templates

    family, fam_info, _inputs = load_family(store, family_ref)
    spec = load_spec(spec_ref)
    timings = {}
    if problem is not None:
        tpl, bnd = problem
    else:
        tic = time.perf_counter()
        tpl = templates(family, spec.omegas_rad_s)
        timings["templates_s"] = time.perf_counter() - tic
        tic = time.perf_counter()
        bnd = bounds(tpl, spec)
        timings["bounds_s"] = time.perf_counter() - tic
    tic = time.perf_counter()
    grid = CheckGrid.of(family, spec)
    report = check(family, G, F, spec, grid=grid)
    timings["check_s"] = time.perf_counter() - tic
    art = _artefacts(family, fam_info, spec, tpl, bnd, G, F, report, grid, timings, feedback_cost=None,
                     structure_params=structure_params, structure="hand", extra={"made_by": "studio"})
    # a hand-made design carries its check's result in the catalog (`workbench ls --json`, the studio)
    art.reason = art.label or "check passed"
    return art


def controller_tfs(d: dict):
    import control

    G = control.tf(d["G"]["continuous"]["num"], d["G"]["continuous"]["den"])
    F = control.tf(d["F"]["continuous"]["num"], d["F"]["continuous"]["den"]) if "F" in d else None
    return G, F
