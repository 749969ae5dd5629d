"""Figures as PNG bytes or inline SVG, for the store and the report, and the decimation of the
long traces drawn in the SVG ones (the report zooms and pans them)."""

from __future__ import annotations

import io
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import numpy as np

#: Points kept per trace of a zoomable (SVG) figure: a 20 s ladder at 1 kHz keeps its every peak
#: (min and max of each bin) in about a tenth of its samples.
TRACE_POINTS = 2400


def decimate(t: np.ndarray, y: np.ndarray, max_points: int = TRACE_POINTS) -> tuple[np.ndarray, np.ndarray]:
    """``(t, y)`` thinned to at most about ``max_points`` points for drawing: the samples are cut
    into ``max_points / 2`` equal bins and each keeps its minimum and its maximum (in time order),
    so overshoots, spikes and saturation edges survive; the first and last samples are kept.
    Shorter traces come back unchanged."""
    import numpy as np

    t = np.asarray(t)
    y = np.asarray(y)
    n = len(y)
    if n <= max_points:
        return t, y
    bins = max(1, max_points // 2)
    width = -(-n // bins)  # ceil
    pad = bins * width - n
    yy = np.concatenate([y, np.full(pad, y[-1])]) if pad else y
    blocks = yy.reshape(bins, width)
    base = np.arange(bins) * width
    nan = np.isnan(blocks)  # a NaN (a gap in the trace) is never a bin's extreme unless all of it is
    lo = base + np.argmin(np.where(nan, np.inf, blocks), axis=1)
    hi = base + np.argmax(np.where(nan, -np.inf, blocks), axis=1)
    idx = np.unique(np.concatenate([[0, n - 1], np.minimum(lo, n - 1), np.minimum(hi, n - 1)]))
    return t[idx], y[idx]


def figure_png(fig, dpi: int = 110, *, tight: bool = True) -> bytes:
    """A matplotlib figure as PNG bytes (the figure is closed afterwards). ``tight`` crops to the
    drawn content (``bbox_inches="tight"``, which draws the figure twice); a figure laid out with
    ``tight_layout`` does not need it."""
    import matplotlib.pyplot as plt

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi, bbox_inches="tight" if tight else None)
    plt.close(fig)
    return buf.getvalue()


def figure_svg(fig) -> str:
    """A matplotlib figure as an SVG document for inline use (no XML prolog, no date, stable ids;
    its width follows the page: ``width="100%"`` with the drawing's viewBox). The figure is closed."""
    import re

    import matplotlib
    import matplotlib.pyplot as plt

    buf = io.StringIO()
    with matplotlib.rc_context({"svg.hashsalt": "workbench", "svg.fonttype": "none", "path.simplify": True}):
        fig.savefig(buf, format="svg", metadata={"Date": None})
    plt.close(fig)
    text = buf.getvalue()
    text = text[text.index("<svg"):]
    return re.sub(r'<svg([^>]*?) width="[^"]*" height="[^"]*"', r'<svg\1 width="100%"', text, count=1)
