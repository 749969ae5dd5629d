"""The identify stage: a process model with uncertainty per experiment, and the plant family.

For each acquisition: the P2 model (output-error fit with estimated initial state), its
nonparametric frequency response at the PRBS harmonics and the consistency of the two; then a joint
fit over all experiments, the chi-square test of whether they differ, and the family (envelope box
in K, T1, T2 at the stated confidence, nominal plant, sample set) that the design stage uses.
Writes ``models.parquet``, ``frf.parquet``, ``family.json``, ``paper.parquet`` (the comparison with
the seed paper's ranges, in its units) and the figures (the paper's Figs. 10 and 11).
"""

from __future__ import annotations

import hashlib
import logging
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from workbench.pipelines.config.campaign import IdentifyOptions
from workbench.pipelines.errors import PipelineError
from workbench.pipelines.figures.png import figure_png
from workbench.pipelines.stages.engine import Artefacts, Stage, StageResult, execute, steps

if TYPE_CHECKING:
    import pandas as pd

    from workbench.datasets import Store

log = logging.getLogger(__name__)

STAGE = "identify"
#: The stage of an identification of an imported record without a plant family: it never becomes
#: ``latest:identify`` (what ``workbench design latest:identify`` needs); ``latest:identify_import``.
#: An import with ``--family-confidence`` carries a family and is an ``identify`` version instead.
IMPORT_STAGE = "identify_import"
MODEL_STRUCTURES = ("P1", "P2", "P2D", "P2Z", "P2U")
STAGE_DEF = Stage(STAGE, __name__)
IMPORT_STAGE_DEF = Stage(IMPORT_STAGE, __name__)


def _experiment(store: Store, ref: str):
    """(id, label, stiffness, u, y, ts_s, period_samples) of one acquisition version."""
    import numpy as np

    from workbench.ident import align_rig_convention

    vid = store.resolve(ref)
    v = store.load(vid)
    if v.info["stage"] != "acquire":
        raise PipelineError(f"{vid} is a {v.info['stage']} version; identify takes acquisitions")
    if v.info["status"] != "complete":
        raise PipelineError(f"{vid} is {v.info['status']} ({v.info.get('reason', '')}); identify only complete "
                            "experiments")
    m = v.manifest
    samples = v.tables["samples"]
    u, y = align_rig_convention(samples["duty"].to_numpy(), samples["force_n"].to_numpy())
    ts_s = float(m["ts_s"])
    prbs = m["experiment"]["prbs"]
    period = int(round((2 ** prbs["n_bits"] - 1) * prbs["bit_period_s"] / ts_s))
    # the PRBS spectrum has its first null at 2 pi / Tb: lines above it carry little input power
    omega_max = 2 * np.pi / prbs["bit_period_s"]
    return vid, m["label"], float(m["experiment"]["stiffness_n_per_m"]), u, y, ts_s, (period, omega_max)


def paper_table(models_df: pd.DataFrame) -> pd.DataFrame:
    """The identified K1, Tp1, Tp2 in the paper's units next to the paper's ranges (section 4.1)."""
    import pandas as pd

    from workbench.design import paper

    k_lo, k_hi = paper.PAPER_K1_RANGE
    t1_lo, t1_hi = paper.PAPER_TP1_RANGE_S
    t2_lo, t2_hi = paper.PAPER_TP2_RANGE_S
    rows = []
    for _, r in models_df.iterrows():
        k1 = float(paper.plant_gain_si_to_paper(r["k"]))
        rows.append({
            "label": r["label"], "stiffness_kN_per_m": r["stiffness_n_per_m"] / 1e3,
            "K1_paper_units": k1, "K1_std": float(paper.plant_gain_si_to_paper(r["k_std"])),
            "K1_in_paper_range": bool(k_lo <= k1 <= k_hi),
            "Tp1_s": r["t1_s"], "Tp1_std": r["t1_s_std"], "Tp1_in_paper_range": bool(t1_lo <= r["t1_s"] <= t1_hi),
            "Tp2_s": r["t2_s"], "Tp2_std": r["t2_s_std"], "Tp2_in_paper_range": bool(t2_lo <= r["t2_s"] <= t2_hi),
            "fit_percent": r["fit_percent"],
        })
    return pd.DataFrame(rows)


