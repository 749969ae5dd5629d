"""Step-response metrics, shared by the design checks and the validation stage. Pure numpy.

All functions take a time vector ``t`` (s, increasing) and a response ``y`` of the same length,
and the step's ``initial`` and ``final`` target values (any unit, e.g. N). Fractions are relative
to the step size ``final - initial``.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np


def _check(t: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    t = np.asarray(t, dtype=float)
    y = np.asarray(y, dtype=float)
    if t.ndim != 1 or t.shape != y.shape:
        raise ValueError(f"t and y must be 1-D of equal length, got {t.shape} and {y.shape}")
    if len(t) < 2 or np.any(np.diff(t) <= 0):
        raise ValueError("t must hold at least 2 strictly increasing times")
    return t, y


def _step_size(initial: float, final: float) -> float:
    step = float(final) - float(initial)
    if step == 0.0 or not np.isfinite(step):
        raise ValueError(f"the step size final - initial must be finite and non-zero, got {step}")
    return step


def normalised(y: np.ndarray, initial: float, final: float) -> np.ndarray:
    """The response as a fraction of the step: 0 at ``initial``, 1 at ``final``."""
    return (np.asarray(y, dtype=float) - initial) / _step_size(initial, final)


def overshoot(t: np.ndarray, y: np.ndarray, initial: float, final: float) -> float:
    """Overshoot as a fraction of the step (0 when the response never passes the target)."""
    t, y = _check(t, y)
    return float(max(0.0, np.max(normalised(y, initial, final)) - 1.0))


def settling_time(t: np.ndarray, y: np.ndarray, initial: float, final: float,
                  band: float = 0.02) -> float:
    """Time (s, from ``t[0]``) after which the response stays within ``band`` of the target.

    Linear interpolation at the last exit from the band; ``inf`` if the last sample is outside.
    """
    t, y = _check(t, y)
    err = np.abs(normalised(y, initial, final) - 1.0)
    outside = np.nonzero(err > band)[0]
    if len(outside) == 0:
        return 0.0
    k = outside[-1]
    if k == len(t) - 1:
        return float("inf")
    # interpolate the crossing of |e| = band between samples k (outside) and k+1 (inside)
    e0, e1 = err[k], err[k + 1]
    frac = (e0 - band) / (e0 - e1) if e0 != e1 else 0.0
    return float(t[k] + frac * (t[k + 1] - t[k]) - t[0])


def _first_crossing(t: np.ndarray, yn: np.ndarray, level: float) -> float:
    above = np.nonzero(yn >= level)[0]
    if len(above) == 0:
        return float("nan")
    k = above[0]
    if k == 0:
        return float(t[0])
    y0, y1 = yn[k - 1], yn[k]
    return float(t[k - 1] + (level - y0) / (y1 - y0) * (t[k] - t[k - 1]))


def rise_time(t: np.ndarray, y: np.ndarray, initial: float, final: float,
              lo: float = 0.1, hi: float = 0.9) -> float:
    """10-90 % rise time (s), interpolated; ``nan`` if the response never reaches ``hi``."""
    t, y = _check(t, y)
    yn = normalised(y, initial, final)
    return _first_crossing(t, yn, hi) - _first_crossing(t, yn, lo)


def steady_state_error(t: np.ndarray, y: np.ndarray, initial: float, final: float,
                       tail_fraction: float = 0.05) -> float:
    """Mean error over the last ``tail_fraction`` of the record, as a fraction of the step."""
    t, y = _check(t, y)
    n_tail = max(1, int(round(tail_fraction * len(t))))
    return float(abs(1.0 - np.mean(normalised(y[-n_tail:], initial, final))))


def iae(t: np.ndarray, y: np.ndarray, final: float) -> float:
    """Integral of |final - y| dt (trapezoidal), in the unit of y times s."""
    t, y = _check(t, y)
    e = np.abs(float(final) - y)
    return float(np.sum(0.5 * (e[1:] + e[:-1]) * np.diff(t)))


@dataclass(frozen=True)
class StepMetrics:
    """The usual metrics of one step response (fractions of the step, times in s)."""

    overshoot: float
    settling_time_s: float
    rise_time_s: float
    steady_state_error: float
    iae: float

    def to_dict(self) -> dict[str, float]:
        return asdict(self)


def step_metrics(t: np.ndarray, y: np.ndarray, initial: float, final: float,
                 band: float = 0.02) -> StepMetrics:
    """All metrics of one step response; IAE in the unit of ``y`` times s."""
    return StepMetrics(overshoot=overshoot(t, y, initial, final),
                       settling_time_s=settling_time(t, y, initial, final, band),
                       rise_time_s=rise_time(t, y, initial, final),
                       steady_state_error=steady_state_error(t, y, initial, final),
                       iae=iae(t, y, final))


def inside_envelope(t: np.ndarray, y: np.ndarray, y_lower: np.ndarray, y_upper: np.ndarray,
                    tol: float = 0.0) -> tuple[bool, float, float]:
    """Whether ``y_lower - tol <= y <= y_upper + tol`` at every sample.

    Returns ``(inside, worst_excess, t_worst_s)``: the largest excursion outside the envelope
    (in the unit of y, <= 0 when inside by a margin) and the time where it occurs.
    """
    t, y = _check(t, y)
    lo = np.asarray(y_lower, dtype=float)
    hi = np.asarray(y_upper, dtype=float)
    if lo.shape != y.shape or hi.shape != y.shape:
        raise ValueError("y_lower and y_upper must have the shape of y")
    excess = np.maximum(lo - y, y - hi)
    k = int(np.argmax(excess))
    return bool(excess[k] <= tol), float(excess[k]), float(t[k])
