"""The HTML of ``workbench report ID``: one self-contained file covering the whole lineage of a version.

The report stage (:mod:`workbench.pipelines.stages.report`) stores it and exports it. It opens with
a summary (what was identified, designed and validated, and whether each spec holds, in SI), then
one section per stage, a section comparing with the seed paper (the only one in the paper's units)
and the lineage.

The figures of the identify and design stages are drawn here from the stored artefacts (the
acquisitions' samples, ``family.json``, ``bounds.parquet``, ``templates.parquet``,
``analysis.parquet``, ``controller.json``, ``spec.json``) with the design library's cheap
functions (frequency responses, one dense :func:`workbench.design.check` for the step band: never a
loop-shaping search); the figures of the other stages are those each stored (listed with their
captions in its manifest under ``figures``): PNG images, and SVG documents for the long traces
(ladders, envelopes, energy tests), embedded inline and zoomable. Everything is embedded: no
network, no CDN.
"""

from __future__ import annotations

import html
import logging
from collections.abc import Callable
from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd

from workbench.pipelines.figures.png import Drawing
from workbench.pipelines.report.html import Section, number, render, styled_table

if TYPE_CHECKING:
    from workbench.datasets import Store

log = logging.getLogger(__name__)


def figure_png(fig, dpi: int = 100) -> Drawing:
    """A report figure to draw as PNG with the others when the page is rendered (they are laid out
    by ``tight_layout``: drawn once, not cropped again). ``fig`` is a figure or, better, the
    function of no arguments that builds it (``partial(builder, *args)``): the figures are then built
    side by side too, where they are drawn."""
    return Drawing(fig, "png", dpi=dpi, tight=False)


def figure_svg(fig) -> Drawing:
    """A report figure to draw as inline SVG with the others when the page is rendered (``fig`` as
    for :func:`figure_png`)."""
    return Drawing(fig, "svg")

STAGE = "report"
ORDER = ("acquire", "identify", "identify_import", "design", "validate", "energy", "sweep")
TITLES = {
    "acquire": "Experiments (PRBS acquisition)",
    "identify": "Identification: process models, uncertainty and the plant family",
    "identify_import": "Models identified from an imported record",
    "design": "QFT design: templates, bounds, loop, prefilter and verification",
    "validate": "Validation on set-point ladders: QFT against the baselines",
    "energy": "Energy: hybrid actuator against a valve-controlled system",
    "sweep": "Robustness: Monte-Carlo sweep over the rig's physics",
}
#: Columns where "yes" is the bad answer (coloured red when true).
BAD_WHEN_TRUE = {"limited": False, "drift_detected": False, "aborted": False, "saturated": False,
                 "relief_reached": False, "stroke_end_reached": False}
#: Figure ids the report always carries for a design (the browser test looks for them).
DESIGN_FIGURES = ("fig-nichols", "fig-nichols-specs", "fig-templates", "fig-bode", "fig-spec-margins",
                  "fig-closed-loop", "fig-step-band")


def _good(df: pd.DataFrame) -> dict[str, bool]:
    return {c: v for c, v in BAD_WHEN_TRUE.items() if c in df.columns}


def _stored_figures(section: Section, version, skip: tuple[str, ...] = ()) -> None:
    for name, caption in (version.manifest.get("figures") or {}).items():
        path = version.files.get(name)
        if path is None or name in skip:
            continue
        if name.endswith(".svg"):  # a long trace: inline, zoomable
            section.svg_figure(Path(path).read_text(), caption, fig_id=f"stored-{Path(name).stem}")
        else:
            section.figure(Path(path).read_bytes(), caption, fig_id=f"stored-{Path(name).stem}")


def _pm(value: float, std: float, digits: int = 4) -> str:
    return f"{number(float(value), digits)} ± {number(float(std), 2)}"


