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


def test_the_report_command_shows_its_progress_part_by_part(tmp_path, populate):
    from typer.testing import CliRunner

    from workbench.pipelines.cli.app import app

    _acq, _idn, dsg = populate(tmp_path)
    res = CliRunner().invoke(app, ["--store", str(tmp_path), "report", dsg, "--out", str(tmp_path / "out")],
                             env={"COLUMNS": "200"})
    assert res.exit_code == 0, res.output
    parts = [ln.split("report: ", 1)[1].split("━", 1)[0].strip()
             for ln in res.stderr.splitlines() if ln.startswith("report: ")]
    assert parts[:4] == ["summary", "acquire", "identify", "design"] and parts[-1] == "paper comparison", res.stderr
    # a cache hit computes nothing, so it shows no parts
    again = CliRunner().invoke(app, ["--store", str(tmp_path), "report", dsg, "--out", str(tmp_path / "out")])
    assert again.exit_code == 0 and "report: " not in again.stderr
