"""``workbench run`` with the default (the seed paper's) campaign, from an empty store.

What the issue asks the workbench's own QFT design to show on the simulated rig: overshoot <= 10 %
and steady-state error <= 1 % on every ladder step the actuator can physically complete (the
others flagged with the binding limit), and every non-saturating small step inside the Tl/Tu
envelope at 30, 40, 50, 60 and 75 kN/m. The PID comparison is reported, not asserted.
"""

from __future__ import annotations

import json

import pytest
from typer.testing import CliRunner

from workbench.datasets import Store
from workbench.pipelines.cli.app import app


@pytest.fixture(scope="module")
def paper_run(tmp_path_factory):
    root = tmp_path_factory.mktemp("store")
    res = CliRunner(env={"COLUMNS": "250"}).invoke(app, ["--store", str(root), "-q", "run", "--json"])
    assert res.exit_code == 0, res.output
    out = json.loads(res.stdout)
    val = next(r["id"] for r in out["results"] if r["stage"] == "validate")
    return Store(root), out, val


def test_qft_meets_the_ladder_spec_where_the_actuator_can(paper_run):
    store, _out, val = paper_run
    m = store.load(val).tables["metrics"]
    q = m[(m["controller"] == "qft") & (m["kind"] == "ladder")]
    assert sorted(q["stiffness_n_per_m"].unique()) == [30e3, 50e3, 75e3]
    counted = q[~q["limited"]]
    assert len(counted) >= 10, "most ladder steps must be within the actuator's reach"
    assert (counted["overshoot"] <= 0.10).all(), counted[["scenario", "step", "overshoot"]]
    assert (counted["sse_rel"].abs() <= 0.01).all(), counted[["scenario", "step", "sse_rel"]]
    assert counted["passed"].all()
    limited = q[q["limited"]]
    assert (limited["limit_reason"].str.len() > 0).all()
    # the limited steps are the large ones on the soft spring, never on the stiffest
    assert (limited["stiffness_n_per_m"] < 75e3).all()


def test_qft_small_steps_inside_the_envelope_at_every_stiffness(paper_run):
    store, _out, val = paper_run
    m = store.load(val).tables["metrics"]
    q = m[(m["controller"] == "qft") & (m["kind"] == "small_steps")]
    assert sorted(q["stiffness_n_per_m"].unique()) == [30e3, 40e3, 50e3, 60e3, 75e3]
    assert not q["limited"].any()
    assert q["envelope_checked"].all()
    assert q["inside_envelope"].all(), q[["scenario", "step", "envelope_excess_n"]]


def test_comparison_with_pid_is_reported(paper_run):
    store, out, val = paper_run
    v = store.load(val)
    summary = v.tables["summary"]
    assert {"qft", "paper", "pid75", "pid30"} <= set(summary["controller"])
    assert "fig_comparison.png" in v.files
    assert {row["controller"] for row in out["summary"]} >= {"qft", "pid75", "pid30"}
