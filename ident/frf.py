"""Nonparametric frequency response from a periodic excitation, and a parametric check against it.

With a periodic input of ``period_samples`` samples, the DFT of each period of the steady-state
response gives ``G_m(w_l) = Y_m(l) / U_m(l)`` at the harmonics ``w_l = 2 pi l / (P Ts)``. After
discarding the first ``discard_periods`` (the transient), the estimate is the mean over the
remaining M periods, its variance the per-period spread divided by M (``NaN`` when M = 1), and
the coherence ``|sum Y U*|^2 / (sum |U|^2 sum |Y|^2)`` measures how repeatable each line is.
Lines where the input has no power (the bit-hold nulls of a PRBS at multiples of 1/Tb) are
dropped. The estimate is of the *sampled* system ``H(e^{jw Ts})`` (hold included), which is what
:func:`check_consistency` compares a model's exact ZOH discretisation against.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy import stats

from .checks import check_record
from .errors import IdentDataError
from .process import ProcessModel


def _ro(a: np.ndarray, dtype=float) -> np.ndarray:
    a = np.array(a, dtype=dtype)
    a.setflags(write=False)
    return a


@dataclass(frozen=True)
class FrfResult:
    """FRF at the excitation harmonics (arrays of equal length, read-only).

    ``g`` complex response (output unit per input unit), ``variance`` of ``g`` (complex: E|dg|^2),
    ``coherence`` in [0, 1], ``snr_db = 10 log10(|g|^2 / variance)``.
    """

    omega_rad_s: np.ndarray
    g: np.ndarray
    variance: np.ndarray
    coherence: np.ndarray
    snr_db: np.ndarray
    n_periods_used: int
    period_samples: int
    ts_s: float
    label: str = ""

    def __post_init__(self) -> None:
        object.__setattr__(self, "omega_rad_s", _ro(self.omega_rad_s))
        object.__setattr__(self, "g", _ro(self.g, complex))
        for name in ("variance", "coherence", "snr_db"):
            object.__setattr__(self, name, _ro(getattr(self, name)))
        n = self.omega_rad_s.size
        if not all(getattr(self, a).size == n for a in ("g", "variance", "coherence", "snr_db")):
            raise IdentDataError("FrfResult arrays must have equal lengths", reason="shape", field="g")

    @property
    def std(self) -> np.ndarray:
        return np.sqrt(self.variance)

    def to_dict(self) -> dict:
        def lst(a):
            return [None if not np.isfinite(v) else float(v) for v in a]
        return {"omega_rad_s": lst(self.omega_rad_s), "re": lst(self.g.real), "im": lst(self.g.imag),
                "variance": lst(self.variance), "coherence": lst(self.coherence), "snr_db": lst(self.snr_db),
                "n_periods_used": self.n_periods_used, "period_samples": self.period_samples,
                "ts_s": self.ts_s, "label": self.label}

    @classmethod
    def from_dict(cls, d: dict) -> FrfResult:
        def arr(x):
            return np.array([np.nan if v is None else v for v in x], dtype=float)
        return cls(omega_rad_s=arr(d["omega_rad_s"]), g=arr(d["re"]) + 1j * arr(d["im"]),
                   variance=arr(d["variance"]), coherence=arr(d["coherence"]), snr_db=arr(d["snr_db"]),
                   n_periods_used=int(d["n_periods_used"]), period_samples=int(d["period_samples"]),
                   ts_s=float(d["ts_s"]), label=d.get("label", ""))


def frf_prbs(u: np.ndarray, y: np.ndarray, ts_s: float, period_samples: int, *, discard_periods: int = 1,
             min_input_fraction: float = 1e-3, max_omega_rad_s: float | None = None, label: str = "") -> FrfResult:
    """Nonparametric FRF of a periodic-input record at the sequence harmonics.

    Args:
        u, y: input and output, shape (N,); the input must repeat every ``period_samples``.
        ts_s: sample period, s.
        period_samples: samples per input period (e.g. ``255 * 30`` for an 8-bit PRBS, 0.3 s bits
            at 0.01 s).
        discard_periods: leading periods dropped as transient.
        min_input_fraction: lines with ``|U| <`` this fraction of the largest are dropped.
        max_omega_rad_s: highest line kept (default: Nyquist).

    Raises:
        IdentDataError: fewer than one period left after discarding, or an input that is not
            periodic with ``period_samples`` (relative mismatch above 1e-9).
    """
    u, y, ts_s = check_record(u, y, ts_s)
    P = int(period_samples)
    if P < 4:
        raise IdentDataError(f"period_samples = {period_samples!r} is not allowed: expected >= 4",
                             reason="bad_argument", field="period_samples")
    n_total = u.size // P
    m_used = n_total - int(discard_periods)
    if m_used < 1:
        raise IdentDataError(f"record of {u.size} samples holds {n_total} periods of {P}; after discarding"
                             f" {discard_periods} none is left", reason="too_short", field="u")
    U = u[discard_periods * P: n_total * P].reshape(m_used, P)
    Y = y[discard_periods * P: n_total * P].reshape(m_used, P)
    mismatch = float(np.max(np.abs(U - U[0]))) / max(float(np.ptp(U[0])), 1e-300)
    if mismatch > 1e-9:
        raise IdentDataError(f"input is not periodic with period_samples = {P} (relative mismatch {mismatch:.3g})",
                             reason="bad_argument", field="period_samples")
    Uf = np.fft.rfft(U, axis=1)[:, 1:]
    Yf = np.fft.rfft(Y, axis=1)[:, 1:]
    omega = 2.0 * np.pi * np.arange(1, Uf.shape[1] + 1) / (P * ts_s)
    mag_u = np.abs(Uf[0])
    keep = mag_u > min_input_fraction * mag_u.max()
    if max_omega_rad_s is not None:
        keep &= omega <= max_omega_rad_s
    Uf, Yf, omega = Uf[:, keep], Yf[:, keep], omega[keep]
    Gm = Yf / Uf
    g = Gm.mean(axis=0)
    if m_used > 1:
        var = np.sum(np.abs(Gm - g) ** 2, axis=0) / (m_used - 1) / m_used
    else:
        var = np.full(g.shape, np.nan)
    syu = np.sum(Yf * np.conj(Uf), axis=0)
    coh = np.abs(syu) ** 2 / (np.sum(np.abs(Uf) ** 2, axis=0) * np.sum(np.abs(Yf) ** 2, axis=0))
    with np.errstate(divide="ignore", invalid="ignore"):
        snr = 10.0 * np.log10(np.abs(g) ** 2 / var)
    return FrfResult(omega_rad_s=omega, g=g, variance=var, coherence=coh, snr_db=snr, n_periods_used=m_used,
                     period_samples=P, ts_s=ts_s, label=label)


@dataclass(frozen=True)
class Consistency:
    """A parametric model against a nonparametric FRF, line by line.

    ``normalised_error = |G_model - G_frf|^2 / variance`` per line; under "the model is right" it
    follows F(2, 2(M-1)) with the per-period variance (M periods) or chi2(2)/2 with the
    noise-based variance. ``n_exceed`` lines exceed the ``1 - alpha`` quantile; the verdict is
    ``consistent`` when a one-sided binomial test on ``n_exceed`` gives ``p_value >= alpha``.
    The model was usually fitted to the same data, which makes the test slightly lenient.
    """

    omega_rad_s: np.ndarray
    g_model: np.ndarray
    normalised_error: np.ndarray
    relative_error: np.ndarray
    threshold: float
    n_lines: int
    n_exceed: int
    expected_exceed: float
    p_value: float
    verdict: str
    variance_source: str


def check_consistency(model: ProcessModel, frf: FrfResult, *, alpha: float = 0.01,
                      variance: str = "auto") -> Consistency:
    """Compare ``model`` (its exact ZOH discretisation) with ``frf``.

    ``variance='frf'`` uses the per-period spread (needs >= 2 periods), ``'model'`` the model's
    residual noise level (``noise_std^2 P / |U|^2`` per line is not available from the FRF, so it
    is approximated as ``|G|^2 / SNR`` from the coherence); ``'auto'`` picks ``'frf'`` when possible.
    """
    if variance not in ("auto", "frf", "model"):
        raise IdentDataError(f"variance = {variance!r} is not allowed: expected auto, frf or model",
                             reason="bad_argument", field="variance")
    src = variance
    if src == "auto":
        src = "frf" if frf.n_periods_used >= 2 else "model"
    gm = model.frequency_response(frf.omega_rad_s, discrete=True)
    d2 = np.abs(gm - frf.g) ** 2
    if src == "frf":
        if frf.n_periods_used < 2:
            raise IdentDataError("variance='frf' needs at least 2 periods after discarding", reason="too_short",
                                 field="frf")
        var = frf.variance
        dist = stats.f(2, 2 * (frf.n_periods_used - 1))
    else:
        coh = np.clip(frf.coherence, 1e-12, 1 - 1e-12)
        var = np.abs(frf.g) ** 2 * (1 - coh) / coh / max(frf.n_periods_used, 1)
        dist = stats.chi2(2, scale=0.5)
    with np.errstate(divide="ignore", invalid="ignore"):
        ne = d2 / var
    ok = np.isfinite(ne)
    thr = float(dist.ppf(1 - alpha))
    n_lines = int(ok.sum())
    n_exc = int(np.sum(ne[ok] > thr))
    p = float(stats.binom.sf(n_exc - 1, n_lines, alpha)) if n_lines else float("nan")
    verdict = "consistent" if (n_lines and p >= alpha) else ("unknown" if not n_lines else "inconsistent")
    rel = np.abs(gm - frf.g) / np.abs(gm)
    return Consistency(omega_rad_s=frf.omega_rad_s, g_model=gm, normalised_error=ne, relative_error=rel,
                       threshold=thr, n_lines=n_lines, n_exceed=n_exc, expected_exceed=alpha * n_lines,
                       p_value=p, verdict=verdict, variance_source=src)