def _tf_text(d: dict) -> str:
    """A continuous transfer function (``{"num": [...], "den": [...]}``) as gain, zeros and poles."""
    num = np.trim_zeros(np.asarray(d["num"], dtype=float), "f")
    den = np.trim_zeros(np.asarray(d["den"], dtype=float), "f")
    z, p = np.roots(num), np.roots(den)

    def roots(r: np.ndarray) -> str:
        parts = []
        for x in sorted(r, key=lambda c: (abs(c), c.imag)):
            if abs(x.imag) < 1e-9 * max(1.0, abs(x)):
                parts.append(number(float(x.real), 4))
            elif x.imag > 0:
                parts.append(f"{number(float(x.real), 4)} ± {number(float(x.imag), 4)}j")
        return ", ".join(parts) or "none"

    gain = num[0] / den[0]
    return f"gain {number(float(gain), 4)}, zeros [{roots(z)}] rad/s, poles [{roots(p)}] rad/s"


class _Lineage:
    """The versions of a report's lineage, by stage (oldest first)."""

    def __init__(self, store: Store, vid: str):
        lineage = store.lineage(vid)
        ids = list(dict.fromkeys([*reversed(list(lineage["id"])), vid])) if len(lineage) else [vid]
        self.versions = [store.load(i) for i in ids]
        self.by_stage: dict[str, list] = {}
        for v in self.versions:
            self.by_stage.setdefault(v.info["stage"], []).append(v)
        self.by_id = {v.info["id"]: v for v in self.versions}

    def last(self, stage: str):
        vs = self.by_stage.get(stage)
        return vs[-1] if vs else None


# --- the design recomputed from its artefacts (cheap: responses and one dense check) ---------

class _Design:
    def __init__(self, ident, design):
        import control

        from workbench.design import Spec, p2_family
        from workbench.design.paper import paper_family

        self.version = design
        c = design.json["controller"]
        self.G = control.tf(c["G"]["continuous"]["num"], c["G"]["continuous"]["den"])
        self.F = control.tf(c["F"]["continuous"]["num"], c["F"]["continuous"]["den"]) if "F" in c else None
        self.spec = Spec.from_dict(design.json["spec"])
        fam = (design.manifest.get("family") or {})
        if fam.get("source") == "paper" or ident is None or "family" not in ident.json:
            self.family = paper_family()
        else:
            f = ident.json["family"]
            env, nom = f["envelope"], f["nominal_params"]
            self.family = p2_family(tuple(env["k"]), tuple(env["t1_s"]), tuple(env["t2_s"]),
                                    nominal={"k": nom["k"], "t1": nom["t1_s"], "t2": nom["t2_s"]})
        self.omegas = np.asarray(self.spec.omegas_rad_s, dtype=float)
        self.w = np.geomspace(self.omegas.min() / 10, self.omegas.max() * 10, 800)
        num, den = (np.asarray(x, dtype=float) for x in (self.G.num[0][0], self.G.den[0][0]))
        self.loop = np.polyval(num, 1j * self.w) / np.polyval(den, 1j * self.w) * self.family.nominal_response(self.w)

    def check(self):
        from workbench.design import check

        return check(self.family, self.G, self.F, self.spec, n_omega=300, n_step_plants=30)