def identify(store: Store, acq_refs: list[str], options: IdentifyOptions, *, force: bool = False,
             progress_factory=None) -> StageResult:
    """Identify every acquisition of ``acq_refs`` and build the family; one store version.

    ``progress_factory`` (see :mod:`workbench.pipelines.stages.engine`) gets one progress line per
    step: each experiment (by its label), the joint fit and family. The figures (the fits with their
    residual tests, the FRF: the paper's Figs. 10 and 11) are drawn by the report from the stored
    tables, not here."""
    ids = [store.resolve(r) for r in acq_refs]
    if len(set(ids)) != len(ids):
        raise PipelineError(f"an acquisition is listed twice: {ids}")
    params = {"structure": options.structure, "confidence": options.confidence}
    return execute(store, STAGE_DEF, params, ids, lambda: _compute(store, ids, options, progress_factory),
                   force=force)


def _compute(store: Store, ids: list[str], options: IdentifyOptions, progress_factory=None) -> Artefacts:
    with steps(progress_factory, "identify") as step:
        return _identify(store, ids, options, step)


def _identify(store: Store, ids: list[str], options: IdentifyOptions, step) -> Artefacts:
    import pandas as pd

    from workbench.ident import Family, check_consistency, fit_joint, fit_p2, frf_prbs, track_plant

    exps = [_experiment(store, i) for i in ids]
    exps.sort(key=lambda e: e[2])  # by stiffness
    models, frfs, extra, consistency = [], [], [], []
    for vid, label, _k, u, y, ts_s, (period, omega_max) in exps:
        step(f"experiment {label}")
        m = fit_p2(u, y, ts_s, structure="P2", label=label)
        f = frf_prbs(u, y, ts_s, period, discard_periods=1, max_omega_rad_s=omega_max, label=label)
        c = check_consistency(m, f)
        models.append(m)
        frfs.append(f)
        # the plant tracked through the recording (filterpy KF): did it drift during the experiment?
        track = track_plant(u, y, ts_s)
        consistency.append({"label": label, "acquisition": vid, **_consistency_row(c),
                            "drift_detected": bool(track.drift_detected),
                            "drift_time_s": float(track.drift_time_s), "tracked_t2_ref_s": float(track.t2_ref_s)})
        if track.drift_detected:
            log.warning("identify %s: the plant drifted during the experiment (from t = %.1f s)", label,
                        track.drift_time_s)
        if options.structure != "P2":
            extra.append(fit_p2(u, y, ts_s, structure=options.structure, label=label))
        log.info("identify %s: K %.0f N/duty, T1 %.3f s, T2 %.2f s, fit %.1f %%", label, m.k, m.t1_s, m.t2_s,
                 m.fit_percent)
    step("joint fit and family")
    family = Family.from_models(models, labels=[e[1] for e in exps], stiffness_n_per_m=[e[2] for e in exps],
                                frfs=frfs, confidence=options.confidence, std_kind="robust")
    joint = fit_joint([(e[3], e[4]) for e in exps], exps[0][5], structure="P2", label="joint") if len(exps) > 1 \
        else None
    models_df = family.models_table()
    models_df["acquisition"] = [e[0] for e in exps]
    ptable = paper_table(models_df)
    fam = family.to_dict()
    fam["acquisitions"] = [e[0] for e in exps]
    art = Artefacts()
    art.table("models", models_df, units={"stiffness_n_per_m": "N/m", "k": "N/duty", "k_std": "N/duty",
                                              "t1_s": "s", "t1_s_std": "s", "t2_s": "s", "t2_s_std": "s",
                                              "td_s": "s", "tz_s": "s", "t_sum_s": "s", "t_prod_s2": "s^2",
                                              "fit_percent": "%", "noise_std": "N", "ts_s": "s"})
    art.table("frf", family.frf_table(), units={"omega_rad_s": "rad/s", "mag_db": "dB", "phase_deg": "deg",
                                                    "stiffness_n_per_m": "N/m"})
    art.table("paper", ptable, units={"stiffness_kN_per_m": "kN/m", "K1_paper_units": "daN/duty",
                                          "Tp1_s": "s", "Tp2_s": "s", "fit_percent": "%"})
    art.table("consistency", pd.DataFrame(consistency), units={})
    if extra:
        art.table("structure_" + options.structure, _models_df(extra), units={})
    art.json["family"] = fam
    art.manifest.update({
        "acquisitions": ids,
        "envelope": fam["envelope"],
        "nominal_params": fam["nominal_params"],
        "merge": fam["merge"],
        "joint": None if joint is None else joint.to_dict(),
        "report_tables": ["paper", "models", "consistency"],
        "notes": _notes(models, fam, consistency),
    })
    return art


