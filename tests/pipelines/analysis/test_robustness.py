"""Robustness statistics: Wilson intervals, pass rates, worst runs, sensitivity ranking."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest
from scipy import stats

from workbench.pipelines.analysis.robustness import (
    SPECS,
    pass_rates,
    sensitivity,
    wilson_interval,
    worst_runs,
)


@pytest.mark.parametrize("k, n", [(0, 10), (3, 10), (10, 10), (187, 200), (1, 1000)])
def test_wilson_interval_matches_scipy(k, n):
    ref = stats.binomtest(k, n).proportion_ci(0.95, method="wilson")
    lo, hi = wilson_interval(k, n)
    assert lo == pytest.approx(ref.low, abs=1e-12) and hi == pytest.approx(ref.high, abs=1e-12)


def test_wilson_textbook_zero_successes():
    # k = 0: the upper end is z^2 / (n + z^2)
    z = 1.959963984540054
    assert wilson_interval(0, 10)[1] == pytest.approx(z * z / (10 + z * z), rel=1e-12)


def _runs(n=400, seed=1):
    rng = np.random.default_rng(seed)
    k = rng.uniform(20e3, 90e3, n)
    m = rng.uniform(5, 15, n)
    df = pd.DataFrame({"controller": "c", "scenario": "s", "sample": np.arange(n), "seed": np.arange(n), "feasible": True,
                       "stiffness_n_per_m": k, "moving_mass_kg": m, "aborted": "",
                       "overshoot_worst": (k < 40e3) * 0.2, "settling_time_worst_s": 1.0,
                       "sse_rel_worst": 0.001, "envelope_excess_worst_n": 0.0})
    for s in SPECS:
        df[f"ok_{s}"] = True
    df["ok_overshoot"] = k >= 40e3  # overshoot fails exactly at low stiffness
    df["passed"] = df["ok_overshoot"]
    return df


def test_pass_rates_count_and_interval():
    runs = _runs()
    rates = pass_rates(runs).set_index("spec")
    k = int(runs["ok_overshoot"].sum())
    assert rates.loc["overshoot", "passed"] == k and rates.loc["overshoot", "runs"] == 400
    assert rates.loc["safety", "pass_rate"] == 1.0
    assert rates.loc["all", "ci_low"] < k / 400 < rates.loc["all", "ci_high"]
    assert rates.loc["all", "violation_probability"] == pytest.approx(1 - k / 400)


def test_sensitivity_ranks_the_parameter_that_decides_the_failure_first():
    sens = sensitivity(_runs(), ["stiffness_n_per_m", "moving_mass_kg"])
    over = sens[sens["spec"] == "overshoot"].set_index("parameter")
    assert over.loc["stiffness_n_per_m", "rank"] == 1
    assert over.loc["stiffness_n_per_m", "spearman_rho"] < -0.5  # failures at LOW stiffness
    assert abs(over.loc["moving_mass_kg", "spearman_rho"]) < 0.2
    assert sens[sens["spec"] == "safety"]["spearman_rho"].isna().all()  # no failures: nothing to rank


def test_worst_runs_are_failures_with_their_parameters():
    worst = worst_runs(_runs(), ["stiffness_n_per_m", "moving_mass_kg"], n=5)
    assert len(worst) == 5 and not worst["passed"].any()
    assert (worst["stiffness_n_per_m"] < 40e3).all()


def test_infeasible_runs_are_counted_apart():
    from workbench.pipelines.analysis.robustness import infeasible_row

    runs = _runs(n=50)
    bad = pd.DataFrame([{"controller": "c", "scenario": "s", "sample": 50 + i, "seed": 0,
                         "stiffness_n_per_m": 1e3, "moving_mass_kg": 10.0, **infeasible_row(1, "no steady state")}
                        for i in range(3)])
    rates = pass_rates(pd.concat([runs, bad], ignore_index=True)).set_index("spec")
    assert rates.loc["all", "runs"] == 50 and rates.loc["all", "infeasible"] == 3
    assert rates.loc["all", "passed"] == int(runs["passed"].sum())


def _binned_runs(n: int = 400, seed: int = 1) -> pd.DataFrame:
    rng = np.random.default_rng(seed)
    k = rng.uniform(20e3, 90e3, n)
    delay = rng.choice([0, 2, 4], n)
    # failures grow with stiffness: P(fail) = (k - 20e3) / 70e3
    passed = rng.uniform(size=n) > (k - 20e3) / 70e3
    return pd.DataFrame({"controller": "qft", "scenario": "s", "stiffness_n_per_m": k, "compute_delay_samples": delay,
                         "passed": passed, "feasible": True})


def test_violation_by_bins_counts_each_quantile_bin_with_its_interval():
    from workbench.pipelines.analysis.robustness import violation_by_bins

    runs = _binned_runs()
    table = violation_by_bins(runs, "stiffness_n_per_m", n_bins=5)
    assert len(table) == 5 and table["runs"].sum() == len(runs)
    edges = np.quantile(runs["stiffness_n_per_m"], np.linspace(0, 1, 6))
    for r in table.itertuples():
        x = runs["stiffness_n_per_m"]
        inside = (x >= edges[r.bin]) & ((x < edges[r.bin + 1]) if r.bin < 4 else (x <= edges[r.bin + 1]))
        assert r.runs == int(inside.sum()) and r.violations == int((~runs["passed"][inside]).sum())
        assert (r.ci_low, r.ci_high) == wilson_interval(r.violations, r.runs)
        assert r.ci_low <= r.violation_probability <= r.ci_high
    # the violation probability rises with stiffness, as the runs were drawn
    p = table["violation_probability"].to_numpy()
    assert p[-1] > p[0] + 0.4
    # a parameter with few values gets one bin per value
    by_delay = violation_by_bins(runs, "compute_delay_samples")
    assert list(by_delay["low"]) == [0.0, 2.0, 4.0] and by_delay["runs"].sum() == len(runs)
    # infeasible runs are left out
    runs.loc[:9, "feasible"] = False
    assert violation_by_bins(runs, "compute_delay_samples")["runs"].sum() == len(runs) - 10

