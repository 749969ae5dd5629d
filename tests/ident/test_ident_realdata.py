"""Public records (tests/data/realdata) through pipelines.io.records: the structures they call for.

Dryer: detrended as MATLAB users do (``detrend(z, 0)``: each data set's own means removed,
estimation = first 500 samples, validation = last 500), initial state estimated in both the fit
and the validation (MATLAB ``compare`` default).
"""

from __future__ import annotations

import pytest

from workbench.ident import fit_p2, select_structure
from workbench.pipelines.io.records import read_record


@pytest.fixture(scope="module")
def realdata(realdata_dir):
    return realdata_dir


def test_dryer_p2d_preferred_and_validates(realdata):
    rec = read_record(realdata / "dryer.dat", input_col=0, output_col=1, ts_s=0.08)
    assert rec.u.size == 1000
    ue, ye = rec.u[:500] - rec.u[:500].mean(), rec.y[:500] - rec.y[:500].mean()
    uv, yv = rec.u[500:] - rec.u[500:].mean(), rec.y[500:] - rec.y[500:].mean()
    p2 = fit_p2(ue, ye, rec.ts_s, structure="P2")
    p2d = fit_p2(ue, ye, rec.ts_s, structure="P2D")
    assert p2d.aic < p2.aic and select_structure([p2, p2d], "aic") is p2d
    assert 0.0 < p2d.td_s < 0.5
    fit_val, _ = p2d.compare(uv, yv, initial="estimate")
    assert fit_val > 80.0
    assert fit_val > p2.compare(uv, yv)[0]


def test_heating_system_prefers_a_zero(realdata):
    rec = read_record(realdata / "heating_system.dat", input_col=1, output_col=2, time_col=0)
    assert rec.ts_s == pytest.approx(2.0)
    models = [fit_p2(rec.u, rec.y, None, t_s=rec.t_s, structure=s) for s in ("P1", "P2", "P2Z")]
    best = select_structure(models, "aic")
    assert best.structure == "P2Z"
    assert best.fit_percent > max(m.fit_percent for m in models if m is not best)


def test_actuator_flagged_as_resonant(realdata):
    rec = read_record(realdata / "actuator.mat", input_col="u", output_col="p")
    assert rec.u.size == 1024
    ts = 1.0  # not given with the data: time constants are in samples
    p2 = fit_p2(rec.u, rec.y, ts, structure="P2")
    p2u = fit_p2(rec.u, rec.y, ts, structure="P2U")
    assert p2u.aic < p2.aic
    assert p2u.zeta < 0.3                       # a lightly damped pair
    assert not p2.residual.passed               # the real-pole model leaves structure in the residual
    assert any(w.startswith("near_coincident_poles") for w in p2.warnings)  # pushed onto zeta = 1
