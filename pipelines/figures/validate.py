"""Figures of the validation stage, in the style of the seed paper's Figs. 16-23.

Each function takes recordings (``workbench.rig.base.Recording``) and returns a matplotlib
``Figure``; nothing is written here. The long traces (ladders, envelopes) are drawn decimated
(:func:`workbench.pipelines.figures.png.decimate`: every bin's minimum and maximum) for the
stage to store them as zoomable SVG. Forces are in N; the paper's unit only on request
(``paper_units``, for a comparison with the paper).
"""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from workbench.design.paper import force_n_to_paper  # noqa: E402
from workbench.pipelines.figures.png import decimate  # noqa: E402

COLOURS = {"qft": "#1f77b4", "paper": "#2ca02c", "pid75": "#d62728", "pid30": "#ff7f0e"}


def ladder_figure(title: str, runs: dict, *, paper_units: bool = False):
    """Force against set-point for each controller of one scenario (``runs``: name -> Recording)."""
    fig, (ax, axu) = plt.subplots(2, 1, figsize=(9, 6), sharex=True, height_ratios=(3, 1.3))
    conv = force_n_to_paper if paper_units else (lambda x: x)
    unit = "daN (paper unit)" if paper_units else "N"
    first = True
    # the QFT controller last, so that it is drawn on top
    for name, rec in sorted(runs.items(), key=lambda kv: kv[0] == "qft"):
        t = np.asarray(rec["t_s"])
        if first and "setpoint_n" in rec.columns:
            ax.plot(*decimate(t, np.asarray(conv(np.asarray(rec["setpoint_n"])))), "k--", lw=1.2, label="set-point")
            first = False
        lw = 1.8 if name == "qft" else 1.1
        ax.plot(*decimate(t, np.asarray(conv(np.asarray(rec["force_n"])))), lw=lw, color=COLOURS.get(name), label=name)
        axu.plot(*decimate(t, np.asarray(rec["duty"])), lw=0.8, color=COLOURS.get(name), label=name,
                 alpha=1.0 if name == "qft" else 0.6)
    ax.set_ylabel(f"force [{unit}]")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right", fontsize=8)
    axu.set_ylabel("duty [-]")
    axu.set_xlabel("time [s]")
    axu.grid(alpha=0.3)
    fig.tight_layout()
    return fig


def envelope_figure(title: str, rec, steps, ts_s: float, tl, tu):
    """One closed-loop run with the Tl/Tu step envelope drawn at every step (the QFT promise)."""
    from workbench.pipelines.analysis.metrics import envelope_responses

    fig, ax = plt.subplots(figsize=(9, 4))
    t = np.asarray(rec["t_s"])
    y = np.asarray(rec["force_n"])
    ax.plot(*decimate(t, y), lw=1.0, color=COLOURS["qft"], label="force")
    if "setpoint_n" in rec.columns:
        ax.plot(*decimate(t, np.asarray(rec["setpoint_n"])), "k--", lw=1.0, label="set-point")
    n = len(t)
    # the envelope bands are smooth step responses: every k-th sample draws them (a few hundred per step)
    stride = max(1, n // (2 * max(len(steps), 1) * 200))
    for i, (start, r0, r1) in enumerate(steps):
        stop = min(steps[i + 1][0] if i + 1 < len(steps) else n, n)
        if start + 2 >= stop:
            continue
        tt = np.arange(stop - start) * ts_s
        yl, yu = envelope_responses(tl, tu, tt)
        keep = np.unique(np.r_[np.arange(0, stop - start, stride), stop - start - 1])
        ax.fill_between(t[start:stop][keep], (r0 + (r1 - r0) * yl)[keep], (r0 + (r1 - r0) * yu)[keep],
                        color="0.75", alpha=0.6,
                        label="Tl/Tu envelope" if i == 0 else None)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("force [N]")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return fig


def comparison_figure(metrics) -> plt.Figure:
    """Worst overshoot and IAE per stiffness, QFT against the PID baselines (ladders only)."""
    fig, (a1, a2) = plt.subplots(1, 2, figsize=(10, 3.8))
    lad = metrics[metrics["kind"] == "ladder"]
    for name, g in lad.groupby("controller"):
        agg = g.groupby("stiffness_n_per_m").agg(overshoot=("overshoot", "max"), iae=("iae_n_s", "sum"))
        k = agg.index.to_numpy() / 1e3
        a1.plot(k, 100 * agg["overshoot"], "o-", color=COLOURS.get(name), label=name)
        a2.plot(k, agg["iae"], "o-", color=COLOURS.get(name), label=name)
    a1.set_xlabel("stiffness [kN/m]")
    a1.set_ylabel("worst overshoot on the ladder [%]")
    a2.set_xlabel("stiffness [kN/m]")
    a2.set_ylabel("IAE over the ladder [N s]")
    for a in (a1, a2):
        a.grid(alpha=0.3)
        a.legend(fontsize=8)
    fig.tight_layout()
    return fig
