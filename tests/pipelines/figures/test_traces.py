"""The decimation of the long traces drawn as zoomable SVG."""

from __future__ import annotations

import numpy as np


def test_decimate_keeps_every_extreme_and_the_ends():
    from workbench.pipelines.figures.png import decimate

    t = np.arange(100_003) * 1e-3
    y = np.sin(2 * np.pi * 0.3 * t) + 0.01 * np.random.default_rng(0).standard_normal(len(t))
    y[31_337] = 5.0  # a spike
    y[77_001] = -4.0
    y[50_000] = np.nan  # a gap
    td, yd = decimate(t, y, max_points=2000)
    assert len(td) <= 2002 and td[0] == t[0] and td[-1] == t[-1] and np.all(np.diff(td) > 0)
    assert 5.0 in yd and -4.0 in yd
    # each kept point is a sample of the trace, at its own time
    idx = np.rint(td / 1e-3).astype(int)
    assert np.array_equal(yd, y[idx], equal_nan=True)
    short_t, short_y = decimate(t[:500], y[:500], max_points=2000)
    assert np.array_equal(short_y, y[:500])  # short traces unchanged


def test_render_all_draws_in_forked_processes_the_same_bytes_in_order():
    import matplotlib.pyplot as plt
    import pytest

    from workbench.pipelines.figures.png import Drawing, render_all

    def build():
        out = []
        for i in range(5):
            fig, ax = plt.subplots(figsize=(3, 2))
            ax.plot(np.arange(50), np.sin(np.arange(50) * (i + 1) / 7))
            ax.set_title(f"figure {i}")
            out.append(Drawing(fig, "svg" if i % 2 else "png", dpi=60))
        return out

    serial = render_all(build(), workers=1)
    n_open = len(plt.get_fignums())
    forked = render_all(build(), workers=2)
    assert forked == serial   # same bytes, same order (PNG for even, SVG text for odd)
    assert [type(x) for x in forked] == [bytes, str, bytes, str, bytes]
    assert len({x if isinstance(x, bytes) else x.encode() for x in forked}) == 5
    assert len(plt.get_fignums()) == n_open   # every figure closed in this process too
    with pytest.raises(ValueError, match="png or svg"):
        Drawing(None, "pdf")


def _sine_figure(i: int, pids: list | None = None):
    import os

    from matplotlib.figure import Figure

    if pids is not None:
        pids.append(os.getpid())
    fig = Figure(figsize=(3, 2))
    ax = fig.add_subplot()
    ax.plot(np.arange(50), np.sin(np.arange(50) * (i + 1) / 7))
    ax.set_title(f"figure {i}")
    return fig


def test_a_deferred_drawing_is_built_where_it_is_drawn_with_the_same_bytes():
    """``Drawing(builder)``: render_all builds each figure in the forked child that draws it (the
    parent builds none), and the bytes equal those of the built figure drawn in this process."""
    import functools
    import os

    from workbench.pipelines.figures.png import Drawing, render_all

    built = render_all([Drawing(_sine_figure(i), "svg" if i % 2 else "png", dpi=60) for i in range(4)], workers=1)
    pids: list[int] = []
    deferred = [Drawing(functools.partial(_sine_figure, i, pids), "svg" if i % 2 else "png", dpi=60) for i in range(4)]
    assert all(d.deferred for d in deferred)
    assert render_all(deferred, workers=2) == built
    assert pids == []   # built in the children only (their appends stay there)
    assert render_all(deferred, workers=1) == built and pids == [os.getpid()] * 4   # one worker: built here
