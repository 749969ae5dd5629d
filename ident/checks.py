"""Guard clauses for identification data, and the residual tests of a fitted model."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import IdentDataError

#: Fewest samples a record may have (and at least 5 per estimated parameter).
MIN_SAMPLES = 50

#: 99 % two-sided normal quantile used by the residual tests (MATLAB's ``resid``).
Z_99 = 2.58


def check_signal(name: str, x: object) -> np.ndarray:
    """A 1-D finite float array, or :class:`IdentDataError` naming the first bad index."""
    arr = np.asarray(x, dtype=float)
    if arr.ndim == 2 and 1 in arr.shape:
        arr = arr.ravel()
    if arr.ndim != 1:
        raise IdentDataError(f"{name} must be one-dimensional, got shape {arr.shape}", reason="shape", field=name)
    bad = np.flatnonzero(~np.isfinite(arr))
    if bad.size:
        i = int(bad[0])
        raise IdentDataError(f"{name} has a non-finite value ({arr[i]!r}) at index {i}"
                             f" ({bad.size} bad samples in all)", reason="non_finite", field=name, index=i)
    return arr


def check_record(u: object, y: object, ts_s: float | None, t_s: object = None, *,
                 n_params: int = 0, label: str = "") -> tuple[np.ndarray, np.ndarray, float]:
    """Validate one input/output record; returns ``(u, y, ts_s)``.

    ``t_s`` (optional time vector, s) must be uniform to 1e-6 of the step; if ``ts_s`` is None it is
    taken from ``t_s``. Raises :class:`IdentDataError` for a short record, a constant input,
    NaN/inf (first bad index named), mismatched lengths or a non-uniform time base.
    """
    where = f" in {label}" if label else ""
    u = check_signal("u", u)
    y = check_signal("y", y)
    if u.size != y.size:
        raise IdentDataError(f"u and y must have the same length{where}, got {u.size} and {y.size}",
                             reason="shape", field="y")
    if t_s is not None:
        t = check_signal("t_s", t_s)
        if t.size != u.size:
            raise IdentDataError(f"t_s has {t.size} samples but u has {u.size}{where}", reason="shape", field="t_s")
        if t.size >= 2:
            dt = np.diff(t)
            step = float(np.median(dt)) if ts_s is None else float(ts_s)
            if not step > 0.0:
                raise IdentDataError(f"time base{where} is not increasing (median step {step!r} s)",
                                     reason="non_uniform_time", field="t_s")
            bad = np.flatnonzero(np.abs(dt - step) > 1e-6 * step)
            if bad.size:
                i = int(bad[0])
                raise IdentDataError(
                    f"time base{where} is not uniform: step {dt[i]!r} s between samples {i} and {i + 1}"
                    f" (expected {step!r} s; {bad.size} irregular steps)",
                    reason="non_uniform_time", field="t_s", index=i)
            ts_s = step
    if ts_s is None or not np.isfinite(ts_s) or ts_s <= 0.0:
        raise IdentDataError(f"ts_s = {ts_s!r} s is not allowed: expected a finite sample period > 0",
                             reason="bad_argument", field="ts_s")
    n_min = max(MIN_SAMPLES, 5 * n_params)
    if u.size < n_min:
        raise IdentDataError(f"record{where} is too short: {u.size} samples, needs at least {n_min}",
                             reason="too_short", field="u")
    scale = max(1.0, float(np.max(np.abs(u))))
    if float(np.ptp(u)) <= 1e-12 * scale:
        raise IdentDataError(f"input{where} is constant ({u[0]!r}): no excitation, nothing to identify",
                             reason="constant_input", field="u")
    return u, y, float(ts_s)


@dataclass(frozen=True)
class ResidualTest:
    """Whiteness and independence tests of the residuals with 99 % bands (MATLAB ``resid``).

    ``autocorr`` holds the normalised autocorrelation at lags 1..max_lag, band ``+/-2.58/sqrt(N)``;
    ``xcorr`` the normalised input-residual cross-correlation at lags -max_lag..max_lag
    (positive lag: residual after input), band ``+/-2.58 sqrt(sum_k r_e(k) r_u(k))/sqrt(N)``.
    A test passes when every lag is inside its band (with many lags a correct model still fails
    now and then: ``n_outside`` says by how much).
    """

    n_samples: int
    max_lag: int
    autocorr: tuple[float, ...]
    auto_band: float
    auto_n_outside: int
    xcorr: tuple[float, ...]
    xcorr_band: float
    xcorr_n_outside: int

    @property
    def auto_passed(self) -> bool:
        return self.auto_n_outside == 0

    @property
    def xcorr_passed(self) -> bool:
        return self.xcorr_n_outside == 0

    @property
    def passed(self) -> bool:
        return self.auto_passed and self.xcorr_passed

    def to_dict(self) -> dict:
        return {"n_samples": self.n_samples, "max_lag": self.max_lag, "autocorr": list(self.autocorr),
                "auto_band": self.auto_band, "auto_n_outside": self.auto_n_outside,
                "xcorr": list(self.xcorr), "xcorr_band": self.xcorr_band,
                "xcorr_n_outside": self.xcorr_n_outside}

    @classmethod
    def from_dict(cls, d: dict) -> ResidualTest:
        return cls(n_samples=int(d["n_samples"]), max_lag=int(d["max_lag"]),
                   autocorr=tuple(float(v) for v in d["autocorr"]), auto_band=float(d["auto_band"]),
                   auto_n_outside=int(d["auto_n_outside"]), xcorr=tuple(float(v) for v in d["xcorr"]),
                   xcorr_band=float(d["xcorr_band"]), xcorr_n_outside=int(d["xcorr_n_outside"]))


def _corr(a: np.ndarray, b: np.ndarray, lag: int) -> float:
    """sum_k a[k + lag] b[k] (lag may be negative)."""
    if lag >= 0:
        return float(np.dot(a[lag:], b[: b.size - lag]))
    return float(np.dot(a[: a.size + lag], b[-lag:]))


def residual_test(e: np.ndarray, u: np.ndarray, max_lag: int = 25) -> ResidualTest:
    """Residual tests of residuals ``e`` against input ``u`` (both de-meaned here)."""
    e = np.asarray(e, dtype=float) - np.mean(e)
    u = np.asarray(u, dtype=float) - np.mean(u)
    n = e.size
    m = int(min(max_lag, n // 4))
    ee = float(np.dot(e, e)) or 1.0
    uu = float(np.dot(u, u)) or 1.0
    r_e = np.array([_corr(e, e, k) / ee for k in range(-m, m + 1)])
    r_u = np.array([_corr(u, u, k) / uu for k in range(-m, m + 1)])
    r_eu = np.array([_corr(e, u, k) / np.sqrt(ee * uu) for k in range(-m, m + 1)])
    auto = r_e[m + 1:]
    band_a = Z_99 / np.sqrt(n)
    band_x = Z_99 * np.sqrt(max(float(np.sum(r_e * r_u)), 0.0)) / np.sqrt(n)
    return ResidualTest(n_samples=n, max_lag=m, autocorr=tuple(float(v) for v in auto), auto_band=float(band_a),
                        auto_n_outside=int(np.sum(np.abs(auto) > band_a)),
                        xcorr=tuple(float(v) for v in r_eu), xcorr_band=float(band_x),
                        xcorr_n_outside=int(np.sum(np.abs(r_eu) > band_x)))


def fit_percent(y: np.ndarray, y_hat: np.ndarray) -> float:
    """``100 (1 - ||y - y_hat|| / ||y - mean(y)||)`` (simulation fit, MATLAB ``compare``)."""
    y = np.asarray(y, dtype=float)
    den = float(np.linalg.norm(y - np.mean(y)))
    if den == 0.0:
        return float("nan")
    return float(100.0 * (1.0 - np.linalg.norm(y - y_hat) / den))
