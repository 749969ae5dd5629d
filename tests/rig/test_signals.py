"""Excitation and set-point signals: shape, periodicity, limits, argument checks."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from workbench.rig import SignalError, chirp, ladder, prbs, prbs_info, saw, sine, step


def _bits(u: np.ndarray, bit_n: int) -> np.ndarray:
    return u[::bit_n]


@pytest.mark.parametrize("n_bits", [3, 5, 8, 10])
def test_prbs_period_is_2n_minus_1_bits_and_balanced(n_bits: int) -> None:
    bit_n = 3
    u = prbs(n_bits=n_bits, amplitude=1.0, bit_period_s=bit_n * 0.01, n_periods=2, offset=0.0)
    n = 2**n_bits - 1
    assert len(u) == 2 * n * bit_n
    b = _bits(u, bit_n)
    # each bit is held for bit_n samples
    assert np.all(u.reshape(-1, bit_n) == b[:, None])
    # period exactly n bits: repeats after n, and no shorter period divides n
    assert np.array_equal(b[:n], b[n:])
    for d in range(1, n):
        if n % d == 0:
            assert not np.array_equal(b[:n], np.roll(b[:n], d))
    # m-sequence: 2^(m-1) ones and 2^(m-1) - 1 zeros per period
    assert np.sum(b[:n] > 0) == 2 ** (n_bits - 1)
    # two-valued circular autocorrelation of an m-sequence: n at lag 0, -1 elsewhere
    s = b[:n]
    for lag in (1, 2, n // 2):
        assert np.dot(s, np.roll(s, lag)) == pytest.approx(-1.0)


def test_prbs_levels_defaults_like_the_paper() -> None:
    u = prbs()
    assert len(u) == 3 * 255 * 30
    assert set(np.round(np.unique(u), 12)) == {round(0.45 - 0.5, 12), round(0.45 + 0.5, 12)}


def test_prbs_seed_shifts_the_sequence() -> None:
    a = prbs(n_bits=6, bit_period_s=0.01, n_periods=1, seed=1)
    b = prbs(n_bits=6, bit_period_s=0.01, n_periods=1, seed=1)
    c = prbs(n_bits=6, bit_period_s=0.01, n_periods=1, seed=7)
    assert np.array_equal(a, b)
    assert any(np.array_equal(np.roll(a, s), c) for s in range(len(a)))


@pytest.mark.parametrize(("kwargs", "word"), [
    ({"bit_period_s": 0.305}, "bit_period_s"),
    ({"bit_period_s": -0.3}, "bit_period_s"),
    ({"n_bits": 1}, "n_bits"),
    ({"n_bits": 8.0}, "n_bits"),
    ({"n_periods": 0}, "n_periods"),
    ({"ts_s": 0.0}, "ts_s"),
    ({"amplitude": float("nan")}, "amplitude"),
])
def test_prbs_bad_arguments(kwargs: dict, word: str) -> None:
    with pytest.raises(ValueError, match=word):
        prbs(**kwargs)


def test_prbs_limits_error_names_signal_limit_and_value() -> None:
    with pytest.raises(SignalError) as info:
        prbs(amplitude=0.6, offset=0.45)
    err = info.value
    assert err.signal == "prbs" and err.limit == 1.0 and err.value == pytest.approx(1.05)
    assert "prbs" in str(err) and "1.05" in str(err)
    with pytest.raises(SignalError) as info:
        prbs(amplitude=0.5, offset=0.45, limits=(0.0, 1.0))
    assert info.value.side == "lower" and info.value.value == pytest.approx(-0.05)


def test_prbs_info_lines() -> None:
    info = prbs_info(n_bits=8, bit_period_s=0.3, n_periods=3, ts_s=0.01)
    assert info.period_bits == 255
    assert info.lowest_omega_rad_s == pytest.approx(2 * math.pi / (255 * 0.3))
    assert info.null_omega_rad_s == pytest.approx(2 * math.pi / 0.3)
    assert info.n_samples == len(prbs(n_bits=8, bit_period_s=0.3, n_periods=3))
    # the -3 dB point of the sinc^2 envelope, checked against the envelope itself
    x = info.highest_omega_rad_s * info.bit_period_s / 2
    assert (math.sin(x) / x) ** 2 == pytest.approx(0.5, abs=1e-4)
    assert info.excites(1.0) and not info.excites(0.05)
    with pytest.raises(ValueError, match="bit_period_s"):
        prbs_info(bit_period_s=0.015, ts_s=0.01)


def test_prbs_spectrum_has_no_line_below_the_lowest() -> None:
    # the periodogram of whole periods only has power at multiples of the fundamental line
    n_bits, bit_n = 5, 2
    u = prbs(n_bits=n_bits, amplitude=1.0, bit_period_s=bit_n * 0.01, n_periods=4, offset=0.0)
    spec = np.abs(np.fft.rfft(u - u.mean())) ** 2
    n_per = 4  # the fundamental line sits at bin n_periods
    nonzero = np.nonzero(spec > 1e-9 * spec.max())[0]
    assert np.all(nonzero % n_per == 0)
    info = prbs_info(n_bits=n_bits, bit_period_s=bit_n * 0.01, n_periods=4)
    omega_first = 2 * math.pi * nonzero.min() / (len(u) * 0.01)
    assert omega_first == pytest.approx(info.lowest_omega_rad_s)


def test_ladder_step_sine_saw_chirp_shapes() -> None:
    r = ladder([2000.0, 4000.0, 6000.0], step_duration_s=0.05, ts_s=0.01, initial=1000.0)
    assert list(r) == [1000.0] * 5 + [2000.0] * 5 + [4000.0] * 5 + [6000.0] * 5
    s = step(1.0, 3.0, t_step_s=0.02, duration_s=0.05, ts_s=0.01)
    assert list(s) == [1.0, 1.0, 3.0, 3.0, 3.0]
    w = sine(100.0, 50.0, frequency_hz=0.25, duration_s=4.0, ts_s=0.01)
    assert len(w) == 400 and w[0] == pytest.approx(100.0) and w[100] == pytest.approx(150.0)
    z = saw(50.0, 150.0, period_s=1.0, duration_s=2.0, ts_s=0.01)
    assert z[0] == 50.0 and z[100] == 50.0 and z[99] == pytest.approx(149.0) and np.all(np.diff(z[:100]) > 0)
    c = chirp(0.0, 1.0, f0_hz=0.1, f1_hz=10.0, duration_s=10.0, ts_s=0.01)
    assert len(c) == 1000 and c[0] == pytest.approx(1.0) and np.max(np.abs(c)) <= 1.0 + 1e-12


@pytest.mark.parametrize(("fn", "word"), [
    (lambda: ladder([], 1.0, 0.01), "levels"),
    (lambda: ladder([1.0], 0.015, 0.01), "step_duration_s"),
    (lambda: step(0.0, 1.0, 2.0, 1.0, 0.01), "t_step_s"),
    (lambda: sine(0.0, 1.0, 60.0, 1.0, 0.01), "Nyquist"),
    (lambda: saw(0.0, 1.0, 0.0, 1.0, 0.01), "period_s"),
    (lambda: chirp(0.0, 1.0, 0.0, 1.0, 1.0, 0.01), "f0_hz"),
    (lambda: chirp(0.0, 1.0, 0.1, 1.0, 1.0, 0.01, method="cubic"), "method"),
    (lambda: sine(0.0, 1.0, 1.0, 1.0, 0.01, limits=(1.0, 0.0)), "limits"),
])
def test_bad_arguments_raise(fn, word: str) -> None:
    with pytest.raises(ValueError, match=word):
        fn()


def test_each_signal_checks_its_limits() -> None:
    lim = (0.0, 10.0)
    for name, fn in [("ladder", lambda: ladder([5.0, 11.0], 0.1, 0.01, limits=lim)),
                     ("step", lambda: step(5.0, -1.0, 0.1, 1.0, 0.01, limits=lim)),
                     ("sine", lambda: sine(5.0, 6.0, 1.0, 1.0, 0.01, limits=lim)),
                     ("saw", lambda: saw(-1.0, 5.0, 0.5, 1.0, 0.01, limits=lim)),
                     ("chirp", lambda: chirp(5.0, 5.5, 0.1, 1.0, 1.0, 0.01, limits=lim))]:
        with pytest.raises(SignalError) as info:
            fn()
        assert info.value.signal == name and info.value.limit in lim


_amp = st.floats(0.0, 2.0, allow_nan=False)
_off = st.floats(-1.5, 1.5, allow_nan=False)


@settings(derandomize=True, deadline=None, max_examples=60)
@given(n_bits=st.integers(2, 9), amplitude=_amp, offset=_off, bit_n=st.integers(1, 5),
       lo=st.floats(-1.0, 0.0), width=st.floats(0.0, 2.0))
def test_prbs_never_exceeds_its_limits(n_bits, amplitude, offset, bit_n, lo, width) -> None:
    limits = (lo, lo + width)
    try:
        u = prbs(n_bits=n_bits, amplitude=amplitude, bit_period_s=bit_n * 0.01, n_periods=1, offset=offset,
                 limits=limits)
    except SignalError as err:
        assert err.value < limits[0] or err.value > limits[1]
        return
    assert u.min() >= limits[0] and u.max() <= limits[1]


@settings(derandomize=True, deadline=None, max_examples=60)
@given(kind=st.sampled_from(["sine", "saw", "chirp", "ladder", "step"]), a=_off, b=_amp,
       f=st.floats(0.05, 5.0), lo=st.floats(-2.0, 0.0), width=st.floats(0.0, 4.0))
def test_setpoint_signals_never_exceed_their_limits(kind, a, b, f, lo, width) -> None:
    limits = (lo, lo + width)
    gen = {"sine": lambda: sine(a, b, f, 2.0, 0.01, limits=limits),
           "saw": lambda: saw(a, a + b, 0.5, 2.0, 0.01, limits=limits),
           "chirp": lambda: chirp(a, b, f, 2 * f, 2.0, 0.01, limits=limits),
           "ladder": lambda: ladder([a, a + b, a - b], 0.1, 0.01, limits=limits),
           "step": lambda: step(a, a + b, 0.5, 1.0, 0.01, limits=limits)}[kind]
    try:
        x = gen()
    except SignalError as err:
        assert err.value < limits[0] or err.value > limits[1]
        return
    assert x.min() >= limits[0] and x.max() <= limits[1]
