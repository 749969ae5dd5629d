"""Validation faults: a controller that destabilises the rig stops on the safety supervisor."""

from __future__ import annotations

import pytest
from typer.testing import CliRunner

from workbench.datasets import Store
from workbench.design import controller_dict
from workbench.design.paper import paper_f, paper_g
from workbench.pipelines.cli.app import app

SCENARIO = """
[[scenario]]
name = "step_50kN"
stiffness_n_per_m = 50000.0
preload_n = 3000.0
levels_n = [2000.0]
step_duration_s = 3.0
lead_s = 0.0
noise = false
"""


def _design_version(store: Store, G, F, tag: str) -> str:
    """A design version holding ``controller.json`` and the paper spec, as the design stage writes them."""
    from workbench.design.paper import paper_spec

    with store.draft("design", {"test": tag}, [], "test") as d:
        d.write_json("controller", controller_dict(G, F, 0.01))
        d.write_json("spec", paper_spec().to_dict())
    return d.id


@pytest.fixture()
def scenarios(tmp_path):
    f = tmp_path / "scenarios.toml"
    f.write_text(SCENARIO)
    return f


def test_unstable_controller_stops_on_the_supervisor(tmp_path, scenarios):
    # positive feedback: after the step down the error is negative, so the duty rises and the force
    # runs away upwards until the supervisor's force limit (1.25 x the largest set-point + 500 N)
    store = Store(tmp_path / "store")
    vid = _design_version(store, -paper_g(), paper_f(), "unstable")  # positive feedback
    res = CliRunner(env={"COLUMNS": "250"}).invoke(
        app, ["--store", str(tmp_path / "store"), "-q", "validate", vid, "--scenarios", str(scenarios),
              "--baselines", ""])
    assert res.exit_code == 4, res.output
    assert "aborted" in res.output and "limit" in res.output
    store = Store(tmp_path / "store")
    cat = store.catalog(stage="validate")
    (row,) = cat.itertuples()
    assert row.status == "aborted"
    v = store.load(row.id)
    assert v.manifest["aborted_runs"] and v.manifest["events"]
    # the data up to the stop is kept
    rec = v.recordings["validation"]
    assert len(rec["/step_50kN/qft/rig/load_cell/force"]) > 10


def test_the_papers_controller_runs_the_step(tmp_path, scenarios):
    store = Store(tmp_path / "store")
    vid = _design_version(store, paper_g(), paper_f(), "paper")
    res = CliRunner(env={"COLUMNS": "250"}).invoke(
        app, ["--store", str(tmp_path / "store"), "validate", vid, "--scenarios", str(scenarios),
              "--baselines", "pid75"])
    assert res.exit_code == 0, res.output
    # a progress line per scenario (its controllers run together), then one per step, in this order
    lines = ["validate step_50kN (qft, pid75)", "validate: metrics", "validate: figures", "validate: recording"]
    at = [res.stderr.find(line) for line in lines]
    assert all(i >= 0 for i in at) and at == sorted(at), res.stderr
    store = Store(tmp_path / "store")
    v = store.load(res.stdout.split()[0])
    # the ladder is a long trace: stored as SVG (decimated; the report zooms it), forces in N
    svg = v.files["fig_step_50kN.svg"].read_text()
    assert svg.startswith("<svg") and "force [N]" in svg and v.manifest["figures"]["fig_step_50kN.svg"]
    m = v.tables["metrics"]
    assert set(m["controller"]) == {"qft", "pid75"}
    qft = m[m["controller"] == "qft"].iloc[0]
    assert qft["overshoot"] < 0.10 and abs(qft["sse_rel"]) < 0.01, qft.to_dict()


def test_unknown_baseline_and_bad_scenario_file(tmp_path, scenarios):
    store = Store(tmp_path / "store")
    vid = _design_version(store, paper_g(), paper_f(), "paper")
    runner = CliRunner(env={"COLUMNS": "250"})
    res = runner.invoke(app, ["--store", str(tmp_path / "store"), "validate", vid, "--scenarios", str(scenarios),
                              "--baselines", "pid99"])
    assert res.exit_code == 1 and "unknown baseline" in res.output
    bad = tmp_path / "bad.toml"
    bad.write_text('[[scenario]]\nname = "x"\nstiffness_n_per_m = 50000.0\nramp = true\n')
    res = runner.invoke(app, ["--store", str(tmp_path / "store"), "validate", vid, "--scenarios", str(bad)])
    assert res.exit_code == 1 and "unknown key 'scenario[0].ramp'" in res.output


def test_the_stage_runs_without_progress_and_each_run_equals_its_own_closed_loop(tmp_path, scenarios):
    """Called from Python (no progress bars), the scenario's controllers run together in the batch
    kernel; each recording equals the controller's own stepped closed loop."""
    import dataclasses

    import numpy as np

    from workbench.pipelines.config.campaign import ValidateOptions
    from workbench.pipelines.config.scenarios import load_scenarios
    from workbench.pipelines.stages.validate import controller_factories, scenario_limits, validate
    from workbench.rig import RigParams, SimulatedRig
    from workbench.rig.loop import run_closed_loop

    store = Store(tmp_path / "store")
    vid = _design_version(store, paper_g(), paper_f(), "api")
    res = validate(store, vid, ValidateOptions(scenarios=str(scenarios), baselines=("pid75",)))
    assert res.status == "complete"
    v = Store(tmp_path / "store").load(res.id)
    assert set(v.tables["metrics"]["controller"]) == {"qft", "pid75"}
    (sc,) = load_scenarios(str(scenarios))
    p = dataclasses.replace(RigParams(), stiffness_n_per_m=sc.stiffness_n_per_m)
    r, _ = sc.setpoint(p.ts_s)
    rec = v.recordings["validation"]
    for name, make in controller_factories(store.load(vid), ("pid75",), p.ts_s, (p.duty_min, p.duty_max)).items():
        ref = run_closed_loop(SimulatedRig(p, seed=sc.seed, noise=sc.noise), make(), r, preload_n=sc.preload_n,
                              supervisor=scenario_limits(sc, p), compiled=False)
        np.testing.assert_allclose(np.asarray(rec[f"/{sc.name}/{name}/rig/load_cell/force"])[:, 1], ref["force_n"],
                                   rtol=1e-9, atol=1e-9)
