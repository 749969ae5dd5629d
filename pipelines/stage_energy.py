"""The energy stage: the hybrid actuator against a valve-controlled system (paper section 3).

Both systems track the same step, sine and saw references at k = 10 kN/m with the paper's PID
gains of Table 2; the stage stores the energy of each system under every accounting, the saving
percentages next to the paper's, the tracking errors, the assumptions, the time series (MCAP) and
the figures in the style of the paper's Figs. 5-8.
"""

from __future__ import annotations

import logging
import time

import numpy as np
import pandas as pd

from workbench.design import paper
from workbench.pipelines.html import figure_png
from workbench.pipelines.provenance import code_version, environment
from workbench.pipelines.rigio import t_ns_of
from workbench.pipelines.stage_acquire import StageResult

log = logging.getLogger(__name__)

STAGE = "energy"
TESTS = ("step", "sine", "saw")


def energy(store, *, tests: tuple[str, ...] = TESTS, noise: bool = False, derivative_filter_s: float | None = None,
           seed: int = 0, force: bool = False) -> StageResult:
    from workbench.pipelines.energy import compare_energy
    from workbench.pipelines.errors import PipelineError
    from workbench.pipelines.figures_energy import energy_figures

    unknown = set(tests) - set(TESTS)
    if unknown or not tests:
        raise PipelineError(f"--tests: unknown test(s) {sorted(unknown)}; valid: {', '.join(TESTS)}")
    params = {"tests": list(tests), "noise": noise, "derivative_filter_s": derivative_filter_s, "seed": seed}
    cv = code_version(STAGE)
    if not force:
        hit = store.find_cached(STAGE, params, [], cv)
        if hit:
            return StageResult(STAGE, hit, True)
    t0 = time.perf_counter()
    result = compare_energy(tuple(tests), noise=noise, derivative_filter_s=derivative_filter_s, seed=seed)
    table = pd.DataFrame(result.table())
    table["paper_saving_percent"] = [paper.PAPER_ENERGY_SAVINGS_PERCENT[t] for t in table["test"]]
    with store.draft(STAGE, params, [], cv) as d:
        d.write_table("energy", table, units={c: ("J" if c.endswith("_j") else "%" if c.endswith("_percent")
                                                  else "N" if c.endswith("_n") else "m^3" if c.endswith("_m3")
                                                  else "") for c in table.columns if c != "test"})
        with d.recording("energy", session={"stage": STAGE}, manifest={"params": params}) as mc:
            for tc in result.tests:
                for run in (tc.hybrid, tc.valve):
                    cols = {k: np.asarray(v, dtype=float) for k, v in run.columns.items() if k != "t_s"}
                    t_ns = t_ns_of(run.columns["t_s"])
                    topic = f"/energy/{tc.test}/{run.system}"
                    for i in range(len(t_ns)):
                        mc.write(topic, int(t_ns[i]), {k: float(v[i]) for k, v in cols.items()})
        figures = {}
        for name, fig in energy_figures(result).items():
            d.write_bytes(f"{name}.png", figure_png(fig))
            figures[f"{name}.png"] = name.replace("_", " ")
        d.manifest.update({
            "assumptions": result.assumptions,
            "figures": figures,
            "report_tables": ["energy"],
            "paper_savings_percent": paper.PAPER_ENERGY_SAVINGS_PERCENT,
            "wall_time_s": time.perf_counter() - t0,
            "environment": environment(),
            "notes": ["Savings depend mostly on two assumptions: sensor noise through an unfiltered derivative "
                      "term (the hybrid's PWM chatter and copper loss) and whether the valve system is charged "
                      "for a fixed pump (all excess flow over the relief) or only for the flow it draws. See "
                      "rig/ENERGY.md."],
        })
    return StageResult(STAGE, d.id, False)
