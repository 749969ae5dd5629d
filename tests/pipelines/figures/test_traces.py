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