def _consistency_row(c) -> dict:
    import numpy as np

    out = {}
    for key in ("verdict", "n_lines", "n_exceed", "expected_exceed", "p_value", "variance_source"):
        v = getattr(c, key)
        out[key] = v if isinstance(v, str | bool | int) else float(v)
    out["median_relative_error"] = float(np.median(np.abs(c.relative_error))) if c.n_lines else float("nan")
    return out


def _models_df(models) -> pd.DataFrame:
    import pandas as pd

    nan = float("nan")
    return pd.DataFrame([{"label": m.label, "structure": m.structure, "k": m.k, "t1_s": m.t1_s, "t2_s": m.t2_s,
                          "td_s": m.td_s, "tz_s": m.tz_s, "zeta": m.zeta, "wn_rad_s": m.wn_rad_s,
                          "k_std": m.std.get("k", nan), "t1_s_std": m.std.get("t1_s", nan),
                          "t2_s_std": m.std.get("t2_s", nan), "td_s_std": m.std.get("td_s", nan),
                          "fit_percent": m.fit_percent, "aic": m.aic, "bic": m.bic,
                          "warnings": "; ".join(m.warnings)} for m in models])


def _notes(models, fam, consistency=()) -> list[str]:
    notes = []
    for c in consistency:
        if c.get("drift_detected"):
            notes.append(f"{c['label']}: the recursive estimator flags a drift of the slow time constant from "
                         f"t = {c['drift_time_s']:.1f} s: the environment may have changed during the experiment.")
    for m in models:
        for w in m.warnings:
            notes.append(f"{m.label}: {w}")
    merge = fam.get("merge")
    if merge:
        notes.append(f"Chi-square test of whether the experiments differ: chi2 = {merge['chi2']:.1f} with "
                     f"{merge['dof']} dof, p = {merge['p_value']:.3g}: {merge['verdict']}.")
    return notes


@dataclass(frozen=True)
class ImportOptions:
    """How an external record is read, split and turned into a family (``identify --import``).

    ``input_col``/``output_col``: columns, variables or MCAP channels (``channel:field``);
    ``time_col``: the time column (None: ``ts_s`` must be given, or the file is an MCAP);
    ``estimate``/``validate``: ``START:STOP`` ranges (:func:`~workbench.pipelines.io.records.parse_split`;
    None: the whole record, and validation on the estimation part); ``family_confidence``: build a
    plant family at that confidence from the P2 model's covariance (None: no family).
    """

    input_col: str
    output_col: str
    ts_s: float | None = None
    time_col: str | None = None
    time_tolerance: float = 0.01
    resample: bool = False
    estimate: str | None = None
    validate: str | None = None
    detrend: bool = True
    family_confidence: float | None = None