def _design_figures(sec: Section, d: _Design) -> None:
    from workbench.pipelines.figures.design import (
        bode_loop,
        closed_loop_envelopes,
        intervals_from_frame,
        nichols_chart,
        nichols_panels,
        spec_margins_figure,
        step_envelope,
        templates_figure,
    )

    v = d.version
    bdf = v.tables.get("bounds")
    if bdf is not None and len(bdf):
        specs = [s for s in dict.fromkeys(bdf["spec"]) if s != "combined"]
        omegas, phases, comb = intervals_from_frame(bdf, "combined")
        sec.heading("Bounds and the nominal loop on the Nichols chart")
        sec.figure(figure_png(partial(nichols_chart, omegas, phases, comb, d.w, d.loop,
                                      title="All bounds combined and the shaped nominal loop L0")),
                   "Nichols chart (closed-loop |T| contours of python-control's nichols_grid, dotted): the "
                   "combined bound of every design frequency as its boundary curve with the forbidden side "
                   "shaded; L0 = G P0 must lie outside every shaded region at the labelled frequencies (rad/s).",
                   fig_id="fig-nichols")
        by_spec = {s: intervals_from_frame(bdf, s)[2] for s in specs}
        sec.figure(figure_png(partial(nichols_panels, omegas, phases, by_spec, d.w, d.loop)),
                   "The bound of each spec on its own, with the same nominal loop.", fig_id="fig-nichols-specs")
    tdf = v.tables.get("templates")
    if tdf is not None and len(tdf):
        sec.heading("Templates")
        sec.figure(figure_png(partial(templates_figure, tdf)),
                   "Templates: the family's response at each design frequency (the set the bounds are computed "
                   "from).", fig_id="fig-templates")
    samples = d.family.samples(n_edge=10, n_interior=30, rng=np.random.default_rng(1))
    sec.heading("Controller, prefilter and loop")
    sec.figure(figure_png(partial(bode_loop, d.w, d.G, d.F, d.family.response(d.w, samples),
                                  d.family.nominal_response(d.w))),
               "Bode diagrams of G (duty per newton), F and the nominal loop L0, over the plant family's band.",
               fig_id="fig-bode")
    adf = v.tables.get("analysis")
    if adf is not None and len(adf):
        sec.heading("Verification over the family")
        sec.figure(figure_png(partial(spec_margins_figure, adf)),
                   "Worst case over the family of |T|, |S|, |P S| and |G S| against their bounds (dense check).",
                   fig_id="fig-spec-margins")
    rep = d.check()
    sec.figure(figure_png(partial(closed_loop_envelopes, rep, with_prefilter=d.F is not None)),
               "The |F T| band over the family against |Tl| and |Tu|.", fig_id="fig-closed-loop")
    sec.figure(figure_png(partial(step_envelope, rep)),
               "Step responses of F T over the family (band) against the step responses of Tl and Tu.",
               fig_id="fig-step-band")


# --- the summary -------------------------------------------------------------------------------

def _identified_table(ident) -> pd.DataFrame | None:
    fam = ident.json.get("family") if ident is not None else None
    if not fam:
        return None
    rows = []
    for m in fam.get("members", []):
        md = m["model"]
        std = md.get("std", {})
        res = md.get("residual") or {}
        rows.append({
            "experiment": m["label"],
            "K [N/duty]": _pm(md["k"], std.get("k", float("nan"))),
            "T1 [s]": _pm(md["t1_s"], std.get("t1_s", float("nan"))),
            "T2 [s]": _pm(md["t2_s"], std.get("t2_s", float("nan"))),
            "fit [%]": md.get("fit_percent"),
            "residual white": int(res.get("auto_n_outside", 1)) == 0,
            "input-independent": int(res.get("xcorr_n_outside", 1)) == 0,
        })
    env, nom = fam.get("envelope"), fam.get("nominal_params")
    if not env or not nom:
        return pd.DataFrame(rows) if rows else None
    rows.append({
        "experiment": f"family ({100 * fam['confidence']:g} % box)",
        "K [N/duty]": f"{number(env['k'][0])} … {number(env['k'][1])} (nominal {number(nom['k'])})",
        "T1 [s]": f"{number(env['t1_s'][0])} … {number(env['t1_s'][1])} (nominal {number(nom['t1_s'])})",
        "T2 [s]": f"{number(env['t2_s'][0])} … {number(env['t2_s'][1])} (nominal {number(nom['t2_s'])})",
        "fit [%]": float("nan"), "residual white": None, "input-independent": None,
    })
    return pd.DataFrame(rows)


def _check_table(check: dict) -> pd.DataFrame:
    rows = []
    for r in check.get("rows", []):
        rows.append({"spec": r["spec"].replace("_", " "), "holds": bool(r["passed"]) if r.get("checked", True)
                     else None, "worst value": r["value"], "limit": r["limit"], "margin": r["margin"],
                     "unit": r["unit"], "at [rad/s]": r.get("omega_rad_s"), "at [s]": r.get("t_s"),
                     "note": r.get("note", "")})
    return pd.DataFrame(rows)


