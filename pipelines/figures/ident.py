"""Identification figures (matplotlib, Agg backend): functions take result objects, return a Figure.

* :func:`plot_fit` — measured vs simulated output with the residual below (the paper's Fig. 10)
  and the residual tests (autocorrelation, input cross-correlation, 99 % bands: MATLAB ``resid``).
* :func:`plot_compare` — a model simulated on validation data (MATLAB ``compare``, its fit) with the
  residual and the same residual tests computed on that data.
* :func:`plot_frequency_responses` — FRF points of every experiment (± one standard deviation)
  with their models, magnitude and phase (the paper's Fig. 11).

Nothing is written to disk here; the identify stage saves the figures.
"""

from __future__ import annotations

from collections.abc import Sequence

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.figure import Figure  # noqa: E402

from workbench.ident import FrfResult, ProcessModel  # noqa: E402


def plot_fit(model: ProcessModel, u: np.ndarray, y: np.ndarray, *, record: int = 0, y_label: str = "force [N]",
             title: str | None = None) -> Figure:
    """Measured ``y`` and the model's simulation (initial state as fitted), the residual, and the
    residual tests of MATLAB's ``resid``: the residual's autocorrelation and the input-residual
    cross-correlation with their 99 % confidence bands (``model.residual``).

    ``u``/``y`` must be the record the model was fitted to (record ``record`` of a joint fit).
    """
    u = np.asarray(u, dtype=float)
    y = np.asarray(y, dtype=float)
    t = np.arange(y.size) * model.ts_s
    y_hat = model.simulate(u, x0="fit" if model.initial == "estimate" else "zero", record=record)
    fit = 100 * (1 - np.linalg.norm(y - y_hat) / np.linalg.norm(y - y.mean()))
    res = model.record_residuals[record] if len(model.record_residuals) > record else model.residual
    return _fit_figure(t, y, y_hat, res, model.ts_s, measured="measured", simulated=f"{model.structure} simulation",
                       y_label=y_label,
                       title=title or f"{model.label or model.structure}: fit {fit:.1f} % (initial state {model.initial})")


def plot_compare(model: ProcessModel, t_s: np.ndarray, y: np.ndarray, y_sim: np.ndarray, res, fit_percent: float,
                 *, y_label: str = "output", part: str = "validation", title: str | None = None) -> Figure:
    """Measured ``y`` and the model's simulation ``y_sim`` at times ``t_s`` (MATLAB ``compare``, its
    NRMSE fit ``fit_percent``), the residual, and ``res`` (a ``ResidualTest`` of that residual
    against the input: MATLAB ``resid``) drawn as in :func:`plot_fit`."""
    t = np.asarray(t_s, dtype=float)
    y = np.asarray(y, dtype=float)
    y_sim = np.asarray(y_sim, dtype=float)
    return _fit_figure(t, y, y_sim, res, model.ts_s, measured=f"measured ({part})",
                       simulated=f"{model.structure} simulation", y_label=y_label,
                       title=title or f"{model.label or model.structure} on the {part} data: fit {fit_percent:.1f} % "
                                      "(NRMSE, simulated, initial state estimated)")


def _fit_figure(t: np.ndarray, y: np.ndarray, y_model: np.ndarray, res, ts_s: float, *, measured: str,
                simulated: str, y_label: str, title: str) -> Figure:
    """The measured output against the model's, the residual, and the residual tests (MATLAB
    ``resid``) below them: the layout :func:`plot_fit` and :func:`plot_compare` share."""
    fig = plt.figure(figsize=(9, 7.5))
    gs = fig.add_gridspec(3, 2, height_ratios=[2.4, 1.0, 1.4])
    ax1 = fig.add_subplot(gs[0, :])
    ax2 = fig.add_subplot(gs[1, :], sharex=ax1)
    ax3 = fig.add_subplot(gs[2, 0])
    ax4 = fig.add_subplot(gs[2, 1])
    ax1.plot(t, y, lw=0.8, label=measured)
    ax1.plot(t, y_model, lw=0.8, label=simulated)
    ax1.set_ylabel(y_label)
    ax1.legend(loc="best", fontsize=8)
    ax1.set_title(title)
    ax1.grid(True, alpha=0.3)
    ax2.plot(t, y - y_model, lw=0.6, color="k")
    ax2.set_ylabel("residual")
    ax2.set_xlabel("time [s]")
    ax2.grid(True, alpha=0.3)
    _resid_panels(ax3, ax4, res, ts_s)
    fig.tight_layout()
    return fig


