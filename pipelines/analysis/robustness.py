"""Robustness statistics of a Monte-Carlo sweep: one row per run in, pass rates and rankings out.

A *run* is one (sample, controller, scenario). :func:`run_row` judges its recording step by step
(:func:`workbench.pipelines.analysis.metrics.step_rows`, the validation stage's metrics) against
five specs:

* ``overshoot``: every counted step's overshoot <= ``overshoot_max``;
* ``settling``: every counted step settles into the 2 % band within the fastest physical transit
  plus the spec's settling time;
* ``sse``: every counted step's steady-state error <= ``sse_max`` of the step;
* ``envelope``: every checked step stays inside the Tl/Tu envelope (scenarios with
  ``envelope_check``; vacuously met elsewhere);
* ``safety``: the run was not stopped by the safety supervisor (nor diverged).

Steps the actuator cannot physically complete (slew-limited, relief valve, end of stroke) are
reported as ``n_limited`` and not counted, as in validation. A rig that has no steady state at
the scenario's preload cannot run at all: its rows are ``feasible = False`` and left out of the
statistics (counted as ``infeasible``). A run stopped early is judged on the
steps it ran and fails ``safety``; ``passed`` is all five.

:func:`pass_rates` gives, per controller and scenario, the fraction of runs meeting each spec
with a 95 % Wilson score interval; :func:`worst_runs` the worst runs with their parameters;
:func:`sensitivity` a ranking of the parameters per failure mode by Spearman rank correlation
between the parameter and the failure indicator (what a Sobol/LHS/random sample supports without
a dedicated design).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

import numpy as np

from workbench.pipelines.analysis.metrics import Limits, step_rows

if TYPE_CHECKING:
    from collections.abc import Callable, Sequence

    import pandas as pd

SPECS = ("overshoot", "settling", "sse", "envelope", "safety")
#: Two-sided 95 % normal quantile of the Wilson interval.
Z95 = 1.959963984540054


def run_row(rec: Any, steps: Sequence[tuple[int, float, float]], *, ts_s: float, limits: Limits,
            settle_s: float, min_transit_s: Sequence[float], envelope_check: bool,
            envelope: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]] | None) -> dict[str, Any]:
    """The per-run metrics and the five spec verdicts of one recording (see the module doc)."""
    rows = step_rows(rec, steps, ts_s=ts_s, limits=limits, envelope_check=envelope_check and envelope is not None,
                     min_transit_s=list(min_transit_s), settle_s=settle_s, envelope=envelope)
    counted = [r for r in rows if not r["limited"]]
    checked = [r for r in rows if r["envelope_checked"]]

    def worst(key: str, rs: list[dict], absolute: bool = False) -> float:
        vals = [abs(r[key]) if absolute else r[key] for r in rs]
        return float(max(vals)) if vals else math.nan

    ok_settle = all(r["settling_time_s"] <= r["min_transit_s"] + settle_s for r in counted)
    aborted = rec.aborted or ""
    out = {
        "n_steps": len(steps), "n_steps_run": len(rows), "n_limited": len(rows) - len(counted),
        "overshoot_worst": worst("overshoot", counted),
        "settling_time_worst_s": worst("settling_time_s", counted),
        "sse_rel_worst": worst("sse_rel", counted, absolute=True),
        "envelope_excess_worst_n": worst("envelope_excess_n", checked),
        "iae_n_s": float(sum(r["iae_n_s"] for r in rows)),
        "peak_pressure_pa": worst("peak_pressure_pa", rows),
        "energy_j": float(sum(r["energy_j"] for r in rows)),
        "aborted": aborted,
        "ok_overshoot": all(r["overshoot"] <= limits.overshoot_max for r in counted),
        "ok_settling": bool(ok_settle),
        "ok_sse": all(abs(r["sse_rel"]) <= limits.sse_max for r in counted),
        "ok_envelope": all(r["inside_envelope"] for r in checked),
        "ok_safety": not aborted,
    }
    out["passed"] = all(out[f"ok_{s}"] for s in SPECS)
    out["feasible"] = True
    return out


def infeasible_row(n_steps: int, reason: str) -> dict[str, Any]:
    """The row of a run that could not start: the rig has no steady state at the scenario's preload
    (e.g. too soft a spring or too leaky a pump). Counted apart (``feasible`` False), never as a
    controller's pass or failure."""
    nan = math.nan
    return {"n_steps": n_steps, "n_steps_run": 0, "n_limited": 0, "overshoot_worst": nan,
            "settling_time_worst_s": nan, "sse_rel_worst": nan, "envelope_excess_worst_n": nan,
            "iae_n_s": nan, "peak_pressure_pa": nan, "energy_j": nan, "aborted": f"no start: {reason}",
            **{f"ok_{s}": False for s in SPECS}, "passed": False, "feasible": False}