def _validated_table(val) -> pd.DataFrame | None:
    s = val.tables.get("summary") if val is not None else None
    if s is None or not len(s):
        return None
    out = pd.DataFrame({
        "scenario": s["scenario"], "stiffness [kN/m]": s["stiffness_kN_per_m"], "controller": s["controller"],
        "steps passed": [f"{int(p)}/{int(c)}" for p, c in zip(s["passed"], s["counted"], strict=True)],
        "all pass": [bool(c) and int(p) == int(c) for p, c in zip(s["passed"], s["counted"], strict=True)],
        "limited steps": s["limited"],
        "worst overshoot [%]": s["worst_overshoot_pct"], "worst settling [s]": s["worst_settling_s"],
        "worst sse [%]": s["worst_sse_pct"], "inside Tl/Tu": s["inside_envelope"],
        "energy [J]": s["energy_j"]})
    return out


def _summary(lin: _Lineage) -> Section:
    sec = Section("Summary", anchor="summary")
    ident, design, val = lin.last("identify"), lin.last("design"), lin.last("validate")
    verdicts = []
    if design is not None and "check" in design.json:
        ok = bool((design.json["check"] or {}).get("passed"))
        failed = design.manifest.get("failed_specs") or []
        verdicts.append((ok, "Design: every spec holds over the whole family" if ok else
                         "Design: the check fails for " + ", ".join(failed)))
    vt = _validated_table(val)
    if vt is not None:
        q = vt[vt["controller"] == "qft"]
        if len(q):
            ok = bool(q["all pass"].all())
            verdicts.append((ok, f"Validation: the QFT controller passes every counted step in {int(q['all pass'].sum())}"
                                 f" of {len(q)} scenarios"))
    for ok, text in verdicts:
        sec.raw(f'<p class="verdict {"good" if ok else "bad"}">{html.escape(text)}</p>')
    it = _identified_table(ident)
    if it is not None:
        sec.heading("Identified (P2 process models, ± one standard deviation)")
        sec.table(it)
    if design is not None and "G" in (design.json.get("controller") or {}):
        c = design.json["controller"]
        sec.heading("Designed")
        rows = [{"part": "G (duty per N)", "transfer function": _tf_text(c["G"]["continuous"])}]
        if "F" in c:
            rows.append({"part": "F (force to force)", "transfer function": _tf_text(c["F"]["continuous"])})
        sec.table(pd.DataFrame(rows))
        cost = (design.manifest.get("cost") or {}).get("designed")
        if cost:
            sec.text(f"Cost of feedback: noise RMS gain {number(cost[0])} duty/N, high-frequency gain "
                     f"{number(cost[1])} duty/N; sampled at {number(c.get('ts_s'))} s ({c.get('method', '')}).")
        if "check" in design.json:
            sec.table(_check_table(design.json["check"]))
    if vt is not None:
        sec.heading("Validated (closed loop on the simulated rig, per stiffness)")
        sec.table(vt, good={"all pass": True})
    sweep = lin.last("sweep")
    if sweep is not None and "pass_rates" in sweep.tables:
        sec.heading(f"Robustness (sweep {sweep.manifest.get('sweep', '')}: runs meeting every spec, 95 % Wilson "
                    "interval)")
        sec.table(_sweep_overall(sweep.tables["pass_rates"]))
    if not sec.parts:
        sec.text("Nothing to summarise: this lineage has no identification, design or validation.")
    return sec


# --- the stage sections ------------------------------------------------------------------------

def _acquire_section(versions) -> Section:
    sec = Section(TITLES["acquire"], anchor="acquire")
    rows = []
    for v in versions:
        m = v.manifest
        exp = m.get("experiment", {})
        rows.append({
            "version": v.info["id"], "label": m.get("label", ""), "status": v.info["status"],
            "stiffness [kN/m]": exp.get("stiffness_n_per_m", float("nan")) / 1e3,
            "samples": m.get("n_samples"), "late": m.get("n_late"), "missing": m.get("n_missing"),
            "rig": m.get("rig_id", ""),
        })
    sec.text("One PRBS experiment per environment stiffness; recordings are MCAP files (open them in "
             "Foxglove), samples are parquet tables.")
    sec.table(pd.DataFrame(rows))
    return sec


def _notes(sec: Section, v) -> None:
    for note in v.manifest.get("notes", []) or []:
        sec.note(str(note))


