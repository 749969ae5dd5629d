"""Pictures of a QFT design (matplotlib, Agg): functions taking design result objects -> Figure.

* :func:`nichols_chart` / :func:`nichols_bounds` — the bounds of every design frequency on the
  Nichols chart with python-control's grid: boundary curves (one colour per frequency), the
  forbidden side shaded, the nominal loop with its design frequencies labelled (the seed paper's
  Fig. 15); :func:`nichols_panels` one chart per spec;
* :func:`templates_figure` — the templates; :func:`bode_loop` — Bode of G, F, L0 and the family;
* :func:`spec_margins_figure` — |T|, |S|, |P S|, |G S| over the family against their bounds;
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


def _freq(num, den, w: np.ndarray) -> np.ndarray:
    s = 1j * np.asarray(w, dtype=float)
    return np.polyval(np.asarray(num, dtype=float), s) / np.polyval(np.asarray(den, dtype=float), s)


def _tf_freq(sys, w: np.ndarray) -> np.ndarray:
    return _freq(sys.num[0][0], sys.den[0][0], w)


def _colours(n: int):
    return plt.get_cmap("viridis")(np.linspace(0.0, 0.9, max(n, 1)))


def nichols_phase_deg(loop: np.ndarray) -> np.ndarray:
    """Unwrapped phase of a loop response in degrees, shifted into (-360, 0] at its maximum."""
    phase = np.degrees(np.unwrap(np.angle(loop)))
    if phase.max() > 0:
        phase = phase - 360.0 * np.ceil(phase.max() / 360.0)
    return phase


def intervals_from_frame(df, spec: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(omegas, phases, intervals (n_omega, n_phase, K, 2)) of one spec from ``bounds.parquet``
    (``Bounds.to_frame``: one row per forbidden interval), NaN padded like ``Bounds.intervals``."""
    sub = df[df["spec"] == spec]
    omegas = np.unique(df["omega_rad_s"].to_numpy(dtype=float))
    phases = np.unique(df["phase_deg"].to_numpy(dtype=float))
    iw = np.searchsorted(omegas, sub["omega_rad_s"].to_numpy(dtype=float))
    ip = np.searchsorted(phases, sub["phase_deg"].to_numpy(dtype=float))
    key = iw * len(phases) + ip
    order = np.lexsort((sub["lo_db"].to_numpy(dtype=float), key))
    key_sorted = key[order]
    first = np.r_[0, np.flatnonzero(np.diff(key_sorted)) + 1]
    slot = np.arange(len(key_sorted)) - np.repeat(first, np.diff(np.r_[first, len(key_sorted)]))
    k_max = int(slot.max()) + 1 if len(slot) else 1
    arr = np.full((len(omegas), len(phases), k_max, 2), np.nan)
    arr[iw[order], ip[order], slot, 0] = sub["lo_db"].to_numpy(dtype=float)[order]
    arr[iw[order], ip[order], slot, 1] = sub["hi_db"].to_numpy(dtype=float)[order]
    return omegas, phases, arr


def _draw_bounds(ax, omegas: np.ndarray, phases: np.ndarray, arr: np.ndarray, mag_range_db: tuple[float, float],
                 *, label: bool = True, shade_db: float | None = None) -> None:
    """Each design frequency's bound as its boundary curves (solid, one colour per frequency) with
    a band of ``shade_db`` (default 5 % of the magnitude range) shaded on the forbidden side of
    each curve, so that overlapping bounds stay readable; a forbidden region narrower than two
    bands is shaded whole."""
    lo_clip, hi_clip = mag_range_db
    band = shade_db if shade_db is not None else 0.05 * (hi_clip - lo_clip)
    colours = _colours(len(omegas))
    for i, w in enumerate(omegas):
        for k in range(arr.shape[2]):
            lo, hi = arr[i, :, k, 0], arr[i, :, k, 1]
            ok = ~np.isnan(lo)
            if not np.any(ok):
                continue
            lo_c = np.where(ok, np.clip(lo, lo_clip, hi_clip), np.nan)
            hi_c = np.where(ok, np.clip(hi, lo_clip, hi_clip), np.nan)
            lo_edge = np.where(ok & np.isfinite(lo), lo_c, np.nan)
            hi_edge = np.where(ok & np.isfinite(hi), hi_c, np.nan)
            with np.errstate(invalid="ignore"):
                ax.fill_between(phases, lo_edge, np.fmin(lo_edge + band, hi_c), color=colours[i], alpha=0.3,
                                linewidth=0)
                ax.fill_between(phases, np.fmax(hi_edge - band, lo_c), hi_edge, color=colours[i], alpha=0.3,
                                linewidth=0)
            first = label and k == 0
            ax.plot(phases, hi_edge, "-", lw=1.3, color=colours[i], label=f"B({w:g} rad/s)" if first else None)
            ax.plot(phases, lo_edge, "-", lw=1.3, color=colours[i])


