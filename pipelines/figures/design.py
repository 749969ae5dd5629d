"""Pictures of a QFT design (matplotlib, Agg): functions taking design result objects -> Figure.

* :func:`nichols_bounds` — the bounds of every design frequency on the Nichols chart (one colour
  per frequency, open intervals drawn to the plot edge), the nominal loop and its
  design-frequency markers (the seed paper's Fig. 15);
* :func:`closed_loop_envelopes` — max/min of |T| (without prefilter) or |F T| (with) over the
  family against |Tu| and |Tl| (Figs. 13 and 14);
* :func:`step_envelope` — the step envelope of F T over the family with the Tl/Tu step
  responses (Fig. 12).
"""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402


def _loop_nichols(G, bounds, w: np.ndarray, family=None):
    num = np.asarray(G.num[0][0], dtype=float)
    den = np.asarray(G.den[0][0], dtype=float)
    s = 1j * w
    gw = np.polyval(num, s) / np.polyval(den, s)
    p0 = family.nominal_response(w) if family is not None else None
    return gw, p0


def nichols_bounds(bounds, G=None, family=None, *, spec: str = "combined", omega_loop_rad_s: np.ndarray | None = None,
                   mag_range_db: tuple[float, float] = (-60.0, 100.0),
                   phase_range_deg: tuple[float, float] = (-360.0, 0.0)) -> Figure:
    """Nichols chart of ``bounds`` (one spec or ``"combined"``) with the nominal loop G P0.

    Each forbidden interval at each phase is drawn as a vertical segment (clipped to
    ``mag_range_db``), so closed regions and split bounds show as they are; the boundary
    (edges of the intervals) is drawn as dots. The nominal loop needs ``G`` and ``family``.
    """
    fig = Figure(figsize=(8, 6))
    ax = fig.add_subplot(1, 1, 1)
    arr = bounds.intervals[spec]
    ph = bounds.phases_deg
    colours = plt.get_cmap("viridis")(np.linspace(0, 1, len(bounds.omegas_rad_s)))
    lo_clip, hi_clip = mag_range_db
    for i, w in enumerate(bounds.omegas_rad_s):
        iv = arr[i]
        for k in range(iv.shape[1]):
            lo = iv[:, k, 0]
            hi = iv[:, k, 1]
            ok = ~np.isnan(lo)
            if not np.any(ok):
                continue
            lo_c = np.clip(lo[ok], lo_clip, hi_clip)
            hi_c = np.clip(hi[ok], lo_clip, hi_clip)
            ax.vlines(ph[ok], lo_c, hi_c, color=colours[i], alpha=0.08, linewidth=1)
            edge_lo = np.isfinite(lo[ok])
            edge_hi = np.isfinite(hi[ok])
            ax.plot(ph[ok][edge_lo], lo_c[edge_lo], ".", ms=1.2, color=colours[i])
            ax.plot(ph[ok][edge_hi], hi_c[edge_hi], ".", ms=1.2, color=colours[i],
                    label=f"{w:g} rad/s" if k == 0 else None)
    if G is not None and family is not None:
        w_min, w_max = bounds.omegas_rad_s.min(), bounds.omegas_rad_s.max()
        w = omega_loop_rad_s if omega_loop_rad_s is not None else np.geomspace(w_min / 10, w_max * 10, 1000)
        gw, p0 = _loop_nichols(G, bounds, w, family)
        loop = gw * p0
        phase = np.degrees(np.unwrap(np.angle(loop)))
        phase = phase - 360.0 * np.ceil(phase.max() / 360.0) if phase.max() > 0 else phase
        ax.plot(phase, 20 * np.log10(np.abs(loop)), "k-", lw=1.5, label="nominal loop L0")
        gd, pd_ = _loop_nichols(G, bounds, np.asarray(bounds.omegas_rad_s), family)
        ld = gd * pd_
        phd = np.interp(np.log(bounds.omegas_rad_s), np.log(w), phase)
        ax.scatter(phd, 20 * np.log10(np.abs(ld)), c=colours, edgecolors="k", zorder=5, s=30)
    ax.set_xlim(*phase_range_deg)
    ax.set_ylim(*mag_range_db)
    ax.set_xlabel("open-loop phase [deg]")
    ax.set_ylabel("open-loop magnitude [dB]")
    ax.set_title(f"QFT bounds ({spec}) and nominal loop")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7, loc="upper left", markerscale=6)
    return fig


def closed_loop_envelopes(report, *, with_prefilter: bool = True) -> Figure:
    """|T| (or |F T|) max/min over the family against |Tu| and |Tl|, from a ``CheckReport``."""
    c = report.curves
    fig = Figure(figsize=(7, 4.5))
    ax = fig.add_subplot(1, 1, 1)
    w = c["omega_rad_s"]
    if with_prefilter and "ft_db_max" in c:
        ax.fill_between(w, c["ft_db_min"], c["ft_db_max"], color="C0", alpha=0.4, label="|F T| over the family")
        title = "closed loop with prefilter"
    else:
        ax.fill_between(w, c["t_db_min"], c["t_db_max"], color="C0", alpha=0.4, label="|T| over the family")
        title = "closed loop without prefilter"
    if "tu_db" in c:
        ax.semilogx(w, c["tu_db"], "r--", label="|Tu|")
        ax.semilogx(w, c["tl_db"], "g--", label="|Tl|")
    ax.set_xscale("log")
    ax.set_ylim(max(-120.0, float(np.nanmin(c.get("tl_db", c["t_db_min"]))) - 10), 10)
    ax.set_xlabel("frequency [rad/s]")
    ax.set_ylabel("magnitude [dB]")
    ax.set_title(title)
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    return fig


def step_envelope(report) -> Figure:
    """Step envelope of F T over the family with the Tl/Tu step responses (needs a report of
    :func:`workbench.design.check` run with a prefilter)."""
    c = report.curves
    fig = Figure(figsize=(7, 4.5))
    ax = fig.add_subplot(1, 1, 1)
    if "step_t_s" not in c:
        ax.text(0.5, 0.5, "no step responses in this report", ha="center", transform=ax.transAxes)
        return fig
    t = c["step_t_s"]
    ax.fill_between(t, c["step_y_min"], c["step_y_max"], color="C0", alpha=0.4, label="F T over the family")
    ax.plot(t, c["step_tu"], "r--", label="Tu")
    ax.plot(t, c["step_tl"], "g--", label="Tl")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("normalised force [-]")
    ax.set_title("step responses")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    return fig