def _identify_section(v, lin: _Lineage) -> Section:
    sec = Section(TITLES["identify"], anchor=f"identify-{v.info['id']}")
    _notes(sec, v)
    models = v.tables.get("models")
    if models is not None:
        cols = [c for c in ("label", "stiffness_n_per_m", "k", "k_std", "t1_s", "t1_s_std", "t2_s", "t2_s_std",
                            "fit_percent", "noise_std", "resid_auto_passed", "resid_xcorr_passed", "aic")
                if c in models.columns]
        sec.heading("Models")
        sec.table(models[cols], units={"stiffness_n_per_m": "N/m", "k": "N/duty", "k_std": "N/duty",
                                       "t1_s_std": "s", "t2_s_std": "s", "noise_std": "N"})
        sec.details("every column of models.parquet", styled_table(models.drop(columns=["warnings"], errors="ignore")))
    cons = v.tables.get("consistency")
    if cons is not None:
        sec.heading("Parametric model against the nonparametric FRF")
        sec.table(cons.drop(columns=["acquisition"], errors="ignore"), good=_good(cons))
    fam = v.json.get("family")
    drawn = False
    if v.manifest.get("source") == "import":  # a family from an imported record: its compare and resid
        _import_validation(sec, v)
        _stored_figures(sec, v, skip=("fig_compare.png",))
        return sec
    if fam and fam.get("members"):
        drawn = _identify_figures(sec, fam, lin)
    if not drawn:
        _stored_figures(sec, v)
    return sec


def _import_validation(sec: Section, v) -> None:
    """The validation table of an imported record and its compare/resid figure, drawn from the
    stored ``compare`` and ``resid`` tables (``identify --import``)."""
    from workbench.ident import ProcessModel, ResidualTest
    from workbench.pipelines.figures.ident import plot_compare

    val, cmp_df, resid, model = (v.tables.get("validation"), v.tables.get("compare"), v.tables.get("resid"),
                                 v.json.get("model"))
    if val is None or cmp_df is None or resid is None or model is None:
        return
    sec.heading("Validation (MATLAB compare and resid)")
    sec.table(val)
    row = val.iloc[0]
    auto = resid[resid["test"] == "autocorrelation"]
    xc = resid[resid["test"] == "input cross-correlation"]
    res = ResidualTest(n_samples=len(cmp_df), max_lag=int(row["n_lags"]), autocorr=tuple(auto["value"]),
                       auto_band=float(row["resid_auto_band"]), auto_n_outside=int(auto["outside"].sum()),
                       xcorr=tuple(xc["value"]), xcorr_band=float(row["resid_xcorr_band"]),
                       xcorr_n_outside=int(xc["outside"].sum()))
    part = str(row["compared_on"])
    fig = partial(plot_compare, ProcessModel.from_dict(model), cmp_df["t_s"].to_numpy(), cmp_df["y"].to_numpy(),
                  cmp_df["y_simulated"].to_numpy(), res, float(row["validation_fit_percent"]), part=part,
                  y_label=f"output ({v.manifest.get('record', {}).get('output', '')})")
    sec.svg_figure(figure_svg(fig), f"{row['structure']} simulated on the {part} part {row['validate']} (MATLAB "
                   f"compare: NRMSE fit {number(float(row['validation_fit_percent']))} %), the residual, its "
                   "autocorrelation and its cross-correlation with the input with 99 % bands (MATLAB resid)",
                   fig_id=f"fig-compare-{v.info['id']}")


def _import_section(v) -> Section:
    sec = Section(TITLES["identify_import"], anchor=f"identify_import-{v.info['id']}")
    _notes(sec, v)
    _import_validation(sec, v)
    models = v.tables.get("models")
    if models is not None:
        sec.heading("models")
        sec.table(models, good=_good(models))
    _stored_figures(sec, v, skip=("fig_compare.png",) if v.tables.get("compare") is not None else ())
    return sec