def wilson_interval(k: int, n: int, z: float = Z95) -> tuple[float, float]:
    """The Wilson score interval of a binomial proportion k/n (nan, nan for n = 0)."""
    if n == 0:
        return math.nan, math.nan
    p = k / n
    den = 1.0 + z * z / n
    centre = (p + z * z / (2 * n)) / den
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / den
    return max(0.0, centre - half), min(1.0, centre + half)


def pass_rates(runs: pd.DataFrame) -> pd.DataFrame:
    """Per controller, scenario and spec (plus ``all``): runs, passes, the rate and its 95 % Wilson
    interval, and the violation probability (1 - rate)."""
    import pandas as pd

    rows = []
    for (controller, scenario), g_all in runs.groupby(["controller", "scenario"], sort=True):
        g = g_all[g_all["feasible"]]
        n = int(len(g))
        for spec in (*SPECS, "all"):
            col = "passed" if spec == "all" else f"ok_{spec}"
            k = int(g[col].sum())
            lo, hi = wilson_interval(k, n)
            rows.append({"controller": controller, "scenario": scenario, "spec": spec, "runs": n, "passed": k,
                         "infeasible": int(len(g_all) - n), "pass_rate": k / n if n else math.nan, "ci_low": lo, "ci_high": hi, "violation_probability": 1 - k / n if n else math.nan,
                         "violation_ci_low": 1 - hi, "violation_ci_high": 1 - lo})
    return pd.DataFrame(rows)


def _severity(runs: pd.DataFrame) -> pd.Series:
    # a run's badness: failed specs first, then how far the worst step missed (overshoot + |sse| + excess)
    fails = (~runs[[f"ok_{s}" for s in SPECS]].astype(bool)).sum(axis=1).astype(float)
    mag = (runs["overshoot_worst"].fillna(0).clip(lower=0) + runs["sse_rel_worst"].fillna(0)
           + runs["envelope_excess_worst_n"].fillna(0).clip(lower=0) / 1e3)
    return fails * 10.0 + mag


def worst_runs(runs: pd.DataFrame, param_names: Sequence[str], n: int = 5) -> pd.DataFrame:
    """The ``n`` worst runs of each controller and scenario with their parameters and seed (each one
    reproducible on a rig built from them)."""
    import pandas as pd

    runs = runs[runs["feasible"]]
    sev = _severity(runs)
    keep = ["controller", "scenario", "sample", "seed", *param_names, "passed", "aborted", "overshoot_worst",
            "settling_time_worst_s", "sse_rel_worst", "envelope_excess_worst_n",
            *[f"ok_{s}" for s in SPECS]]
    parts = []
    for _, g in runs.assign(severity=sev).groupby(["controller", "scenario"], sort=True):
        parts.append(g.sort_values(["severity", "sample"], ascending=[False, True], kind="stable").head(n))
    if not parts:
        return pd.DataFrame(columns=[*keep, "severity"])
    return pd.concat(parts, ignore_index=True)[[*keep, "severity"]]


