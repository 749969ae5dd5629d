"""filterpy estimators: load-cell conditioning (Kalman filter + RTS smoother) and drift tracking.

* :func:`smooth_force` — a constant-rate (white-jerk) model of the force, ``x = [F, dF/dt]``, run
  through ``filterpy.kalman.KalmanFilter.batch_filter`` and ``rts_smoother``. The rate-noise
  intensity is picked by maximising the innovation likelihood over a grid unless given. It
  conditions a noisy load-cell signal for display or a controller; a fit on the smoothed signal
  is *not* better informed than on the raw one (``benchmarks/ident_filterpy.py`` measures both)
  and its residuals are no longer white, so its reported uncertainty is optimistic.
* :func:`track_plant` — a Kalman filter on the parameters of a discrete ARX(2, 2) model with a
  constant term, the parameters a random walk, which follows the plant through a recording. The
  slow pole gives ``T2(t)``; drift is flagged when ``T2`` leaves its warm-up value by more than
  ``rel_threshold`` and ``n_sigma`` standard deviations for at least ``hold_s``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from filterpy.common import Q_discrete_white_noise
from filterpy.kalman import KalmanFilter

from .checks import check_record, check_signal
from .errors import IdentDataError


@dataclass(frozen=True)
class SmoothedForce:
    """Filtered and smoothed force (N) and the rate-noise PSD used (N^2/s^3)."""

    filtered: np.ndarray
    smoothed: np.ndarray
    smoothed_std: np.ndarray
    rate_noise_psd: float
    meas_std: float


def _kf_cv(ts_s: float, meas_std: float, q: float, y0: float) -> KalmanFilter:
    kf = KalmanFilter(dim_x=2, dim_z=1)
    kf.F = np.array([[1.0, ts_s], [0.0, 1.0]])
    kf.H = np.array([[1.0, 0.0]])
    kf.R = np.array([[meas_std**2]])
    kf.Q = Q_discrete_white_noise(dim=2, dt=ts_s, var=q)
    kf.x = np.array([y0, 0.0])
    kf.P = np.diag([meas_std**2 * 100.0, 1e12])
    return kf


def smooth_force(y: np.ndarray, ts_s: float, *, meas_std: float, rate_noise_psd: float | None = None) -> SmoothedForce:
    """Kalman filter + RTS smoother of a load-cell force ``y`` (N) with noise ``meas_std`` (N).

    ``rate_noise_psd`` (N^2/s^3; the ``var`` of ``Q_discrete_white_noise`` per step is this times
    nothing else) defaults to the maximum-likelihood value on a log grid.
    """
    y = check_signal("y", y)
    if not meas_std > 0:
        raise IdentDataError(f"meas_std = {meas_std!r} N is not allowed: expected > 0", reason="bad_argument",
                             field="meas_std")
    zs = y.reshape(-1, 1)

    def run(q: float):
        kf = _kf_cv(ts_s, meas_std, q, float(y[0]))
        mu, cov, mu_p, cov_p = kf.batch_filter(zs)
        return kf, mu, cov, mu_p, cov_p

    if rate_noise_psd is None:
        scale = float(np.var(np.diff(y, 2))) / ts_s**3 + 1e-300
        best: tuple[float, float] | None = None
        for q in scale * np.logspace(-9, 0, 10):
            _, mu, cov, mu_p, cov_p = run(q)
            nu = y - mu_p[:, 0]
            S = cov_p[:, 0, 0] + meas_std**2
            ll = -0.5 * float(np.sum(np.log(2 * np.pi * S[10:]) + nu[10:] ** 2 / S[10:]))
            if best is None or ll > best[0]:
                best = (ll, float(q))
        rate_noise_psd = scale if best is None else best[1]
    kf, mu, cov, _, _ = run(float(rate_noise_psd))
    xs, ps, _, _ = kf.rts_smoother(mu, cov)
    return SmoothedForce(filtered=mu[:, 0].copy(), smoothed=xs[:, 0].copy(), smoothed_std=np.sqrt(ps[:, 0, 0]),
                         rate_noise_psd=float(rate_noise_psd), meas_std=float(meas_std))


@dataclass(frozen=True)
class PlantTrack:
    """Recursive ARX tracking of a recording (decimated time base ``t_s``).

    ``t2_s``/``t2_std_s`` the slow time constant and its 1-sd from the filter covariance (NaN
    where the slow pole is not real and stable), ``t2_ref_s`` the warm-up reference, ``flagged``
    per sample, ``drift_detected`` and ``drift_time_s`` (start of the first sustained excursion).
    """

    t_s: np.ndarray
    t2_s: np.ndarray
    t2_std_s: np.ndarray
    t1_s: np.ndarray
    gain: np.ndarray
    t2_ref_s: float
    flagged: np.ndarray
    drift_detected: bool
    drift_time_s: float
    ts_track_s: float


def _slow_fast(a1: float, a2: float, ts: float) -> tuple[float, float]:
    disc = a1 * a1 - 4 * a2
    if disc < 0:
        return float("nan"), float("nan")
    r = math.sqrt(disc)
    lam = sorted([(-a1 + r) / 2, (-a1 - r) / 2])
    if not (0 < lam[1] < 1):
        return float("nan"), float("nan")
    t_slow = -ts / math.log(lam[1])
    t_fast = -ts / math.log(lam[0]) if 0 < lam[0] < 1 else float("nan")
    return t_slow, t_fast


def track_plant(u: np.ndarray, y: np.ndarray, ts_s: float, *, decimate: int = 10, q_rel: float = 1e-9,
                warmup_s: float | None = None, rel_threshold: float = 0.15, n_sigma: float = 3.0,
                hold_s: float = 10.0) -> PlantTrack:
    """Track a second-order plant through a recording and flag drift of its slow time constant.

    Args:
        u, y: input and output (N,), the input held (ZOH) over each period.
        ts_s: sample period, s.
        decimate: keep every ``decimate``-th sample (exact for an input that only changes on the
            decimated grid, e.g. a PRBS whose bit is a multiple of ``decimate`` samples; otherwise
            an approximation).
        q_rel: random-walk variance per step of each (normalised) parameter.
        warmup_s: time after which the reference T2 is taken (default: a quarter of the record).
        rel_threshold, n_sigma, hold_s: flag when ``|T2 - T2_ref| > rel_threshold T2_ref`` and
            ``> n_sigma sd`` for at least ``hold_s``.
    """
    u, y, ts_s = check_record(u, y, ts_s)
    if decimate < 1:
        raise IdentDataError(f"decimate = {decimate!r} is not allowed: expected >= 1", reason="bad_argument",
                             field="decimate")
    ud, yd = u[::decimate], y[::decimate]
    ts = ts_s * decimate
    n = yd.size
    if n < 100:
        raise IdentDataError(f"only {n} samples after decimating by {decimate}; needs at least 100",
                             reason="too_short", field="u")
    mu_y, sd_y = float(np.mean(yd)), float(np.std(yd)) or 1.0
    mu_u, sd_u = float(np.mean(ud)), float(np.std(ud)) or 1.0
    yn, un = (yd - mu_y) / sd_y, (ud - mu_u) / sd_u
    kf = KalmanFilter(dim_x=5, dim_z=1)
    kf.F = np.eye(5)
    kf.Q = np.eye(5) * q_rel
    kf.P = np.eye(5) * 10.0
    kf.x = np.zeros(5)
    resid_var = 1e-4
    kf.R = np.array([[resid_var]])
    t2 = np.full(n, np.nan)
    t2_sd = np.full(n, np.nan)
    t1 = np.full(n, np.nan)
    gain = np.full(n, np.nan)
    nu2 = []
    for k in range(2, n):
        kf.H = np.array([[-yn[k - 1], -yn[k - 2], un[k - 1], un[k - 2], 1.0]])
        kf.predict()
        kf.update(np.array([yn[k]]))
        nu2.append(float(kf.y[0] ** 2))
        if len(nu2) == 200:  # re-estimate the equation-error variance once the filter has settled
            kf.R = np.array([[max(float(np.median(nu2[100:])) / 0.455, 1e-12)]])
        a1, a2, b1, b2, _ = kf.x
        ts2, ts1 = _slow_fast(a1, a2, ts)
        t2[k], t1[k] = ts2, ts1
        den = 1 + a1 + a2
        gain[k] = (b1 + b2) / den * sd_y / sd_u if abs(den) > 1e-12 else np.nan
        if np.isfinite(ts2):
            h = 1e-7
            gx = np.zeros(5)
            for j in (0, 1):
                xp = kf.x.copy()
                xp[j] += h
                tp, _ = _slow_fast(xp[0], xp[1], ts)
                gx[j] = (tp - ts2) / h if np.isfinite(tp) else 0.0
            t2_sd[k] = math.sqrt(max(float(gx @ kf.P @ gx), 0.0))
    t = np.arange(n) * ts
    t_warm = t[-1] / 4.0 if warmup_s is None else float(warmup_s)
    win = (t >= 0.6 * t_warm) & (t <= t_warm) & np.isfinite(t2)
    if not np.any(win):
        raise IdentDataError("no valid slow-pole estimate in the warm-up window", reason="too_short", field="u")
    t2_ref = float(np.median(t2[win]))
    dev = np.abs(t2 - t2_ref)
    flagged = (t >= t_warm) & np.isfinite(t2) & (dev > rel_threshold * t2_ref) & (dev > n_sigma * t2_sd)
    hold = max(1, int(round(hold_s / ts)))
    drift_time = float("nan")
    run = 0
    for k in range(n):
        run = run + 1 if flagged[k] else 0
        if run >= hold:
            drift_time = float(t[k - hold + 1])
            break
    return PlantTrack(t_s=t, t2_s=t2, t2_std_s=t2_sd, t1_s=t1, gain=gain, t2_ref_s=t2_ref, flagged=flagged,
                      drift_detected=bool(np.isfinite(drift_time)), drift_time_s=drift_time, ts_track_s=ts)