def _identify_figures(sec: Section, fam: dict, lin: _Lineage) -> bool:
    from workbench.ident import align_rig_convention
    from workbench.ident.family import Family
    from workbench.pipelines.figures.ident import plot_fit, plot_frequency_responses

    family = Family.from_dict(fam)
    acq = fam.get("acquisitions") or []
    sec.heading("Fits and residual tests")
    for i, m in enumerate(family.members):
        src = lin.by_id.get(acq[i]) if i < len(acq) else None
        samples = src.tables.get("samples") if src is not None else None
        if samples is None:
            continue
        u, y = align_rig_convention(samples["duty"].to_numpy(), samples["force_n"].to_numpy())
        fig = partial(plot_fit, m.model, u, y, title=f"{m.label}: measured and simulated force (P2, fit "
                                                     f"{m.model.fit_percent:.1f} %)")
        sec.svg_figure(figure_svg(fig), f"{m.label}: measured against simulated force, the residual, its "
                       "autocorrelation and its cross-correlation with the input with 99 % bands (MATLAB resid)",
                       fig_id=f"fig-fit-{i}")
    frfs = [m.frf for m in family.members]
    sec.heading("Frequency responses")
    sec.figure(figure_png(partial(plot_frequency_responses, [m.model for m in family.members], frfs,
                                  labels=[m.label for m in family.members])),
               "FRF points of every experiment (± one standard deviation) with its model.", fig_id="fig-frf")
    return True


def _design_section(v, lin: _Lineage) -> Section:
    sec = Section(TITLES["design"], anchor=f"design-{v.info['id']}")
    _notes(sec, v)
    if "check" in v.json:
        sec.heading("Dense check of the designed G and F")
        sec.table(_check_table(v.json["check"]))
    comp = v.tables.get("comparison")
    if comp is not None:
        sec.heading("Designed against the paper's published G and F (same family, same check)")
        sec.table(comp)
    if "G" in (v.json.get("controller") or {}) and "spec" in v.json:
        ident = next((lin.by_id[i] for i in v.info.get("inputs", []) or [] if i in lin.by_id), None) \
            or lin.last("identify")
        _design_figures(sec, _Design(ident, v))
    else:
        _stored_figures(sec, v)
    return sec


def _validate_section(v) -> Section:
    sec = Section(TITLES["validate"], anchor=f"validate-{v.info['id']}")
    _notes(sec, v)
    summary = v.tables.get("summary")
    if summary is not None:
        sec.heading("Per scenario and controller")
        sec.table(summary)
    metrics = v.tables.get("metrics")
    if metrics is not None:
        sec.details(f"all step metrics ({len(metrics)} steps x {len(metrics.columns)} columns)",
                    styled_table(metrics, good=_good(metrics), max_rows=2000))
    _stored_figures(sec, v)
    return sec


def _pct(p: float, lo: float, hi: float) -> str:
    return "–" if not np.isfinite(p) else f"{100 * p:.1f} [{100 * lo:.1f}, {100 * hi:.1f}]"


def _sweep_overall(rates: pd.DataFrame) -> pd.DataFrame:
    a = rates[rates["spec"] == "all"]
    return pd.DataFrame({
        "controller": a["controller"], "scenario": a["scenario"], "runs": a["runs"], "passed": a["passed"],
        "pass rate [%]": [_pct(r.pass_rate, r.ci_low, r.ci_high) for r in a.itertuples()],
        "violation probability [%]": [_pct(r.violation_probability, r.violation_ci_low, r.violation_ci_high)
                                      for r in a.itertuples()],
        "infeasible": a["infeasible"]})


def _param_headers(manifest: dict, params) -> dict[str, str]:
    """Column headers of the swept quantities: the name without its unit suffix and the unit
    (``moving_mass_kg`` -> ``moving mass [kg]``), else the unit the sweep stored for it."""
    from workbench.pipelines.figures.sweep import axis_label

    units = manifest.get("parameter_units") or {}
    out = {}
    for p in params:
        label, scale = axis_label(p)
        if scale != 1.0:  # (stiffness: the table keeps N/m)
            continue
        unit = str(units.get(p, ""))
        out[p] = label if "[" in label or unit in ("", "1", "-") else f"{label} [{unit}]"
    return out


