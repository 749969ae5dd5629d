"""The energy stage: the hybrid actuator against a valve-controlled system (paper section 3).

Both systems track the same step, sine and saw references at k = 10 kN/m with the paper's PID
gains of Table 2; the stage stores the energy of each system under every accounting, the saving
percentages next to the paper's, the tracking errors, the assumptions, the time series (MCAP) and
the figures in the style of the paper's Figs. 5-8 (forces in N; each test's time series as SVG,
zoomable in the report).
"""

from __future__ import annotations

import logging
import time
from typing import TYPE_CHECKING

from workbench.pipelines.errors import PipelineError
from workbench.pipelines.stages.engine import (
    Artefacts,
    ProgressFactory,
    Stage,
    StageResult,
    StepFn,
    execute,
    steps,
)

if TYPE_CHECKING:
    from workbench.datasets import Store

log = logging.getLogger(__name__)

STAGE = "energy"
TESTS = ("step", "sine", "saw")
STAGE_DEF = Stage(STAGE, __name__)


def energy(store: Store, *, tests: tuple[str, ...] = TESTS, noise: bool = False, derivative_filter_s: float | None = None,
           seed: int = 0, force: bool = False, progress_factory: ProgressFactory | None = None) -> StageResult:
    """The energy comparison as one ``energy`` version (a cache hit when nothing changed).

    ``progress_factory``: one progress line per step: each closed-loop run (``step hybrid``,
    ``step valve``, ...), the figures and the recording written."""
    unknown = set(tests) - set(TESTS)
    if unknown or not tests:
        raise PipelineError(f"--tests: unknown test(s) {sorted(unknown)}; valid: {', '.join(TESTS)}")
    params = {"tests": list(tests), "noise": noise, "derivative_filter_s": derivative_filter_s, "seed": seed}
    with steps(progress_factory, "energy") as step:
        return execute(store, STAGE_DEF, params, [],
                       lambda: _compute(tests, noise, derivative_filter_s, seed, params, step), force=force)


def _compute(tests, noise, derivative_filter_s, seed, params, step: StepFn) -> Artefacts:
    import numpy as np
    import pandas as pd

    from workbench.design import paper
    from workbench.pipelines.analysis.energy import compare_energy, describe_test
    from workbench.pipelines.figures.energy import energy_figures
    from workbench.pipelines.figures.png import figure_png, figure_svg
    from workbench.pipelines.io.rigio import t_ns_of

    result = compare_energy(tuple(tests), noise=noise, derivative_filter_s=derivative_filter_s, seed=seed,
                            progress=step)
    table = pd.DataFrame(result.table())
    table["paper_saving_percent"] = [paper.PAPER_ENERGY_SAVINGS_PERCENT[t] for t in table["test"]]

    start_ns = time.time_ns()  # the simulated run's wall-clock start: absolute MCAP log times

    def write(d) -> None:
        with d.recording("energy", session={"stage": STAGE}, manifest={"params": params},
                         start_ns=start_ns) as mc:
            runs = [(tc, run) for tc in result.tests for run in (tc.hybrid, tc.valve)]
            for i, (tc, run) in enumerate(runs):
                step("recording", i / len(runs))
                cols = {k: np.asarray(v, dtype=float) for k, v in run.columns.items() if k != "t_s"}
                mc.write_columns(f"/energy/{tc.test}/{run.system}", t_ns_of(run.columns["t_s"], start_ns), cols,
                                 message_type=f"workbench_msgs/msg/Energy{run.system.capitalize()}")

    art = Artefacts(writers=[write])
    art.table("energy", table, units={c: ("J" if c.endswith("_j") else "%" if c.endswith("_percent")
                                          else "N" if c.endswith("_n") else "m^3" if c.endswith("_m3")
                                          else "") for c in table.columns if c != "test"})
    step("figures", 0.0)
    figs = energy_figures(result)
    for i, (name, fig) in enumerate(figs.items()):
        step("figures", i / len(figs))
        if name == "energy_summary":
            art.figure(f"{name}.png", figure_png(fig), "Energy of each test under every accounting, and the "
                       "savings next to the paper's")
        else:  # a test's 40 s time series: zoomable in the report
            test = name.removeprefix("energy_")
            art.figure(f"{name}.svg", figure_svg(fig).encode(), f"{describe_test(test)}: force, chamber pressures "
                       "and flows of both systems")
    art.manifest.update({
        "assumptions": result.assumptions,
        "report_tables": ["energy"],
        "paper_savings_percent": paper.PAPER_ENERGY_SAVINGS_PERCENT,
        "notes": ["Savings depend mostly on two assumptions: sensor noise through an unfiltered derivative "
                  "term (the hybrid's PWM chatter and copper loss) and whether the valve system is charged "
                  "for a fixed pump (all excess flow over the relief) or only for the flow it draws. See "
                  "rig/ENERGY.md."],
    })
    return art
