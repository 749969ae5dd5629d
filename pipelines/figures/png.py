"""Figures as PNG bytes, for the store and the report."""

from __future__ import annotations

import io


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
