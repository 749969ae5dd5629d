"""Figures of the energy comparison (the seed paper's Figs. 5–8), from an EnergyComparison.

Each function takes the result of :func:`workbench.pipelines.analysis.energy.compare_energy` and returns a
:class:`matplotlib.figure.Figure` (Agg canvas, nothing shown, nothing written); the caller saves
it. Forces are in N (SI, as everywhere outside the report's comparison with the paper), pressures
in MPa, flows in L/min. The time series of a test are drawn decimated
(:func:`workbench.pipelines.figures.png.decimate`), for the stage to store them as zoomable SVG.

Example::

    result = compare_energy()
    for name, fig in energy_figures(result).items():
        fig.savefig(f"{name}.png", dpi=120)
"""

from __future__ import annotations

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from workbench.design.paper import PAPER_ENERGY_SAVINGS_PERCENT
from workbench.pipelines.analysis.energy import (
    HYBRID_ACCOUNTINGS,
    VALVE_ACCOUNTINGS,
    CaseComparison,
    EnergyComparison,
    describe_test,
)
from workbench.pipelines.figures.png import decimate

_PA_PER_MPA = 1e6
_M3_S_PER_L_MIN = 1e-3 / 60.0
_HYBRID_STYLE = {"color": "tab:blue"}
_VALVE_STYLE = {"color": "tab:red"}


def _figure(width_in: float, height_in: float) -> Figure:
    fig = Figure(figsize=(width_in, height_in), layout="constrained")
    FigureCanvasAgg(fig)
    return fig


def plot_energy_test(case: CaseComparison) -> Figure:
    """Force, pressure and flow of both systems on one test (three stacked panels).

    Force: set-point and both load-cell forces (N). Pressure: p_A and p_B of both (MPa).
    Flow: the hybrid pump's displacement flow D_p·ω and the valve system's supply flow and relief
    flow (L/min). The legend of the first panel states both energies (no-regeneration hybrid,
    fixed-pump valve) and the saving.
    """
    h, v = case.hybrid.columns, case.valve.columns
    fig = _figure(8.0, 8.0)
    ax_f, ax_p, ax_q = fig.subplots(3, 1, sharex=True)
    t = h["t_s"]
    ax_f.plot(*decimate(t, h["setpoint_n"]), "k--", lw=1.0, label="set-point")
    ax_f.plot(*decimate(t, h["force_n"]), lw=1.0, label="hybrid actuator", **_HYBRID_STYLE)
    ax_f.plot(*decimate(v["t_s"], v["force_n"]), lw=1.0, label="valve-controlled", **_VALVE_STYLE)
    ax_f.set_ylabel("force [N]")
    saving = case.saving("hybrid_no_regen", "valve_fixed_pump")
    ax_f.set_title(f"{describe_test(case.test)} — hybrid {case.hybrid.energy_j['hybrid_no_regen']:.0f} J,"
                   f" valve {case.valve.energy_j['valve_fixed_pump']:.0f} J (fixed pump): saving {saving:.1f} %",
                   fontsize=9)
    ax_f.legend(loc="best", fontsize=8)

    ax_p.plot(*decimate(t, h["pressure_a_pa"] / _PA_PER_MPA), lw=1.0, label="hybrid p_A", **_HYBRID_STYLE)
    ax_p.plot(*decimate(t, h["pressure_b_pa"] / _PA_PER_MPA), lw=1.0, ls=":", label="hybrid p_B", **_HYBRID_STYLE)
    ax_p.plot(*decimate(v["t_s"], v["pressure_a_pa"] / _PA_PER_MPA), lw=1.0, label="valve p_A", **_VALVE_STYLE)
    ax_p.plot(*decimate(v["t_s"], v["pressure_b_pa"] / _PA_PER_MPA), lw=1.0, ls=":", label="valve p_B",
              **_VALVE_STYLE)
    ax_p.set_ylabel("pressure [MPa]")
    ax_p.legend(loc="best", fontsize=8, ncols=2)

    ax_q.plot(*decimate(t, h["flow_m3_s"] / _M3_S_PER_L_MIN), lw=1.0, label="hybrid pump D_p ω", **_HYBRID_STYLE)
    ax_q.plot(*decimate(v["t_s"], v["flow_m3_s"] / _M3_S_PER_L_MIN), lw=1.0, label="valve supply flow",
              **_VALVE_STYLE)
    if "relief_flow_m3_s" in v:
        ax_q.plot(*decimate(v["t_s"], v["relief_flow_m3_s"] / _M3_S_PER_L_MIN), lw=1.0, ls="--",
                  color="tab:orange", label="valve relief flow")
    ax_q.set_ylabel("flow [L/min]")
    ax_q.set_xlabel("time [s]")
    ax_q.legend(loc="best", fontsize=8)
    for ax in (ax_f, ax_p, ax_q):
        ax.grid(True, alpha=0.3)
    return fig


def plot_energy_summary(result: EnergyComparison) -> Figure:
    """Energy per test and accounting (left, log scale) and savings next to the paper's (right)."""
    tests = [tc.test for tc in result.tests]
    fig = _figure(10.0, 4.0)
    ax_e, ax_s = fig.subplots(1, 2)
    x = np.arange(len(tests))
    accounts = [("hybrid", a) for a in HYBRID_ACCOUNTINGS] + [("valve", a) for a in VALVE_ACCOUNTINGS]
    width = 0.8 / len(accounts)
    for j, (system, acc) in enumerate(accounts):
        values = [getattr(tc, system).energy_j[acc] for tc in result.tests]
        ax_e.bar(x + (j - (len(accounts) - 1) / 2) * width, values, width, label=acc)
    ax_e.set_yscale("log")
    ax_e.set_xticks(x, tests)
    ax_e.set_ylabel("energy [J]")
    ax_e.legend(fontsize=7)
    ax_e.grid(True, axis="y", alpha=0.3)

    pairs = [("hybrid_no_regen", "valve_fixed_pump"), ("hybrid_no_regen", "valve_on_demand")]
    width = 0.8 / (len(pairs) + 1)
    for j, (hacc, vacc) in enumerate(pairs):
        ax_s.bar(x + (j - len(pairs) / 2) * width, [tc.saving(hacc, vacc) for tc in result.tests], width,
                 label=f"vs {vacc}")
    ax_s.bar(x + (len(pairs) / 2) * width, [PAPER_ENERGY_SAVINGS_PERCENT.get(t, np.nan) for t in tests], width,
             color="grey", label="paper")
    ax_s.axhline(0.0, color="k", lw=0.8)
    ax_s.set_xticks(x, tests)
    ax_s.set_ylabel("saving [%]")
    a = result.assumptions
    tau_s = a.get("derivative_filter_s")
    tau_txt = "off" if tau_s is None else f"{tau_s * 1e3:.0f} ms"
    ax_s.set_title(f"noise {'on' if a.get('noise') else 'off'}, derivative filter {tau_txt}, "
                   f"hybrid without regeneration", fontsize=9)
    ax_s.legend(fontsize=7)
    ax_s.grid(True, axis="y", alpha=0.3)
    return fig


def energy_figures(result: EnergyComparison) -> dict[str, Figure]:
    """``energy_<test>`` for every test plus ``energy_summary``."""
    figs = {f"energy_{tc.test}": plot_energy_test(tc) for tc in result.tests}
    figs["energy_summary"] = plot_energy_summary(result)
    return figs
