"""The HTML of ``workbench report ID``: one self-contained file covering the whole lineage of a version.

The report stage (:mod:`workbench.pipelines.stages.report`) stores it and exports it. Figures are the PNG artefacts each stage stored (listed with their
captions in the stage's manifest under ``figures``), embedded as data URIs.
"""

from __future__ import annotations

import json
import logging
from pathlib import Path
from typing import TYPE_CHECKING

import pandas as pd

from workbench.pipelines.report.html import Section, render

if TYPE_CHECKING:
    from workbench.datasets import Store

log = logging.getLogger(__name__)

STAGE = "report"
ORDER = ("acquire", "identify", "identify_import", "design", "validate", "energy")
TITLES = {
    "acquire": "Experiments (PRBS acquisition)",
    "identify": "Identified models, uncertainty and the plant family",
    "identify_import": "Models identified from an imported record",
    "design": "QFT design: bounds, loop, prefilter and verification",
    "validate": "Validation on set-point ladders: QFT against PID",
    "energy": "Energy: hybrid actuator against a valve-controlled system",
}


def _figures(section: Section, version) -> None:
    for name, caption in (version.manifest.get("figures") or {}).items():
        path = version.files.get(name)
        if path is not None:
            section.figure(Path(path).read_bytes(), caption)


def _acquire_section(versions) -> Section:
    sec = Section(TITLES["acquire"])
    rows = []
    for v in versions:
        m = v.manifest
        exp = m.get("experiment", {})
        rows.append({
            "version": v.info["id"], "label": m.get("label", ""), "status": v.info["status"],
            "stiffness kN/m": exp.get("stiffness_n_per_m", float("nan")) / 1e3,
            "samples": m.get("n_samples"), "late": m.get("n_late"), "missing": m.get("n_missing"),
            "rig": m.get("rig_id", ""),
        })
    sec.text("One PRBS experiment per environment stiffness; recordings are MCAP files (open them in "
             "Foxglove), samples are parquet tables.")
    sec.table(pd.DataFrame(rows))
    return sec


def _table_section(stage: str, v) -> Section:
    sec = Section(TITLES.get(stage, stage))
    for note in v.manifest.get("notes", []) or []:
        sec.note(str(note))
    for name in v.manifest.get("report_tables", []) or []:
        df = v.tables.get(name)
        if df is not None:
            sec.raw(f"<h3>{name}</h3>")
            sec.table(df)
    for name in v.manifest.get("report_json", []) or []:
        obj = v.json.get(name)
        if obj is not None:
            sec.raw(f"<h3>{name}</h3><pre>{json.dumps(obj, indent=1)[:6000]}</pre>")
    _figures(sec, v)
    return sec


def report_html(store: Store, ref: str) -> str:
    vid = store.resolve(ref)
    lineage = store.lineage(vid)
    ids = list(dict.fromkeys([*reversed(list(lineage["id"])), vid])) if len(lineage) else [vid]
    loaded = [store.load(i) for i in ids]
    by_stage: dict[str, list] = {}
    for v in loaded:
        by_stage.setdefault(v.info["stage"], []).append(v)
    sections = []
    for stage in ORDER:
        vs = by_stage.get(stage)
        if not vs:
            continue
        if stage == "acquire":
            sections.append(_acquire_section(vs))
        else:
            for v in vs:
                sections.append(_table_section(stage, v))
    lineage_sec = Section("Lineage and reproducibility")
    lineage_sec.text("Every version below is content-addressed: re-running the same stage with the same "
                     "inputs, parameters and code gives the same id.")
    lineage_sec.table(pd.DataFrame([{"stage": v.info["stage"], "id": v.info["id"], "status": v.info["status"],
                                     "code": v.info.get("code_version", ""), "created": str(v.info.get("created", ""))}
                                    for v in loaded]))
    sections.append(lineage_sec)
    head = store.load(vid)
    return render(f"workbench report — {vid}", sections,
                  subtitle=f"stage {head.info['stage']}, status {head.info['status']}")