def identify_import(store: Store, path: Path, imp: ImportOptions, *, options: IdentifyOptions,
                    force: bool = False) -> StageResult:
    """Identify an external record (CSV, .dat, .mat, parquet, MCAP) through the same fitting code.

    The record is read (:func:`~workbench.pipelines.io.records.read_record`: time base checked,
    resampled only on request), cut into the estimation and validation parts, and every structure
    of :data:`MODEL_STRUCTURES` is fitted on the estimation part and compared by AIC; the requested
    one is the headline model. With ``imp.detrend`` the estimation part's means of input and output
    are removed from the whole record first (MATLAB's ``detrend(z, 0)``, what users of ``procest``
    do with such records). On the validation part each model is simulated (MATLAB ``compare``:
    initial state and offset re-estimated, the plant fixed) and the headline model's residuals are
    tested (MATLAB ``resid``); ``compare`` and ``resid`` are stored as tables and drawn.

    Without ``imp.family_confidence`` the version's stage is :data:`IMPORT_STAGE`: it carries no
    family, so ``latest:identify`` stays on the last identification that does. With it the P2
    model becomes a plant family (the box ``estimate -/+ z std`` at that confidence, the same
    ``family.json`` the identify stage writes) and the version is an ``identify`` version: it
    moves ``latest:identify`` and ``workbench design`` takes it.
    """
    from workbench.pipelines.io.records import RecordError, parse_split, read_record

    path = Path(path)
    if imp.family_confidence is not None:
        if not 0.0 < imp.family_confidence < 1.0:
            raise PipelineError(f"--family-confidence {imp.family_confidence!r} is not allowed: expected "
                                "0 < confidence < 1")
        if options.structure != "P2":
            raise PipelineError(f"--family-confidence needs --structure P2 (the plant family is a box in K, T1, "
                                f"T2), not {options.structure}")
    if imp.ts_s is not None and not imp.ts_s > 0:
        raise PipelineError(f"--ts-s {imp.ts_s!r} is not allowed: expected a sample period > 0 s")

    def col(c: str) -> str | int:
        return int(c) if c.isdigit() else c

    rec = read_record(path, input_col=col(imp.input_col), output_col=col(imp.output_col), ts_s=imp.ts_s,
                      time_col=None if imp.time_col is None else col(imp.time_col),
                      time_tolerance=imp.time_tolerance, resample=imp.resample)
    if rec.ts_s is None:
        raise PipelineError(f"{path}: no sample period: give --ts-s, or --time COL (an MCAP record carries its "
                            "own time)")
    n = rec.u.size
    est = parse_split(imp.estimate, n, rec.ts_s, option="--estimate") if imp.estimate else (0, n)
    val = parse_split(imp.validate, n, rec.ts_s, option="--validate") if imp.validate else None
    if val is not None and imp.estimate is None:
        raise RecordError("--validate", "needs --estimate (the part the model is fitted on)")
    digest = hashlib.sha256(path.read_bytes()).hexdigest()
    params = {"source": "import", "file_sha256": digest, "file_name": path.name, "input_col": str(imp.input_col),
              "output_col": str(imp.output_col), "ts_s": rec.ts_s, "time_col": imp.time_col,
              "time_tolerance": imp.time_tolerance, "resample": imp.resample, "estimate": list(est),
              "validate": None if val is None else list(val), "structure": options.structure,
              "detrend": imp.detrend, "family_confidence": imp.family_confidence}
    stage = STAGE_DEF if imp.family_confidence is not None else IMPORT_STAGE_DEF
    return execute(store, stage, params, [], lambda: _compute_import(path, digest, rec, est, val, imp, options),
                   force=force, label=path.name)