def _draw_loop(ax, omegas: np.ndarray, loop_w: np.ndarray, loop: np.ndarray, *, name: str = "L0 = G P0") -> None:
    phase = nichols_phase_deg(loop)
    ax.plot(phase, 20 * np.log10(np.abs(loop)), "k-", lw=1.6, label=name)
    colours = _colours(len(omegas))
    phd = np.interp(np.log(omegas), np.log(loop_w), phase)
    magd = np.interp(np.log(omegas), np.log(loop_w), 20 * np.log10(np.abs(loop)))
    ax.scatter(phd, magd, c=colours, edgecolors="k", zorder=5, s=36)
    for w, x, y in zip(omegas, phd, magd, strict=True):
        ax.annotate(f"{w:g}", (x, y), xytext=(5, 4), textcoords="offset points", fontsize=7, zorder=6)


def _nichols_axes(ax, mag_range_db, phase_range_deg, grid: bool = True) -> None:
    ax.set_xlim(*phase_range_deg)
    ax.set_ylim(*mag_range_db)
    if grid:
        import control

        control.nichols_grid(ax=ax, line_style=":", label_cl_phases=False)
        ax.set_xlim(*phase_range_deg)
        ax.set_ylim(*mag_range_db)
    ax.set_xlabel("open-loop phase [deg]")
    ax.set_ylabel("open-loop magnitude [dB]")


def nichols_chart(omegas: np.ndarray, phases: np.ndarray, arr: np.ndarray, loop_w: np.ndarray | None = None,
                  loop: np.ndarray | None = None, *, title: str = "QFT bounds and the nominal loop",
                  mag_range_db: tuple[float, float] = (-40.0, 80.0),
                  phase_range_deg: tuple[float, float] = (-360.0, 0.0)) -> Figure:
    """The Nichols chart (python-control's ``nichols_grid``: closed-loop gain contours) with the
    bounds ``arr`` (``Bounds.intervals[spec]``) drawn per design frequency, the forbidden side
    shaded, and the nominal loop (``loop`` at ``loop_w``) with its design frequencies labelled."""
    fig = Figure(figsize=(9, 6.5))
    ax = fig.add_subplot(1, 1, 1)
    _nichols_axes(ax, mag_range_db, phase_range_deg)
    _draw_bounds(ax, omegas, phases, arr, mag_range_db)
    if loop is not None and loop_w is not None:
        _draw_loop(ax, omegas, loop_w, loop)
    ax.set_title(title)
    ax.legend(fontsize=7, loc="upper left", ncols=2)
    fig.tight_layout()
    return fig


def nichols_panels(omegas: np.ndarray, phases: np.ndarray, by_spec: dict[str, np.ndarray],
                   loop_w: np.ndarray | None = None, loop: np.ndarray | None = None, *,
                   mag_range_db: tuple[float, float] = (-40.0, 80.0),
                   phase_range_deg: tuple[float, float] = (-360.0, 0.0)) -> Figure:
    """One small Nichols chart per spec (``by_spec``: spec -> intervals), the same loop on each."""
    n = len(by_spec)
    ncols = 2 if n > 1 else 1
    nrows = int(np.ceil(n / ncols))
    fig = Figure(figsize=(9, 3.6 * nrows))
    for j, (spec, arr) in enumerate(by_spec.items()):
        ax = fig.add_subplot(nrows, ncols, j + 1)
        _nichols_axes(ax, mag_range_db, phase_range_deg)
        _draw_bounds(ax, omegas, phases, arr, mag_range_db, label=j == 0)
        if loop is not None and loop_w is not None:
            _draw_loop(ax, omegas, loop_w, loop)
        ax.set_title(spec.replace("_", " "), fontsize=10)
        if j == 0:
            ax.legend(fontsize=6, loc="upper left", ncols=2)
    fig.tight_layout()
    return fig


def nichols_bounds(bounds, G=None, family=None, *, spec: str = "combined", omega_loop_rad_s: np.ndarray | None = None,
                   mag_range_db: tuple[float, float] = (-40.0, 80.0),
                   phase_range_deg: tuple[float, float] = (-360.0, 0.0)) -> Figure:
    """:func:`nichols_chart` of a ``Bounds`` object (one spec or ``"combined"``) with the nominal
    loop G P0 (needs ``G`` and ``family``)."""
    loop_w = loop = None
    if G is not None and family is not None:
        w_min, w_max = bounds.omegas_rad_s.min(), bounds.omegas_rad_s.max()
        loop_w = omega_loop_rad_s if omega_loop_rad_s is not None else np.geomspace(w_min / 10, w_max * 10, 1000)
        loop = _tf_freq(G, loop_w) * family.nominal_response(loop_w)
    return nichols_chart(np.asarray(bounds.omegas_rad_s), np.asarray(bounds.phases_deg), bounds.intervals[spec],
                         loop_w, loop, title=f"QFT bounds ({spec}) and the nominal loop",
                         mag_range_db=mag_range_db, phase_range_deg=phase_range_deg)