def sensitivity(runs: pd.DataFrame, param_names: Sequence[str]) -> pd.DataFrame:
    """Per controller, scenario, failure mode and parameter: Spearman's rank correlation between
    the parameter and the failure (1) / pass (0) indicator, its p-value, and the rank of
    ``|rho|`` within the mode (1 = most influential). Modes with no failure or no pass, and
    parameters that do not vary, get ``rho = nan`` (nothing to rank)."""
    import pandas as pd
    from scipy import stats

    rows = []
    for (controller, scenario), g in runs[runs["feasible"]].groupby(["controller", "scenario"], sort=True):
        for spec in (*SPECS, "all"):
            col = "passed" if spec == "all" else f"ok_{spec}"
            fail = (~g[col].astype(bool)).astype(float).to_numpy()
            for name in param_names:
                x = g[name].to_numpy(dtype=float)
                if fail.min() == fail.max() or x.min() == x.max():
                    rho, p = math.nan, math.nan
                else:
                    res = stats.spearmanr(x, fail)
                    rho, p = float(res.statistic), float(res.pvalue)
                rows.append({"controller": controller, "scenario": scenario, "spec": spec, "parameter": name,
                             "spearman_rho": rho, "p_value": p, "failures": int(fail.sum()), "runs": len(g)})
    df = pd.DataFrame(rows)
    if len(df):
        df["rank"] = (df.assign(a=df["spearman_rho"].abs())
                      .groupby(["controller", "scenario", "spec"])["a"].rank(ascending=False, method="min"))
    return df


def runs_table(tables: dict[str, pd.DataFrame]) -> pd.DataFrame:
    """The runs of a sweep version from its tables: the ``runs-NNNNN`` parts concatenated in order."""
    import pandas as pd

    names = sorted(n for n in tables if n.startswith("runs-"))
    if not names:
        raise ValueError("no runs-* table: not a sweep version")
    return pd.concat([tables[n] for n in names], ignore_index=True)


def violation_by_bins(runs: pd.DataFrame, param: str, *, spec: str = "all", n_bins: int = 8,
                      max_distinct: int = 12) -> pd.DataFrame:
    """The violation probability of ``spec`` (``all``: any spec) against ``param``, binned, with
    its 95 % Wilson interval: one row per controller, scenario and bin (feasible runs only).

    A parameter with at most ``max_distinct`` values (a ``choice``, a fixed value) gets one bin
    per value; otherwise the bins are its quantiles (``n_bins`` of them, fewer when values repeat),
    so each holds about the same number of runs. Columns: ``controller``, ``scenario``, ``bin``,
    ``low``, ``high``, ``centre`` (the median of the bin's values), ``runs``, ``violations``,
    ``violation_probability``, ``ci_low``, ``ci_high``."""
    import pandas as pd

    col = "passed" if spec == "all" else f"ok_{spec}"
    feas = runs[runs["feasible"]]
    x_all = feas[param].to_numpy(dtype=float)
    values = np.unique(x_all[np.isfinite(x_all)])
    if len(values) <= max_distinct:
        edges = None
    else:
        edges = np.unique(np.quantile(x_all, np.linspace(0.0, 1.0, n_bins + 1)))
    rows = []
    for (controller, scenario), g in feas.groupby(["controller", "scenario"], sort=True):
        x = g[param].to_numpy(dtype=float)
        bad = ~g[col].to_numpy(dtype=bool)
        if edges is None:
            groups = [(i, v, v, x == v) for i, v in enumerate(values)]
        else:
            idx = np.clip(np.searchsorted(edges, x, side="right") - 1, 0, len(edges) - 2)
            groups = [(i, edges[i], edges[i + 1], idx == i) for i in range(len(edges) - 1)]
        for i, lo, hi, mask in groups:
            n = int(mask.sum())
            if n == 0:
                continue
            k = int(bad[mask].sum())
            ci_lo, ci_hi = wilson_interval(k, n)
            rows.append({"controller": controller, "scenario": scenario, "bin": i, "low": float(lo),
                         "high": float(hi), "centre": float(np.median(x[mask])), "runs": n, "violations": k,
                         "violation_probability": k / n, "ci_low": ci_lo, "ci_high": ci_hi})
    return pd.DataFrame(rows, columns=["controller", "scenario", "bin", "low", "high", "centre", "runs",
                                       "violations", "violation_probability", "ci_low", "ci_high"])
