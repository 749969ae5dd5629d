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
    assert isinstance(fig, Figure) and len(fig.axes) == 4
    assert "fit" in fig.axes[0].get_title()
    # the residual tests as MATLAB's resid draws them: a bar per lag, the 99 % band
    res = models[0].residual
    auto_ax, x_ax = fig.axes[2], fig.axes[3]
    assert len(auto_ax.patches) >= res.max_lag and len(x_ax.patches) >= 2 * res.max_lag + 1
    band = [p for p in auto_ax.patches if p.get_label() == "99 % band"]
    assert len(band) == 1
    assert np.isclose(band[0].get_height() if hasattr(band[0], "get_height") else 0.0, 2 * res.auto_band) or \
        np.isclose(np.ptp(band[0].get_xy()[:, 1]), 2 * res.auto_band)
    assert ("white" if res.auto_passed else "outside") in auto_ax.get_title()
    fig2 = plot_frequency_responses(models, frfs)
    assert isinstance(fig2, Figure) and len(fig2.axes) == 2
    assert len(fig2.axes[0].lines) == 4  # a model line and FRF points per experiment
    assert len(fig2.axes[0].collections) >= 2  # the FRF points' standard deviations (error bars)
