"""Bad input: each case raises the domain error with a message that says what is wrong."""

from __future__ import annotations

import numpy as np
import pytest

from workbench.ident import IdentDataError, IdentificationError, fit_joint, fit_p2


@pytest.fixture(scope="module")
def record(prbs, ref_sim):
    u = prbs(6, 10, 2)
    y = ref_sim(2.0, 0.1, 1.0, u, 0.01) + 1e-3 * np.random.default_rng(0).standard_normal(u.size)
    return u, y


def test_too_short(record):
    u, y = record
    with pytest.raises(IdentDataError, match="too short") as ei:
        fit_p2(u[:20], y[:20], 0.01)
    assert ei.value.reason == "too_short"


def test_constant_input(record):
    _, y = record
    with pytest.raises(IdentDataError, match="constant") as ei:
        fit_p2(np.full(y.size, 0.45), y, 0.01)
    assert ei.value.reason == "constant_input"


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
@pytest.mark.parametrize("where", ["u", "y"])
def test_non_finite_names_first_index(record, bad, where):
    u, y = (a.copy() for a in record)
    arr = u if where == "u" else y
    arr[137] = bad
    arr[300] = bad
    with pytest.raises(IdentDataError, match="index 137") as ei:
        fit_p2(u, y, 0.01)
    assert ei.value.index == 137 and ei.value.field == where and ei.value.reason == "non_finite"


def test_non_uniform_time_base(record):
    u, y = record
    t = np.arange(u.size) * 0.01
    t[400:] += 0.003
    with pytest.raises(IdentDataError, match="not uniform") as ei:
        fit_p2(u, y, None, t_s=t)
    assert ei.value.reason == "non_uniform_time" and ei.value.index == 399
    # a uniform time vector gives the sample period
    m = fit_p2(u, y, None, t_s=np.arange(u.size) * 0.01)
    assert m.ts_s == pytest.approx(0.01)


def test_length_mismatch_and_bad_args(record):
    u, y = record
    with pytest.raises(IdentDataError, match="same length"):
        fit_p2(u, y[:-1], 0.01)
    with pytest.raises(IdentDataError, match="ts_s"):
        fit_p2(u, y, -0.01)
    with pytest.raises(IdentDataError, match="initial"):
        fit_p2(u, y, 0.01, initial="guess")
    with pytest.raises(IdentDataError, match="structure"):
        fit_p2(u, y, 0.01, structure="P3")
    with pytest.raises(IdentDataError, match="record 1"):
        fit_joint([(u, y), (u[:10], y[:10])], 0.01)


def test_non_convergence_raises_with_reason(record):
    u, y = record
    with pytest.raises(IdentificationError, match="did not converge") as ei:
        fit_p2(u, y, 0.01, max_nfev=1)
    assert ei.value.reason == "not_converged" and ei.value.structure == "P2"
    assert isinstance(ei.value, RuntimeError)
