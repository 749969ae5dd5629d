"""The hybrid-vs-valve comparison runner (workbench.pipelines.analysis.energy).

The accounting integrals themselves are tested in tests/rig/test_energy.py.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from workbench.pipelines.analysis.energy import (
    EnergyTestError,
    check_reachable,
    compare_energy,
    energy_setpoint_n,
)
from workbench.rig.energy import HYBRID_ACCOUNTINGS, VALVE_ACCOUNTINGS
from workbench.rig.params import RigParams
from workbench.rig.valve import ValveParams

# --- test references -----------------------------------------------------------------------------

def test_references_in_newton():
    t = np.array([0.0, 0.99, 1.0, 20.0])
    assert energy_setpoint_n("step", t) == pytest.approx([500.0, 500.0, 1500.0, 1500.0])
    ts = np.arange(0.0, 40.0, 0.01)
    sine = energy_setpoint_n("sine", ts)
    assert sine.mean() == pytest.approx(1000.0, abs=1e-6)
    assert sine.max() == pytest.approx(1500.0, abs=1e-3) and sine.min() == pytest.approx(500.0, abs=1e-3)
    assert energy_setpoint_n("sine", np.array([5.0]))[0] == pytest.approx(1500.0)  # quarter of 20 s
    saw = energy_setpoint_n("saw", np.array([0.0, 5.0, 9.99, 10.0, 15.0]))
    assert saw == pytest.approx([500.0, 1000.0, 1499.0, 500.0, 1000.0])


def test_unknown_test_is_rejected():
    with pytest.raises(EnergyTestError) as info:
        energy_setpoint_n("square", np.zeros(3))
    assert info.value.test == "square"


def test_stroke_limit_is_computed_from_params_and_named():
    p = dataclasses.replace(RigParams(), stroke_m=0.1)  # (0.1 - 0.02) m x 10 kN/m = 800 N < 1500 N
    limit = (p.stroke_m - p.contact_position_m) * 10e3
    with pytest.raises(EnergyTestError) as info:
        compare_energy(("step",), params=p, duration_s=2.0)
    assert info.value.limit_n == pytest.approx(limit)
    assert info.value.requested_n == pytest.approx(1500.0)
    assert f"{limit:.0f} N" in str(info.value)
    with pytest.raises(EnergyTestError):
        check_reachable("x", np.array([100.0, 2900.0]), 2800.0)
    check_reachable("x", np.array([100.0, 2800.0]), 2800.0)


def test_bad_runner_arguments():
    with pytest.raises(EnergyTestError):
        compare_energy(("step", "step"), duration_s=1.0)
    with pytest.raises(EnergyTestError):
        compare_energy((), duration_s=1.0)
    with pytest.raises(ValueError):
        compare_energy(("step",), duration_s=1.0, derivative_filter_s=-0.02)


# --- the comparison runner -----------------------------------------------------------------------

@pytest.fixture(scope="module")
def short_step():
    return compare_energy(("step",), noise=False, seed=3, duration_s=6.0)


def test_comparison_structure_and_accountings(short_step):
    tc = short_step["step"]
    valve = ValveParams()
    assert set(tc.hybrid.energy_j) == set(HYBRID_ACCOUNTINGS)
    assert set(tc.valve.energy_j) == set(VALVE_ACCOUNTINGS)
    assert set(tc.savings_percent) == {(h, v) for h in HYBRID_ACCOUNTINGS for v in VALVE_ACCOUNTINGS}
    assert tc.valve.energy_j["valve_fixed_pump"] == pytest.approx(
        valve.supply_pressure_pa * valve.pump_flow_m3_s * 6.0 / valve.pump_efficiency)
    for (h, v), s in tc.savings_percent.items():
        assert s == pytest.approx(100.0 * (1.0 - tc.hybrid.energy_j[h] / tc.valve.energy_j[v]))
    # regeneration can only lower the bill; the on-demand supply never exceeds the fixed pump
    assert tc.hybrid.energy_j["hybrid_regen_net"] <= tc.hybrid.energy_j["hybrid_no_regen"]
    assert tc.valve.energy_j["valve_on_demand"] < tc.valve.energy_j["valve_fixed_pump"]
    a = short_step.assumptions
    assert a["noise"] is False and a["derivative_filter_s"] is None and a["stiffness_n_per_m"] == 10e3
    assert set(a["accountings"]) == set(HYBRID_ACCOUNTINGS) | set(VALVE_ACCOUNTINGS)
    n = int(round(6.0 / 0.01)) + 1
    for run in (tc.hybrid, tc.valve):
        assert all(len(col) == n for col in run.columns.values())
        assert not run.columns["force_n"].flags.writeable
    rows = short_step.table()
    assert rows[0]["test"] == "step" and "saving_hybrid_no_regen_vs_valve_fixed_pump_percent" in rows[0]


def test_both_systems_track_the_step(short_step):
    for run in (short_step["step"].hybrid, short_step["step"].valve):
        f = run.columns["force_n"]
        assert f[-1] == pytest.approx(1500.0, abs=20.0)
        assert np.max(f) < 1500.0 * 1.1


def test_energy_covers_the_work_done_on_the_spring(short_step):
    """Second law: each supply delivers at least the spring's stored energy gain (1/2) k (x1^2 - x0^2)."""
    k = 10e3
    tc = short_step["step"]
    f0, f1 = tc.hybrid.columns["force_n"][0], tc.hybrid.columns["force_n"][-1]
    spring_gain = (f1**2 - f0**2) / (2.0 * k)
    assert tc.hybrid.energy_j["hybrid_regen_net"] > spring_gain
    valve = ValveParams()
    hydraulic_in = tc.valve.energy_j["valve_on_demand"] * valve.pump_efficiency
    assert hydraulic_in > spring_gain


