"""Excitation and set-point signals sampled at ``ts_s`` (pure numpy/scipy).

Every generator returns a float64 array with one value per sample period, sample ``k`` at
``t = k ts_s``, and checks the result against ``limits`` (``(lo, hi)``, inclusive): a signal that
would leave them raises :class:`SignalError` naming the signal, the limit and the extreme value.
Durations must be integer multiples of ``ts_s`` (a PRBS bit period too).

>>> u = prbs(n_bits=8, amplitude=0.5, bit_period_s=0.3, n_periods=3, offset=0.45)
>>> len(u), round(float(u.min()), 6), round(float(u.max()), 6)
(22950, -0.05, 0.95)
>>> r = ladder([2000.0, 4000.0], step_duration_s=5.0, ts_s=0.01)      # a set-point ladder in N
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import signal as _sig

from workbench.paper import PAPER_PRBS_AMPLITUDE, PAPER_PRBS_N_BITS, PAPER_SAMPLE_TIME_S

__all__ = ["SignalError", "PrbsInfo", "prbs", "prbs_info", "ladder", "step", "sine", "saw", "chirp"]

# sinc^2(x/2) = 1/2 at x = 2.7831: the -3 dB point of a PRBS spectrum envelope is 2.7831 / Tb
_SINC2_HALF_POWER = 2.7831


class SignalError(ValueError):
    """A signal would leave its limits. ``signal``, ``limit`` and ``value`` say which and by how much."""

    def __init__(self, signal: str, limit: float, value: float, side: str) -> None:
        super().__init__(f"{signal}: {side} limit {limit:g} exceeded, the signal reaches {value:g}")
        self.signal = signal
        self.limit = limit
        self.value = value
        self.side = side


def _count(name: str, duration_s: float, ts_s: float, what: str = "duration_s") -> int:
    if not (math.isfinite(ts_s) and ts_s > 0.0):
        raise ValueError(f"{name}: ts_s must be a positive finite number of seconds, got {ts_s!r}")
    if not (math.isfinite(duration_s) and duration_s > 0.0):
        raise ValueError(f"{name}: {what} must be a positive finite number of seconds, got {duration_s!r}")
    ratio = duration_s / ts_s
    n = int(round(ratio))
    if n < 1 or abs(ratio - n) > 1e-9 * max(ratio, 1.0):
        raise ValueError(f"{name}: {what} = {duration_s!r} s is not an integer multiple of ts_s = {ts_s!r} s")
    return n


def _check(name: str, x: np.ndarray, limits: tuple[float, float] | None) -> np.ndarray:
    if not np.all(np.isfinite(x)):
        raise ValueError(f"{name}: the signal is not finite")
    if limits is not None:
        lo, hi = float(limits[0]), float(limits[1])
        if not lo <= hi:
            raise ValueError(f"{name}: limits {limits!r} must be (lo, hi) with lo <= hi")
        if x.size and x.min() < lo:
            raise SignalError(name, lo, float(x.min()), "lower")
        if x.size and x.max() > hi:
            raise SignalError(name, hi, float(x.max()), "upper")
    x = np.ascontiguousarray(x, dtype=np.float64)
    return x


@dataclass(frozen=True)
class PrbsInfo:
    """What a PRBS excites: its spectrum has lines at multiples of ``lowest_omega_rad_s``."""

    n_bits: int
    period_bits: int
    bit_period_s: float
    period_s: float
    duration_s: float
    n_samples: int
    #: 2 pi / (N Tb): the first spectral line (below it the PRBS does not excite anything)
    lowest_omega_rad_s: float
    #: -3 dB point of the sinc^2 envelope, 2.783 / Tb
    highest_omega_rad_s: float
    #: first null of the envelope, 2 pi / Tb
    null_omega_rad_s: float

    def excites(self, omega_rad_s: float) -> bool:
        """True if ``omega_rad_s`` lies inside [lowest, highest] excited frequency."""
        return self.lowest_omega_rad_s <= omega_rad_s <= self.highest_omega_rad_s


def prbs_info(n_bits: int = PAPER_PRBS_N_BITS, bit_period_s: float = 0.3, n_periods: int = 3,
              ts_s: float = PAPER_SAMPLE_TIME_S) -> PrbsInfo:
    """The frequency content of :func:`prbs` with these arguments (no signal is generated)."""
    _validate_prbs_ints(n_bits, n_periods)
    bit_n = _count("prbs", bit_period_s, ts_s, "bit_period_s")
    n_bits_period = 2**n_bits - 1
    tb = bit_n * ts_s
    return PrbsInfo(n_bits=n_bits, period_bits=n_bits_period, bit_period_s=tb, period_s=n_bits_period * tb,
                    duration_s=n_periods * n_bits_period * tb, n_samples=n_periods * n_bits_period * bit_n,
                    lowest_omega_rad_s=2.0 * math.pi / (n_bits_period * tb),
                    highest_omega_rad_s=_SINC2_HALF_POWER / tb, null_omega_rad_s=2.0 * math.pi / tb)


def _validate_prbs_ints(n_bits: int, n_periods: int) -> None:
    if isinstance(n_bits, bool) or not isinstance(n_bits, int | np.integer) or not 2 <= n_bits <= 32:
        raise ValueError(f"prbs: n_bits must be an integer in [2, 32], got {n_bits!r}")
    if isinstance(n_periods, bool) or not isinstance(n_periods, int | np.integer) or n_periods < 1:
        raise ValueError(f"prbs: n_periods must be an integer >= 1, got {n_periods!r}")


def prbs(n_bits: int = PAPER_PRBS_N_BITS, amplitude: float = PAPER_PRBS_AMPLITUDE, bit_period_s: float = 0.3,
         n_periods: int = 3, offset: float = 0.45, ts_s: float = PAPER_SAMPLE_TIME_S,
         limits: tuple[float, float] | None = (-1.0, 1.0),
         seed: int | None = None, state: np.ndarray | None = None) -> np.ndarray:
    """A maximum-length binary sequence ``offset ± amplitude`` (``scipy.signal.max_len_seq``).

    Args:
        n_bits: shift-register length m; one period is 2^m - 1 bits (8 in the paper).
        amplitude: half the peak-to-peak swing (0.5 = ±50 % duty in the paper).
        bit_period_s: bit duration Tb, an integer multiple of ``ts_s``.
        n_periods: number of whole sequence periods.
        offset: mean level (the duty of the operating point).
        ts_s: sample period, s.
        limits: (lo, hi) the signal must stay inside (duty limits by default); ``None``: no check.
        seed: picks a random non-zero initial register (a cyclic shift of the same sequence).
        state: explicit initial register (``max_len_seq``'s ``state``); overrides ``seed``.

    Returns:
        (n_periods (2^m - 1) Tb / ts_s,) array.

    Raises:
        ValueError: bad counts, ``bit_period_s`` not a multiple of ``ts_s``; :class:`SignalError`
            if ``offset ± amplitude`` leaves ``limits``.
    """
    _validate_prbs_ints(n_bits, n_periods)
    if not (math.isfinite(amplitude) and math.isfinite(offset)):
        raise ValueError(f"prbs: amplitude and offset must be finite, got {amplitude!r}, {offset!r}")
    bit_n = _count("prbs", bit_period_s, ts_s, "bit_period_s")
    if state is None and seed is not None:
        rng = np.random.default_rng(seed)
        state = rng.integers(0, 2, size=n_bits).astype(np.int8)
        if not state.any():
            state[0] = 1
    seq = _sig.max_len_seq(n_bits, state=state)[0].astype(np.float64)
    levels = offset + amplitude * (2.0 * seq - 1.0)
    u = np.tile(np.repeat(levels, bit_n), n_periods)
    return _check("prbs", u, limits)


def ladder(levels: list[float] | np.ndarray, step_duration_s: float, ts_s: float, initial: float | None = None,
           limits: tuple[float, float] | None = None) -> np.ndarray:
    """A staircase: each of ``levels`` held for ``step_duration_s`` (``initial`` first, if given)."""
    lv = np.asarray(levels, dtype=float).ravel()
    if lv.size == 0:
        raise ValueError("ladder: levels must not be empty")
    n = _count("ladder", step_duration_s, ts_s, "step_duration_s")
    if initial is not None:
        lv = np.concatenate([[float(initial)], lv])
    return _check("ladder", np.repeat(lv, n), limits)


def step(initial: float, final: float, t_step_s: float, duration_s: float, ts_s: float,
         limits: tuple[float, float] | None = None) -> np.ndarray:
    """``initial`` until ``t_step_s`` (a multiple of ``ts_s``, < duration), then ``final``."""
    n = _count("step", duration_s, ts_s)
    k_step = 0 if t_step_s == 0 else _count("step", t_step_s, ts_s, "t_step_s")
    if k_step >= n:
        raise ValueError(f"step: t_step_s = {t_step_s!r} s must be < duration_s = {duration_s!r} s")
    x = np.full(n, float(initial))
    x[k_step:] = float(final)
    return _check("step", x, limits)


def sine(offset: float, amplitude: float, frequency_hz: float, duration_s: float, ts_s: float,
         phase_rad: float = 0.0, limits: tuple[float, float] | None = None) -> np.ndarray:
    """``offset + amplitude sin(2 pi f t + phase)`` at ``t = k ts_s``."""
    n = _count("sine", duration_s, ts_s)
    if not (math.isfinite(frequency_hz) and frequency_hz >= 0.0):
        raise ValueError(f"sine: frequency_hz must be finite and >= 0, got {frequency_hz!r}")
    if frequency_hz >= 0.5 / ts_s:
        raise ValueError(f"sine: frequency_hz = {frequency_hz!r} Hz is at or above Nyquist {0.5 / ts_s:g} Hz")
    t = np.arange(n) * ts_s
    return _check("sine", offset + amplitude * np.sin(2.0 * math.pi * frequency_hz * t + phase_rad), limits)


def saw(low: float, high: float, period_s: float, duration_s: float, ts_s: float,
        limits: tuple[float, float] | None = None) -> np.ndarray:
    """A rising ramp from ``low`` towards ``high`` every ``period_s``, with an instant flyback."""
    n = _count("saw", duration_s, ts_s)
    n_per = _count("saw", period_s, ts_s, "period_s")
    phase = (np.arange(n) % n_per) / n_per
    return _check("saw", low + (high - low) * phase, limits)


def chirp(offset: float, amplitude: float, f0_hz: float, f1_hz: float, duration_s: float, ts_s: float,
          method: str = "logarithmic", limits: tuple[float, float] | None = None) -> np.ndarray:
    """A swept sine ``offset + amplitude cos(phase(t))`` from ``f0_hz`` to ``f1_hz`` (``scipy.signal.chirp``)."""
    n = _count("chirp", duration_s, ts_s)
    for name, f in (("f0_hz", f0_hz), ("f1_hz", f1_hz)):
        if not (math.isfinite(f) and 0.0 < f < 0.5 / ts_s):
            raise ValueError(f"chirp: {name} = {f!r} Hz must lie in (0, {0.5 / ts_s:g}) Hz (Nyquist)")
    if method not in ("linear", "quadratic", "logarithmic", "hyperbolic"):
        raise ValueError(f"chirp: method must be linear, quadratic, logarithmic or hyperbolic, got {method!r}")
    t = np.arange(n) * ts_s
    t_end = max((n - 1) * ts_s, ts_s)
    return _check("chirp", offset + amplitude * _sig.chirp(t, f0_hz, t_end, f1_hz, method=method), limits)