def _resid_panels(ax_auto, ax_x, res, ts_s: float) -> None:
    """Autocorrelation of the residual (lags 1..M) and input-residual cross-correlation (-M..M)
    with their 99 % bands, as MATLAB's ``resid`` draws them."""
    m = res.max_lag
    lag_a = np.arange(1, m + 1)
    ax_auto.bar(lag_a, res.autocorr, width=0.6, color="C0")
    ax_auto.axhspan(-res.auto_band, res.auto_band, color="C2", alpha=0.15, label="99 % band")
    ax_auto.axhline(0.0, color="k", lw=0.6)
    verdict = "white" if res.auto_passed else f"{res.auto_n_outside} lag(s) outside"
    ax_auto.set_title(f"residual autocorrelation: {verdict}", fontsize=9)
    ax_auto.set_xlabel(f"lag [samples of {ts_s * 1e3:g} ms]")
    ax_auto.set_ylabel("normalised [-]")
    ax_auto.legend(fontsize=7, loc="upper right")
    lag_x = np.arange(-m, m + 1)
    ax_x.bar(lag_x, res.xcorr, width=0.6, color="C1")
    ax_x.axhspan(-res.xcorr_band, res.xcorr_band, color="C2", alpha=0.15, label="99 % band")
    ax_x.axhline(0.0, color="k", lw=0.6)
    verdict = "independent" if res.xcorr_passed else f"{res.xcorr_n_outside} lag(s) outside"
    ax_x.set_title(f"input-residual cross-correlation: {verdict}", fontsize=9)
    ax_x.set_xlabel("lag [samples] (> 0: residual after input)")
    ax_x.legend(fontsize=7, loc="upper right")
    for ax in (ax_auto, ax_x):
        ax.grid(True, alpha=0.3)


def plot_frequency_responses(models: Sequence[ProcessModel], frfs: Sequence[FrfResult | None], *,
                             labels: Sequence[str] | None = None, discrete: bool = True,
                             n_points: int = 400, min_snr_db: float = 20.0,
                             max_omega_rad_s: float | None = None) -> Figure:
    """Bode magnitude (dB) and phase (deg) of each experiment: FRF points and the model's line.

    ``discrete=True`` draws the models' exact ZOH response (what the FRF estimates); False the
    continuous ``P(jw)``. FRF lines with ``snr_db < min_snr_db`` (when their variance is known) or
    above ``max_omega_rad_s`` are not drawn; a point's phase is unwrapped next to its model's
    (model phase + angle(G_frf / G_model)), so noisy lines cannot throw the unwrapping off.
    """
    if len(models) != len(frfs):
        raise ValueError(f"{len(models)} models but {len(frfs)} FRFs")
    labels = list(labels) if labels is not None else [m.label or f"e{i}" for i, m in enumerate(models)]
    fig, (axm, axp) = plt.subplots(2, 1, sharex=True, figsize=(8, 7))
    w_all = [f.omega_rad_s for f in frfs if f is not None and f.omega_rad_s.size]
    if w_all:
        w_lo, w_hi = min(w.min() for w in w_all), max(w.max() for w in w_all)
    else:
        w_lo, w_hi = 1e-2 / max(m.t2_s for m in models), np.pi / min(m.ts_s for m in models)
    w = np.geomspace(w_lo / 2, w_hi, n_points)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for i, (m, f, lab) in enumerate(zip(models, frfs, labels, strict=True)):
        c = colors[i % len(colors)]
        if discrete:
            wl = w[w < np.pi / m.ts_s]
            g = m.frequency_response(wl, discrete=True)
        else:
            wl = w
            g = m.frequency_response(wl)
        axm.semilogx(wl, 20 * np.log10(np.abs(g)), color=c, lw=1.2, label=f"{lab} {m.structure}")
        axp.semilogx(wl, np.degrees(np.unwrap(np.angle(g))), color=c, lw=1.2)
        if f is not None and f.omega_rad_s.size:
            keep = ~(np.isfinite(f.snr_db) & (f.snr_db < min_snr_db))
            if max_omega_rad_s is not None:
                keep &= f.omega_rad_s <= max_omega_rad_s
            if discrete:
                keep &= f.omega_rad_s < np.pi / m.ts_s
            wf, gf = f.omega_rad_s[keep], f.g[keep]
            gm = m.frequency_response(wf, discrete=discrete)
            ph_model = np.interp(wf, wl, np.degrees(np.unwrap(np.angle(g))))
            mag = np.abs(gf)
            std = np.sqrt(np.maximum(np.asarray(f.variance, dtype=float)[keep], 0.0))
            lo = 20 * np.log10(np.maximum(mag - std, mag * 1e-3))
            hi = 20 * np.log10(mag + std)
            mag_db = 20 * np.log10(mag)
            axm.errorbar(wf, mag_db, yerr=np.vstack([mag_db - lo, hi - mag_db]), fmt=".", color=c, ms=2,
                         elinewidth=0.6, alpha=0.6, label=f"{lab} FRF ± 1 std" if i == 0 else None)
            axp.semilogx(wf, ph_model + np.degrees(np.angle(gf / gm)), ".", color=c, ms=2, alpha=0.6)
    axm.set_ylabel("magnitude [dB]")
    axp.set_ylabel("phase [deg]")
    axp.set_xlabel("frequency [rad/s]")
    for ax in (axm, axp):
        ax.grid(True, which="both", alpha=0.3)
    axm.legend(loc="best", fontsize="small")
    axm.set_title("frequency responses: FRF points and models")
    fig.tight_layout()
    return fig