def _compute_import(path: Path, digest: str, rec, est: tuple[int, int], val: tuple[int, int] | None, imp: ImportOptions,
                    options: IdentifyOptions) -> Artefacts:
    import numpy as np
    import pandas as pd

    from workbench.ident import Family, fit_p2, residual_test, select_structure
    from workbench.pipelines.figures.ident import plot_compare, plot_fit

    ts_s = float(rec.ts_s)
    u, y = np.asarray(rec.u, dtype=float), np.asarray(rec.y, dtype=float)
    e0, e1 = est
    if imp.detrend:
        u, y = u - u[e0:e1].mean(), y - y[e0:e1].mean()
    u_est, y_est = u[e0:e1], y[e0:e1]
    v0, v1 = val if val is not None else est
    u_val, y_val = u[v0:v1], y[v0:v1]
    fits = []
    for s in MODEL_STRUCTURES:
        try:
            fits.append(fit_p2(u_est, y_est, ts_s, structure=s, label=s))
        except Exception as exc:  # noqa: BLE001 - a structure that does not fit is reported, not fatal
            log.warning("%s: %s does not fit: %s", path.name, s, exc)
    if not fits:
        raise PipelineError(f"{path}: no structure could be fitted")
    best = select_structure(fits, "aic")
    head = next((m for m in fits if m.structure == options.structure), best)
    compared = {m.structure: m.compare(u_val, y_val, initial="estimate") for m in fits}
    table = _models_df(fits)
    table["preferred_by_aic"] = table["structure"] == best.structure
    table["validation_fit_percent"] = [compared[m.structure][0] for m in fits]
    fit_val, y_sim = compared[head.structure]
    res = residual_test(y_val - y_sim, u_val, max_lag=25)
    t_val = np.arange(v0, v1) * ts_s
    compare_df = pd.DataFrame({"sample": np.arange(v0, v1), "t_s": t_val, "u": u_val, "y": y_val,
                               "y_simulated": y_sim, "residual": y_val - y_sim})
    m = res.max_lag
    resid_df = pd.concat([
        pd.DataFrame({"test": "autocorrelation", "lag": np.arange(1, m + 1), "value": np.asarray(res.autocorr),
                      "band": res.auto_band}),
        pd.DataFrame({"test": "input cross-correlation", "lag": np.arange(-m, m + 1), "value": np.asarray(res.xcorr),
                      "band": res.xcorr_band}),
    ], ignore_index=True)
    resid_df["outside"] = np.abs(resid_df["value"]) > resid_df["band"]
    on = "validation" if val is not None else "estimation"
    summary = pd.DataFrame([{
        "structure": head.structure, "estimate": f"{e0}:{e1}", "validate": f"{v0}:{v1}", "compared_on": on,
        "estimation_fit_percent": head.fit_percent, "validation_fit_percent": fit_val,
        "resid_auto_n_outside": res.auto_n_outside, "resid_auto_band": res.auto_band,
        "resid_xcorr_n_outside": res.xcorr_n_outside, "resid_xcorr_band": res.xcorr_band,
        "n_lags": m, "n_validation": v1 - v0}])
    label = f"{path.name}: {head.structure} (AIC prefers {best.structure}), {on} fit {fit_val:.1f} %"
    art = Artefacts(label=label)
    art.table("models", table, units={"k": "", "t1_s": "s", "t2_s": "s", "td_s": "s", "tz_s": "s", "t1_s_std": "s",
                                      "t2_s_std": "s", "td_s_std": "s", "fit_percent": "%",
                                      "validation_fit_percent": "%"})
    art.table("compare", compare_df, units={"t_s": "s", "u": rec.input_col, "y": rec.output_col,
                                            "y_simulated": rec.output_col, "residual": rec.output_col})
    art.table("resid", resid_df, units={"lag": "samples"})
    art.table("validation", summary, units={"estimation_fit_percent": "%", "validation_fit_percent": "%"})
    art.json["model"] = head.to_dict()
    art.figure("fig_fit.png", figure_png(plot_fit(head, u_est, y_est, y_label=f"output ({rec.output_col})")),
               f"{path.name}: measured against simulated on the estimation part {e0}:{e1} ({head.structure})")
    art.figure("fig_compare.png", figure_png(plot_compare(head, t_val, y_val, y_sim, res, fit_val,
                                                          y_label=f"output ({rec.output_col})", part=on)),
               f"{path.name}: {head.structure} simulated on the {on} part {v0}:{v1} (MATLAB compare, fit "
               f"{fit_val:.1f} %) and its residual tests with 99 % bands (MATLAB resid)")
    notes = list(head.warnings)
    if val is None:
        notes.append("No --validate part: the compare fit and the residual tests are on the estimation data.")
    elif max(e0, v0) < min(e1, v1):
        notes.append(f"The validation part {v0}:{v1} overlaps the estimation part {e0}:{e1}.")
    record = {"file": str(path), "input": rec.input_col, "output": rec.output_col, "ts_s": ts_s,
              "time_source": rec.time_source, "jitter_s": rec.jitter_s, "resampled": rec.resampled,
              "aligned": rec.aligned, "n_read": rec.n_read, "n_samples": int(u.size)}
    if rec.resampled:
        notes.append(f"The time base (jitter {rec.jitter_s:.3g} s) was resampled onto a uniform {ts_s:g} s grid.")
    art.manifest.update({"file": str(path), "record": record, "preferred_by_aic": best.structure,
                         "headline": head.structure, "detrended": imp.detrend,
                         "estimate": [e0, e1], "validate": [v0, v1], "compared_on": on,
                         "compare_fit_percent": fit_val,
                         "failed_structures": sorted(set(MODEL_STRUCTURES) - {m.structure for m in fits}),
                         "report_tables": ["validation", "models"], "notes": notes})
    if imp.family_confidence is not None:
        p2 = next(m for m in fits if m.structure == "P2")
        family = Family.from_models([p2], labels=[path.name], confidence=imp.family_confidence, std_kind="robust")
        fam = family.to_dict()
        fam["acquisitions"] = []
        fam["meta"] = {"source": "import", "file": path.name, "file_sha256": digest, "estimate": [e0, e1]}
        art.json["family"] = fam
        art.manifest.update({"source": "import", "acquisitions": [], "envelope": fam["envelope"],
                             "nominal_params": fam["nominal_params"], "merge": None})
        notes.append(f"Plant family: the P2 model's {100 * imp.family_confidence:g} % box (estimate -/+ "
                     f"{family.z:.3g} robust std) in K, T1, T2; `workbench design` takes this version.")
    return art
