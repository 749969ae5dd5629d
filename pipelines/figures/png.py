"""Figures as PNG bytes or inline SVG, for the store and the report, and the decimation of the
long traces drawn in the SVG ones (the report zooms and pans them).

Drawing a figure (matplotlib's text layout and rasterising) is most of the time of the report and
of the validate stage's figures; :func:`render_all` draws a list of figures side by side in
forked processes (each child inherits the figures, or the data and the function that builds one,
nothing is pickled but the result), in the list's order and with the same bytes as drawing them
one by one.
"""

from __future__ import annotations

import io
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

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


@dataclass(frozen=True)
class Drawing:
    """A matplotlib figure to draw as ``kind`` ``"png"`` (:func:`figure_png` with ``dpi`` and
    ``tight``) or ``"svg"`` (:func:`figure_svg`).

    ``fig`` is a built figure, or a function of no arguments that builds one (for instance
    ``functools.partial(ladder_figure, title, runs)``): then the figure is built where it is drawn,
    so :func:`render_all` builds it in a forked process too (building, with its text layout, costs
    about as much as drawing).
    """

    fig: Any
    kind: str = "png"
    dpi: int = 110
    tight: bool = True

    def __post_init__(self) -> None:
        if self.kind not in ("png", "svg"):
            raise ValueError(f"a figure is drawn as png or svg, not {self.kind!r}")

    @property
    def deferred(self) -> bool:
        """Whether the figure is still to be built (``fig`` is its builder)."""
        return callable(self.fig)

    def draw(self) -> bytes | str:
        fig = self.fig() if self.deferred else self.fig
        return figure_png(fig, self.dpi, tight=self.tight) if self.kind == "png" else figure_svg(fig)


def _draw(drawings: Sequence[Drawing], i: int) -> bytes | str:
    return drawings[i].draw()


def render_all(drawings: Sequence[Drawing], *, workers: int | None = None) -> list[bytes | str]:
    """Every drawing's PNG bytes or SVG text, in order; in up to ``workers`` forked processes
    (default: the CPUs this process may use; :func:`workbench.design.run_starts`, which hands the
    figures to the children by fork, only the results come back). Every figure is closed."""
    import matplotlib.pyplot as plt

    from workbench.design import default_workers, run_starts

    try:
        return run_starts(_draw, drawings, [(i,) for i in range(len(drawings))],
                          workers=default_workers() if workers is None else workers)
    finally:
        for d in drawings:   # drawn in a child, a built figure is still open here
            if not d.deferred:
                plt.close(d.fig)
