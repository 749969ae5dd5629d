"""Figures return matplotlib Figures with the expected content (Agg backend, nothing saved)."""

from __future__ import annotations

import numpy as np
from matplotlib.figure import Figure

from workbench.ident import fit_p2, frf_prbs
from workbench.pipelines.figures.ident import plot_fit, plot_frequency_responses


def test_fit_and_frf_figures(ref_sim, prbs):
    ts = 0.01
    u = prbs(6, 10, 3)
    models, frfs = [], []
    for i, t2 in enumerate((0.5, 0.3)):
        y = ref_sim(3.0, 0.05, t2, u, ts) + 0.01 * np.random.default_rng(i).standard_normal(u.size)
        models.append(fit_p2(u, y, ts, label=f"e{i}"))
        frfs.append(frf_prbs(u, y, ts, 630))
    fig = plot_fit(models[0], u, ref_sim(3.0, 0.05, 0.5, u, ts) + 0.01 * np.random.default_rng(0).standard_normal(u.size))
    assert isinstance(fig, Figure) and len(fig.axes) == 2
    assert "fit" in fig.axes[0].get_title()
    fig2 = plot_frequency_responses(models, frfs)
    assert isinstance(fig2, Figure) and len(fig2.axes) == 2
    assert len(fig2.axes[0].lines) == 4  # a model line and FRF points per experiment
