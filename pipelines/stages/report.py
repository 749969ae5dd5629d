"""The report stage: one self-contained HTML file covering the whole lineage of a version.

The report is itself a store version (stage ``report``, artefact ``report.html``; a cache hit
when nothing upstream changed) and is also exported to ``<store>/reports/<id>.html`` so that a
person can open it by name. The HTML is assembled by :mod:`workbench.pipelines.report.build`: a
summary first (identified, designed, validated, whether each spec holds), one section per stage
with the figures drawn from the stored artefacts, the comparison with the seed paper, the lineage.
"""

from __future__ import annotations

import logging
import shutil
from pathlib import Path
from typing import TYPE_CHECKING

from workbench.pipelines.stages.engine import Artefacts, ProgressFactory, Stage, StageResult, execute, steps

if TYPE_CHECKING:
    from workbench.datasets import Store

log = logging.getLogger(__name__)

STAGE = "report"
STAGE_DEF = Stage(STAGE, __name__)


def _compute(store: Store, vid: str, progress_factory: ProgressFactory | None = None) -> Artefacts:
    from workbench.pipelines.report.build import report_html

    art = Artefacts()
    with steps(progress_factory, "report") as step:
        art.files["report.html"] = report_html(store, vid, step=lambda name: step(name, 0.0)).encode()
    art.manifest["of"] = vid
    return art


def build_report(store: Store, ref: str, *, force: bool = False, out_dir: Path | None = None,
                 progress_factory: ProgressFactory | None = None) -> tuple[StageResult, Path]:
    """Build (or find) the report version of ``ref`` and export it; returns (result, html path).
    ``progress_factory``: one progress line per part of the report while it is built."""
    vid = store.resolve(ref)
    result = execute(store, STAGE_DEF, {"of": vid}, [vid], lambda: _compute(store, vid, progress_factory),
                     force=force)
    src = store.artefact_path(result.id, "report.html")
    out_dir = Path(out_dir) if out_dir is not None else Path(store.root) / "reports"
    out_dir.mkdir(parents=True, exist_ok=True)
    dst = out_dir / f"{vid}.html"
    if not dst.exists() or dst.stat().st_size != Path(src).stat().st_size:
        shutil.copyfile(src, dst)
    log.info("report of %s: %s", vid, dst)
    return result, dst
