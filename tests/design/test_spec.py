"""Specs: parsing, validation, the synthesised tracking models."""

import numpy as np
import pytest
from scipy import signal

from workbench.design import Spec, SpecError, Tracking, Weight, timeresp
from workbench.design.paper import paper_spec

TOML = """
omegas_rad_s = [0.1, 1, 10]
robust_stability_m = 1.3
sensitivity = { num = [1, 0], den = [1, 2] }
input_disturbance = 50.0
ts_s = 0.01
[tracking]
settling_time_s = 2.0
overshoot_max = 0.05
"""


def test_toml_roundtrip():
    s = Spec.from_toml(TOML)
    assert s.omegas_rad_s == (0.1, 1.0, 10.0)
    assert s.sensitivity.num == (1.0, 0.0)
    assert s.spec_names == ["robust_stability", "sensitivity", "input_disturbance", "tracking"]
    assert Spec.from_dict(s.to_dict()) == s


def test_toml_file(tmp_path):
    p = tmp_path / "spec.toml"
    p.write_text(TOML)
    assert Spec.from_toml(p) == Spec.from_toml(TOML)


def test_unknown_key_lists_valid_ones():
    with pytest.raises(SpecError) as exc:
        Spec.from_dict({"omegas_rad_s": [1.0], "robust_stability": 1.4})
    assert exc.value.field == "robust_stability"
    assert "robust_stability_m" in str(exc.value) and "tracking" in str(exc.value)
    with pytest.raises(SpecError, match="settling_time_s"):
        Spec.from_dict({"omegas_rad_s": [1.0], "tracking": {"settling_s": 1.0}})


@pytest.mark.parametrize("d, field", [
    ({"omegas_rad_s": [-1.0]}, "omegas_rad_s"),
    ({"omegas_rad_s": [1.0], "robust_stability_m": 0.9}, "robust_stability_m"),
    ({"omegas_rad_s": [1.0], "ts_s": 0.0}, "ts_s"),
    ({"omegas_rad_s": [1.0], "sensitivity": 0.5}, "sensitivity"),
    ({"omegas_rad_s": [1000.0], "ts_s": 0.01}, "omegas_rad_s"),
    ({"omegas_rad_s": [1.0], "tracking": {"settling_time_s": 1.0, "overshoot_max": 2.0}}, "tracking.overshoot_max"),
])
def test_out_of_range_names_field_range_value(d, field):
    with pytest.raises(SpecError) as exc:
        Spec.from_dict(d)
    assert exc.value.field == field
    assert repr(exc.value.value) in str(exc.value) or str(exc.value.value) in str(exc.value)


def test_weight_tf_magnitude():
    w = Weight(num=(1.0, 0.0), den=(1.0, 2.0))
    om = np.array([0.5, 2.0, 100.0])
    assert np.allclose(w.mag(om), om / np.sqrt(om**2 + 4))


@pytest.mark.parametrize("ts, os_max, tr", [(1.5, 0.10, None), (3.0, 0.05, None), (1.0, 0.2, 0.1)])
def test_synthesised_models_meet_their_targets(ts, os_max, tr):
    trk = Tracking(settling_time_s=ts, overshoot_max=os_max, rise_time_s=tr)
    t = np.linspace(0, 10 * ts, 40001)
    _, yu = signal.step((trk.tu_num, trk.tu_den), T=t)
    _, yl = signal.step((trk.tl_num, trk.tl_den), T=t)
    assert timeresp.overshoot(t, yu, 0, 1) <= os_max + 1e-3
    assert timeresp.overshoot(t, yu, 0, 1) >= os_max - 5e-3       # uses the allowed overshoot
    assert timeresp.settling_time(t, yu, 0, 1) <= ts * 1.001
    assert timeresp.overshoot(t, yl, 0, 1) == 0.0                 # overdamped
    assert timeresp.settling_time(t, yl, 0, 1) == pytest.approx(ts, rel=2e-3)
    if tr is not None:
        assert timeresp.rise_time(t, yu, 0, 1) == pytest.approx(tr, rel=2e-3)
    assert len(trk.tu_den) == 4 and len(trk.tl_den) == 5
    w = np.geomspace(1e-3, 1e3, 500)
    assert np.all(trk.delta_db(w) >= -1e-9)                       # |Tl| <= |Tu| everywhere


def test_paper_spec():
    s = paper_spec()
    assert s.robust_stability_m == 1.4 and s.sensitivity.value == 1.2
    assert len(s.omegas_rad_s) == 9