def templates_figure(df, nominal_phase_deg: np.ndarray | None = None) -> Figure:
    """The plant templates at every design frequency on the Nichols plane (``templates.parquet``:
    omega_rad_s, phase_deg, mag_db per point), each with its nominal point marked."""
    fig = Figure(figsize=(8, 5))
    ax = fig.add_subplot(1, 1, 1)
    omegas = np.unique(df["omega_rad_s"].to_numpy(dtype=float))
    colours = _colours(len(omegas))
    for i, w in enumerate(omegas):
        g = df[df["omega_rad_s"] == w]
        ax.scatter(g["phase_deg"], g["mag_db"], s=3, color=colours[i], label=f"{w:g} rad/s")
    ax.set_xlabel("plant phase [deg]")
    ax.set_ylabel("plant magnitude [dB]")
    ax.set_title("templates: the family's frequency response at each design frequency")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7, ncols=2, markerscale=4)
    fig.tight_layout()
    return fig


def bode_loop(w: np.ndarray, G, F, p_family: np.ndarray, p0: np.ndarray) -> Figure:
    """Bode magnitude and phase of G, F, the nominal loop L0 = G P0 and the family's band
    (``p_family``: (n_omega, n_plants) responses, ``p0`` the nominal)."""
    fig = Figure(figsize=(9, 6.5))
    axm, axp = fig.subplots(2, 1, sharex=True)
    band = 20 * np.log10(np.abs(p_family))
    axm.fill_between(w, band.min(axis=1), band.max(axis=1), color="0.8", label="plant family |P| [N/duty]")
    ph_band = np.degrees(np.unwrap(np.angle(p_family), axis=0))
    axp.fill_between(w, ph_band.min(axis=1), ph_band.max(axis=1), color="0.8")
    curves = [("G [duty/N]", _tf_freq(G, w), "C0"), ("L0 = G P0 [-]", _tf_freq(G, w) * p0, "k")]
    if F is not None:
        curves.insert(1, ("F [-]", _tf_freq(F, w), "C1"))
    for name, h, c in curves:
        axm.semilogx(w, 20 * np.log10(np.abs(h)), color=c, lw=1.4, label=name)
        axp.semilogx(w, np.degrees(np.unwrap(np.angle(h))), color=c, lw=1.4)
    axm.axhline(0.0, color="k", lw=0.6)
    axm.set_ylabel("magnitude [dB]")
    axp.set_ylabel("phase [deg]")
    axp.set_xlabel("frequency [rad/s]")
    axm.set_title("Bode: controller G, prefilter F, nominal loop L0 and the plant family")
    for ax in (axm, axp):
        ax.set_xscale("log")
        ax.grid(True, which="both", alpha=0.3)
    axm.legend(fontsize=8, loc="lower left")
    fig.tight_layout()
    return fig


_SPEC_PANELS = (("robust_stability", "t_max_db", "robust_stability_limit_db", "|T| (robust stability)"),
                ("sensitivity", "sensitivity_max_db", "sensitivity_limit_db", "|S| (output disturbance)"),
                ("input_disturbance", "input_disturbance_max_db", "input_disturbance_limit_db",
                 "|P S| (input disturbance) [N/duty]"),
                ("control_effort", "control_effort_max_db", "control_effort_limit_db", "|G S| (control effort) [duty/N]"))


def spec_margins_figure(per_frequency) -> Figure:
    """The worst case over the family of every frequency-domain spec against its bound
    (``analysis.parquet``: ``<spec>_max_db`` and ``<spec>_limit_db`` per frequency)."""
    panels = [p for p in _SPEC_PANELS if p[1] in per_frequency and p[2] in per_frequency]
    n = max(len(panels), 1)
    ncols = 2 if n > 1 else 1
    nrows = int(np.ceil(n / ncols))
    fig = Figure(figsize=(9, 3.2 * nrows))
    w = per_frequency["omega_rad_s"].to_numpy(dtype=float)
    for j, (_spec, vcol, lcol, name) in enumerate(panels):
        ax = fig.add_subplot(nrows, ncols, j + 1)
        v = per_frequency[vcol].to_numpy(dtype=float)
        lim = per_frequency[lcol].to_numpy(dtype=float)
        ax.semilogx(w, v, color="C0", lw=1.4, label="max over the family")
        ax.semilogx(w, lim, "r--", lw=1.2, label="bound")
        ax.fill_between(w, v, lim, where=v > lim, color="r", alpha=0.3, label="violated")
        ax.set_title(name, fontsize=10)
        ax.set_xlabel("frequency [rad/s]")
        ax.set_ylabel("magnitude [dB]")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    fig.tight_layout()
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
    fig.tight_layout()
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
    fig.tight_layout()
    return fig