def test_determinism_and_seed():
    a = compare_energy(("sine",), noise=True, seed=5, duration_s=2.0)
    b = compare_energy(("sine",), noise=True, seed=5, duration_s=2.0)
    c = compare_energy(("sine",), noise=True, seed=6, duration_s=2.0)
    assert a.table() == b.table()
    assert a["sine"].hybrid.energy_j != c["sine"].hybrid.energy_j


def test_noise_through_the_raw_d_term_costs_energy_and_a_filter_removes_most():
    clean = compare_energy(("sine",), noise=False, duration_s=4.0)["sine"].hybrid.energy_j["hybrid_no_regen"]
    noisy = compare_energy(("sine",), noise=True, duration_s=4.0)["sine"].hybrid.energy_j["hybrid_no_regen"]
    filt = compare_energy(("sine",), noise=True, duration_s=4.0,
                          derivative_filter_s=0.03)["sine"].hybrid.energy_j["hybrid_no_regen"]
    assert noisy > 3.0 * clean
    assert clean < filt < noisy
    assert not math.isclose(filt, noisy)


def test_custom_controller_factory_is_used():
    seen = []

    def factory(system, ts_s, tf_s):
        from workbench.design.pid import PidController

        seen.append(system)
        return PidController(0.0, 0.0, 0.0, ts_s=ts_s)

    res = compare_energy(("step",), duration_s=1.5, controller_factory=factory)
    assert seen == ["hybrid", "valve"]
    assert res.assumptions["controllers"] == "custom controller_factory"
    # a zero controller holds u0: the force stays at the preload, far from 1500 N
    assert res["step"].hybrid.columns["force_n"][-1] == pytest.approx(500.0, abs=5.0)


def test_figures_render(short_step):
    import matplotlib

    matplotlib.use("Agg")
    from workbench.pipelines.figures.energy import energy_figures, plot_energy_summary, plot_energy_test

    fig = plot_energy_test(short_step["step"])
    assert len(fig.axes) == 3
    assert len(plot_energy_summary(short_step).axes) == 2
    figs = energy_figures(short_step)
    assert set(figs) == {"energy_step", "energy_summary"}


def test_energy_command_stores_the_comparison(tmp_path):
    import json

    from typer.testing import CliRunner

    from workbench.datasets import Store
    from workbench.pipelines.cli.app import app

    runner = CliRunner(env={"COLUMNS": "250"})
    res = runner.invoke(app, ["--store", str(tmp_path), "energy", "--tests", "step", "--json"])
    assert res.exit_code == 0, res.output
    # one progress line per step on stderr: each closed-loop run, the figures, the recording written
    for line in ("energy: step hybrid", "energy: step valve", "energy: figures", "energy: recording"):
        assert line in res.stderr
    rows = json.loads(res.stdout)
    (row,) = rows
    assert row["test"] == "step" and row["paper_saving_percent"] == 60.71
    # the saving is Eq. (1) of the paper applied to the stored energies
    saving = 100 * (row["valve_fixed_pump_j"] - row["hybrid_no_regen_j"]) / row["valve_fixed_pump_j"]
    assert abs(saving - row["saving_hybrid_no_regen_vs_valve_fixed_pump_percent"]) < 1e-9
    store = Store(tmp_path)
    v = store.load("latest:energy")
    assert "energy_step.svg" in v.files and "energy_summary.png" in v.files and v.manifest["assumptions"]
    svg = v.files["energy_step.svg"].read_text()
    assert svg.startswith("<svg") and "force [N]" in svg and "daN" not in svg  # SI outside the paper section
    again = runner.invoke(app, ["--store", str(tmp_path), "energy", "--tests", "step"])
    assert again.exit_code == 0 and "cached" in again.stdout
    bad = runner.invoke(app, ["--store", str(tmp_path), "energy", "--tests", "ramp"])
    assert bad.exit_code == 1 and "ramp" in bad.output