def _sweep_section(v) -> Section:
    """A sweep version: pass rates per spec, the worst runs, the sensitivity ranking and the plots
    (violation probability against each parameter, the worst cases), all from its stored tables."""
    from workbench.pipelines.analysis.robustness import SPECS, runs_table
    from workbench.pipelines.figures.sweep import top_parameters, violation_figure, worst_cases_figure

    m = v.manifest
    sec = Section(f"{TITLES['sweep']} ({m.get('sweep', '')})", anchor=f"sweep-{v.info['id']}")
    _notes(sec, v)
    runs = runs_table(v.tables)
    params = [p for p in (m.get("parameters") or []) if p in runs.columns]
    n_infeasible = int((~runs["feasible"].astype(bool)).sum())
    sec.text(f"{m.get('samples')} samples ({m.get('sampler')} sampler) of {len(params)} quantities "
             f"({', '.join(params) or 'none'}) x {len(m.get('controllers') or [])} controllers "
             f"({', '.join(m.get('controllers') or [])}) x {len(m.get('scenarios') or [])} scenarios = "
             f"{len(runs)} closed-loop runs, judged against the spec of {m.get('spec_source', '?')}."
             + (f" {n_infeasible} runs could not start (the rig has no steady state at the preload) and are left "
                "out of the statistics." if n_infeasible else ""))
    sec.text("Specs: overshoot, settling, steady-state error (sse), the Tl/Tu envelope and no safety stop; "
             "'all' is every one of them. Each cell is the pass rate with its 95 % Wilson score interval.")
    rates = v.tables["pass_rates"]
    sec.heading("Pass rates per spec")
    rows = []
    for (controller, scenario), g in rates.groupby(["controller", "scenario"], sort=False):
        row: dict[str, Any] = {"controller": controller, "scenario": scenario, "runs": int(g["runs"].iloc[0])}
        for r in g.itertuples():
            row[f"{r.spec} [%]"] = _pct(r.pass_rate, r.ci_low, r.ci_high)
        rows.append(row)
    sec.table(pd.DataFrame(rows))
    sec.table(_sweep_overall(rates))
    sec.details(f"every pass-rate row ({len(rates)} rows of pass_rates.parquet)", styled_table(rates))

    worst = v.tables["worst_runs"]
    sec.heading("Worst runs (each reproducible: the sample's parameters and its noise seed)")
    if len(worst):
        shown = worst[["controller", "scenario", "sample", "seed", *[p for p in params if p in worst.columns]]].copy()
        shown["failed specs"] = [", ".join(sp for sp in SPECS if not bool(r[f"ok_{sp}"])) or "none"
                                 for r in worst.to_dict(orient="records")]
        shown["worst overshoot [%]"] = 100 * worst["overshoot_worst"]
        shown["worst settling [s]"] = worst["settling_time_worst_s"]
        shown["worst sse [%]"] = 100 * worst["sse_rel_worst"]
        shown["envelope excess [N]"] = worst["envelope_excess_worst_n"]
        shown["safety stop"] = worst["aborted"].replace("", "–")
        sec.table(shown.rename(columns=_param_headers(m, params)))
    sens = v.tables["sensitivity"]
    sec.heading("Sensitivity: the parameters ranked by |Spearman rank correlation| with each failure mode")
    srows = []
    if len(sens):
        for (controller, scenario, spec), g in sens.groupby(["controller", "scenario", "spec"], sort=False):
            ranked = g[np.isfinite(g["spearman_rho"].to_numpy(dtype=float))].sort_values(["rank", "parameter"])
            if not len(ranked):
                continue
            row = {"controller": controller, "scenario": scenario, "failure mode": spec,
                   "failures": f"{int(g['failures'].iloc[0])}/{int(g['runs'].iloc[0])}"}
            for j, r in enumerate(ranked.head(3).itertuples(), start=1):
                row[f"#{j}"] = f"{r.parameter} (ρ = {r.spearman_rho:+.2f}, p = {number(float(r.p_value), 2)})"
            srows.append(row)
    if srows:
        sec.table(pd.DataFrame(srows))
        sec.details(f"every rank correlation ({len(sens)} rows of sensitivity.parquet)", styled_table(sens))
    else:
        sec.text("No failure mode has both failures and passes: nothing to rank.")
    if params:
        x, *rest = top_parameters(sens, params, 2)
        y = rest[0] if rest else None
        for i, scenario in enumerate(dict.fromkeys(runs["scenario"])):
            sub = runs[runs["scenario"] == scenario]
            sec.heading(f"Scenario {scenario}")
            sec.figure(figure_png(partial(violation_figure, sub, params, scenario)),
                       f"{scenario}: the probability that a run violates any spec against each swept parameter "
                       "(quantile bins, each about the same number of runs; bars: 95 % Wilson intervals).",
                       fig_id=f"fig-sweep-violation-{i}")
            sec.figure(figure_png(partial(worst_cases_figure, sub, worst[worst["scenario"] == scenario], x, y)),
                       f"{scenario}: every run against the two most influential parameters ({x}"
                       f"{', ' + y if y else ''}); the worst runs are circled with their sample number.",
                       fig_id=f"fig-sweep-worst-{i}")
    return sec


