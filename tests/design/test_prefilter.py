"""The prefilter search's Tustin transform against scipy's."""

import numpy as np
import pytest
from scipy import signal

from workbench.design._prefilter import Tustin


@pytest.mark.filterwarnings("ignore::scipy.signal.BadCoefficients")
@pytest.mark.parametrize("n", [1, 2, 3, 4])
def test_tustin_is_scipy_bilinear_bit_for_bit(n):
    rng = np.random.default_rng(n)
    for fs in (100.0, 733.3333333333334, 1e4):
        tustin = Tustin(fs, n)
        for _ in range(50):
            den = np.r_[10 ** rng.uniform(-6, 1, n), 1.0]
            m = int(rng.integers(0, n + 1))
            num = np.r_[10 ** rng.uniform(-4, 1, m), 1.0]
            if rng.random() < 0.2 and m > 1:
                num[1] = 0.0   # a zero coefficient inside
            b, a = tustin(num, den)
            b_ref, a_ref = signal.bilinear(num, den, fs=fs)
            assert b.tobytes() == np.asarray(b_ref, dtype=float).tobytes(), (num, den, fs)
            assert a.tobytes() == np.asarray(a_ref, dtype=float).tobytes(), (num, den, fs)


def test_tustin_refuses_another_order():
    with pytest.raises(ValueError, match="order"):
        Tustin(100.0, 2)(np.array([1.0]), np.array([1.0, 1.0, 1.0, 1.0]))
