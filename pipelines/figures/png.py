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
