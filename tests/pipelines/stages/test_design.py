"""The design stage through the CLI: the paper's own problem, `design check`, bad input."""

from __future__ import annotations

import json

import pytest
from typer.testing import CliRunner

from workbench.datasets import Store
from workbench.pipelines.cli.app import app

ENV = {"COLUMNS": "250"}


def test_design_check_of_the_papers_controller_reports_what_it_finds(tmp_path):
    res = CliRunner(env=ENV).invoke(app, ["--store", str(tmp_path), "design", "check", "--json"])
    report = json.loads(res.stdout)
    rows = {r["spec"]: r for r in report["rows"]}
    assert {"robust_stability", "sensitivity", "closed_loop_stability", "step_envelope"} <= set(rows)
    # exit code 3 exactly when some checked spec fails, and then the report says which
    failed = [r for r in report["rows"] if r["checked"] and not r["passed"]]
    assert res.exit_code == (3 if failed else 0)
    assert report["passed"] == (not failed)
    assert report["n_omega"] >= 500
    assert rows["closed_loop_stability"]["passed"], "the paper's loop is stable over its own box"


@pytest.fixture(scope="module")
def paper_design(tmp_path_factory):
    root = tmp_path_factory.mktemp("store")
    res = CliRunner(env=ENV).invoke(app, ["--store", str(root), "design", "paper"])
    assert res.exit_code == 0, res.output
    return Store(root), res.stdout.split()[0], res.stderr


def test_the_design_shows_its_progress_step_by_step(paper_design):
    from workbench.pipelines.stages.design import DESIGN_STEPS

    _store, _vid, stderr = paper_design
    lines = [ln for ln in stderr.splitlines() if ln.startswith("design: ")]
    shown = [ln.split("design: ", 1)[1].rsplit(" ", 3)[0].rstrip("━ ") for ln in lines]
    steps = [s for s in shown if not s.startswith("loop shaping ")]
    assert steps == ["templates", "bounds", "loop shaping", "prefilter", "check"] == list(DESIGN_STEPS)
    assert "loop shaping round 1: search" in shown and "loop shaping round 1: check" in shown
    assert all("100/100" in ln for ln in lines)  # every step ran to its end


def test_the_engine_redoes_the_papers_design_and_it_passes_the_check(paper_design):
    store, vid, _stderr = paper_design
    v = store.load(vid)
    assert v.manifest["passed"], v.manifest["failed_specs"]
    check = v.json["check"]
    assert check["passed"] and check["n_omega"] >= 500
    comparison = v.tables["comparison"].set_index("controller")
    assert comparison.loc["designed", "passed"]
    assert comparison.loc["designed", "noise_rms_gain_duty_per_n"] > 0
    bounds = v.tables["bounds"]
    assert {"omega_rad_s", "phase_deg", "spec", "lo_db", "hi_db"} <= set(bounds.columns)
    assert set(bounds["omega_rad_s"].unique()) >= {0.01, 0.05, 0.1, 0.5, 1.0, 5.0, 10.0, 50.0, 100.0}
    ctrl = v.json["controller"]
    assert ctrl["ts_s"] == 0.01 and ctrl["G"]["discrete"]["b"] and ctrl["F"]["discrete"]["a"][0] == 1.0
    # what the report draws the design's figures from (the stage draws none itself)
    assert {"templates.parquet", "bounds.parquet", "nominal.parquet", "controller.json", "spec.json"} <= set(v.files)
    assert not any(name.endswith(".png") for name in v.files)


def test_design_check_of_a_designed_controller_passes(paper_design):
    store, vid, _stderr = paper_design
    res = CliRunner(env=ENV).invoke(app, ["--store", str(store.root), "design", "check", "--controller", vid,
                                          "--json"])
    assert res.exit_code == 0, res.output
    assert json.loads(res.stdout)["passed"]


def test_unknown_structure_and_missing_spec(tmp_path):
    runner = CliRunner(env=ENV)
    res = runner.invoke(app, ["--store", str(tmp_path), "design", "paper", "--structure", "lqg"])
    assert res.exit_code == 1 and "lqg" in res.output and "pid_lead" in res.output
    res = runner.invoke(app, ["--store", str(tmp_path), "design", "paper", "--spec", str(tmp_path / "nope.toml")])
    assert res.exit_code == 1 and "no such file" in res.output
    bad = tmp_path / "spec.toml"
    bad.write_text("omegas_rad_s = [1.0, 10.0]\nrobust_stabilty_m = 1.3\n")
    res = runner.invoke(app, ["--store", str(tmp_path), "design", "paper", "--spec", str(bad)])
    assert res.exit_code == 1 and "robust_stabilty_m" in res.output
