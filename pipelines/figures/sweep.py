"""Figures of a Monte-Carlo sweep (``workbench sweep``), from its runs table.

* :func:`violation_figure`: the violation probability (any spec) against each swept parameter,
  binned (:func:`workbench.pipelines.analysis.robustness.violation_by_bins`), with the 95 % Wilson
  interval of every bin, one line per controller; one figure per scenario.
* :func:`worst_cases_figure`: every run in the plane of the two most influential parameters
  (failed runs marked), the worst runs of each controller circled and labelled with their sample
  number (``workbench validate`` on a rig built from that sample's parameters reproduces it).

Parameters are drawn in the SI units of their names (stiffness in kN/m for readability).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from workbench.pipelines.analysis.robustness import violation_by_bins

if TYPE_CHECKING:
    import pandas as pd

COLOURS = {"qft": "#1f77b4", "paper": "#2ca02c", "pid75": "#d62728", "pid30": "#ff7f0e"}
_OTHER = ("#9467bd", "#8c564b", "#e377c2", "#7f7f7f", "#bcbd22", "#17becf")


def colour(name: str, i: int) -> str:
    return COLOURS.get(name, _OTHER[i % len(_OTHER)])


#: Unit suffixes of the swept quantities' names (longest first) and the unit they are drawn in.
_SUFFIXES = (("_m3_per_s_pa", "m³/(s Pa)"), ("_n_s_per_m", "N s/m"), ("_n_per_m", "N/m"), ("_samples", "samples"),
             ("_kg", "kg"), ("_pa", "Pa"), ("_n", "N"), ("_s", "s"), ("_m", "m"), ("_a", "A"), ("_v", "V"))


def axis_label(param: str) -> tuple[str, float]:
    """(axis label, scale factor) of a swept quantity: its unit from its name's suffix."""
    if param == "stiffness_n_per_m":
        return "stiffness [kN/m]", 1e-3
    for suffix, unit in _SUFFIXES:
        if param.endswith(suffix) and len(param) > len(suffix):
            return f"{param[: -len(suffix)].replace('_', ' ')} [{unit}]", 1.0
    return param.replace("_", " "), 1.0


def _figure(width_in: float, height_in: float) -> Figure:
    fig = Figure(figsize=(width_in, height_in), layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def violation_figure(runs: pd.DataFrame, params: Sequence[str], scenario: str, *, n_bins: int = 8) -> Figure:
    """The violation probability of ``scenario``'s runs against each parameter (one panel each)."""
    sub = runs[runs["scenario"] == scenario]
    varying = [p for p in params if sub[p].nunique() > 1] or list(params[:1])
    ncols = min(3, max(1, len(varying)))
    nrows = -(-len(varying) // ncols)
    fig = _figure(3.6 * ncols, 2.8 * nrows + 0.4)
    axes = np.atleast_1d(fig.subplots(nrows, ncols, squeeze=False)).ravel()
    controllers = list(dict.fromkeys(sub["controller"]))
    for ax, param in zip(axes, varying, strict=False):
        label, scale = axis_label(param)
        table = violation_by_bins(sub, param, n_bins=n_bins)
        for i, name in enumerate(controllers):
            g = table[table["controller"] == name]
            if not len(g):
                continue
            x = g["centre"].to_numpy() * scale
            p = g["violation_probability"].to_numpy()
            # (clipped at 0: the interval's ends are rounded apart from p by a few ulps at p = 0 or 1)
            err = np.clip(np.vstack([p - g["ci_low"].to_numpy(), g["ci_high"].to_numpy() - p]), 0.0, None)
            ax.errorbar(x, p, yerr=err, fmt="o-", ms=3.5, lw=1.2, capsize=2.5, color=colour(name, i), label=name)
        ax.set_xlabel(label)
        ax.set_ylim(-0.03, 1.03)
        ax.grid(alpha=0.3)
    for ax in axes[len(varying):]:
        ax.set_visible(False)
    for ax in axes[::ncols]:
        ax.set_ylabel("P(violation)")
    axes[0].legend(fontsize=7, loc="best")
    fig.suptitle(f"{scenario}: probability that a run violates a spec, per parameter bin (95 % Wilson intervals)",
                 fontsize=10)
    return fig


def top_parameters(sensitivity: pd.DataFrame, params: Sequence[str], n: int = 2) -> list[str]:
    """The ``n`` parameters with the largest |Spearman rho| for any failure (spec ``all``) over
    every controller and scenario; parameters without a rank follow in their given order."""
    s = sensitivity[sensitivity["spec"] == "all"] if len(sensitivity) else sensitivity
    best: dict[str, float] = {}
    for row in s.itertuples(index=False):
        rho = abs(float(row.spearman_rho))
        if np.isfinite(rho):
            best[row.parameter] = max(best.get(row.parameter, 0.0), rho)
    ranked = sorted(best, key=lambda p: -best[p])
    return (ranked + [p for p in params if p not in ranked])[:n]


def worst_cases_figure(runs: pd.DataFrame, worst: pd.DataFrame, x: str, y: str | None) -> Figure:
    """Every feasible run in the (``x``, ``y``) plane, one panel per controller: passed runs grey,
    failed ones red, the worst runs circled with their sample number. ``y`` None: the worst
    overshoot on the vertical axis."""
    feas = runs[runs["feasible"]]
    controllers = list(dict.fromkeys(feas["controller"]))
    ncols = min(4, max(1, len(controllers)))
    nrows = -(-len(controllers) // ncols)
    fig = _figure(3.4 * ncols, 3.0 * nrows + 0.4)
    axes = np.atleast_1d(fig.subplots(nrows, ncols, squeeze=False, sharex=True, sharey=True)).ravel()
    xl, xs = axis_label(x)
    yl, ys = axis_label(y) if y else ("worst overshoot [%]", 100.0)
    ycol = y or "overshoot_worst"
    for ax, name in zip(axes, controllers, strict=False):
        g = feas[feas["controller"] == name]
        ok = g["passed"].to_numpy(dtype=bool)
        gx, gy = g[x].to_numpy(dtype=float) * xs, g[ycol].to_numpy(dtype=float) * ys
        ax.scatter(gx[ok], gy[ok], s=9, color="0.7", label="passed", linewidths=0)
        ax.scatter(gx[~ok], gy[~ok], s=12, color="#b3261e", marker="x", label="failed", linewidths=1)
        w = worst[worst["controller"] == name]
        wx, wy = w[x].to_numpy(dtype=float) * xs, w[ycol].to_numpy(dtype=float) * ys
        ax.scatter(wx, wy, s=70, facecolors="none", edgecolors="k", linewidths=1.2, label="worst runs")
        for sx, sy, sample in zip(wx, wy, w["sample"], strict=True):
            ax.annotate(str(int(sample)), (sx, sy), xytext=(4, 3), textcoords="offset points", fontsize=7)
        ax.set_title(f"{name}: {int((~ok).sum())} of {len(g)} runs fail", fontsize=9)
        ax.set_xlabel(xl)
        ax.grid(alpha=0.3)
    for ax in axes[len(controllers):]:
        ax.set_visible(False)
    for ax in axes[::ncols]:
        ax.set_ylabel(yl)
    axes[0].legend(fontsize=7, loc="best")
    return fig
