"""The report of versions whose artefacts are partial (the small populated store): it is built,
the summary comes first, nothing raises on a family without members or a controller without G."""

from __future__ import annotations

from workbench.datasets import Store
from workbench.pipelines.report.build import report_html
from workbench.pipelines.stages import STAGE_PREFIXES


def test_report_of_partial_versions(tmp_path, populate):
    acq, idn, dsg = populate(tmp_path)
    store = Store(tmp_path, stage_prefixes=STAGE_PREFIXES)
    for ref in (acq[0], idn, dsg):
        html = report_html(store, ref)
        assert html.index('id="summary"') < html.index('id="lineage"')
        assert "Nothing to summarise" in html or ref != acq[0]
    assert "Lineage" in report_html(store, dsg) and idn in report_html(store, dsg)