def _generic_section(stage: str, v) -> Section:
    sec = Section(TITLES.get(stage, stage), anchor=f"{stage}-{v.info['id']}")
    _notes(sec, v)
    for name in v.manifest.get("report_tables", []) or []:
        df = v.tables.get(name)
        if df is not None:
            sec.heading(name)
            sec.table(df, good=_good(df))
    _stored_figures(sec, v)
    return sec


def _paper_section(lin: _Lineage) -> Section | None:
    """The only section in the seed paper's units: the identified parameters against its ranges."""
    ident = lin.last("identify")
    paper = ident.tables.get("paper") if ident is not None else None
    design = lin.last("design")
    if paper is None and design is None:
        return None
    sec = Section("Comparison with the seed paper (the paper's units)", anchor="paper")
    if paper is not None:
        sec.text("The identified gain in the paper's unit (daN per unit duty) and the time constants against "
                 "the ranges the paper reports (its section 4.1).")
        sec.table(paper, units={"K1_paper_units": "daN/duty", "K1_std": "daN/duty", "Tp1_std": "s",
                                "Tp2_std": "s", "stiffness_kN_per_m": "kN/m"})
    if design is not None and design.manifest.get("paper_failed_specs") is not None:
        failed = design.manifest["paper_failed_specs"]
        sec.text("The paper's published G and F checked over this family: " +
                 ("every spec holds." if not failed else "fail " + ", ".join(failed) + "."))
    return sec


def report_html(store: Store, ref: str, step: Callable[[str], object] | None = None) -> str:
    """The report of ``ref`` and its lineage as one HTML page. ``step(name)``, when given, is
    called as each part begins (the summary, each stage's sections, the paper comparison)."""
    import matplotlib

    # the figures stay open until the page is rendered (and drawn side by side): no warning for that
    with matplotlib.rc_context({"figure.max_open_warning": 0}):
        return _report_html(store, ref, step or (lambda name: None))


def _report_html(store: Store, ref: str, step: Callable[[str], object]) -> str:
    vid = store.resolve(ref)
    lin = _Lineage(store, vid)
    step("summary")
    sections = [_summary(lin)]
    for stage in ORDER:
        vs = lin.by_stage.get(stage)
        if not vs:
            continue
        step(stage)
        if stage == "acquire":
            sections.append(_acquire_section(vs))
            continue
        for v in vs:
            if stage == "identify":
                sections.append(_identify_section(v, lin))
            elif stage == "design":
                sections.append(_design_section(v, lin))
            elif stage == "validate":
                sections.append(_validate_section(v))
            elif stage == "identify_import":
                sections.append(_import_section(v))
            elif stage == "sweep":
                sections.append(_sweep_section(v))
            else:
                sections.append(_generic_section(stage, v))
    step("paper comparison")
    paper = _paper_section(lin)
    if paper is not None:
        sections.append(paper)
    lineage_sec = Section("Lineage and reproducibility", anchor="lineage")
    lineage_sec.text("Every version below is content-addressed: re-running the same stage with the same "
                     "inputs, parameters and code gives the same id.")
    lineage_sec.table(pd.DataFrame([{"stage": v.info["stage"], "id": v.info["id"], "status": v.info["status"],
                                     "code": v.info.get("code_version", ""), "created": str(v.info.get("created", ""))}
                                    for v in lin.versions]))
    sections.append(lineage_sec)
    head = lin.by_id.get(vid) or store.load(vid)
    info: dict[str, Any] = head.info
    return render(f"workbench report — {vid}", sections,
                  subtitle=f"stage {info['stage']}, status {info['status']}")
