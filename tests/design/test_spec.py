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


def test_robust_stability_carries_its_own_design_frequencies():
    import math

    from workbench.design import bounds, templates
    from workbench.design.family_text import family_from_dict

    text = """
omegas_rad_s = [0.05, 50.0]
robust_stability_m = { value = 1.5, omegas_rad_s = [0.5, 5.0] }
sensitivity = 2.0
"""
    spec = Spec.from_toml(text)
    assert spec.robust_stability_m == 1.5 and spec.robust_stability_omegas_rad_s == (0.5, 5.0)
    assert spec.omegas_rad_s == (0.05, 0.5, 5.0, 50.0)        # the common list and its own
    assert list(spec.applies("robust_stability", np.array([0.05, 0.5, 2.0, 5.0, 50.0]))) == \
        [False, True, True, True, False]
    assert list(spec.applies("sensitivity", np.array([0.05, 50.0]))) == [True, True]
    # the table form round-trips; the flat form stays flat (the paper's spec dict is unchanged)
    assert spec.to_dict()["robust_stability_m"] == {"value": 1.5, "omegas_rad_s": [0.5, 5.0]}
    assert Spec.from_dict(spec.to_dict()) == spec
    assert paper_spec().to_dict()["robust_stability_m"] == paper_spec().robust_stability_m
    assert paper_spec().robust_stability_omegas_rad_s is None
    # robust stability alone may give the design frequencies
    assert Spec.from_dict({"robust_stability_m": {"value": 1.2, "omegas_rad_s": [2.0, 1.0]}}).omegas_rad_s == (1.0, 2.0)
    # bounded inside its range only: one plant 2/(s + 1), at -180 deg |L/(1 + L)| <= M forbids
    # g in (M/(M + 1), M/(M - 1)) for L = -g
    fam = family_from_dict({"plant": "k/(s + a)", "params": {"k": 2.0, "a": 1.0}})
    tpl = templates(fam, spec.omegas_rad_s, n_edge=2, n_interior=0, max_refine=0)
    b = bounds(tpl, spec)
    i = int(np.argmin(np.abs(b.phases_deg + 180)))
    m = 1.5
    for k, om in enumerate(b.omegas_rad_s):
        ivs = b.at("robust_stability", k, i)
        if 0.5 <= om <= 5.0:
            (lo, hi), = ivs
            assert lo == pytest.approx(20 * math.log10(m / (m + 1)), abs=1e-9)
            assert hi == pytest.approx(20 * math.log10(m / (m - 1)), abs=1e-9)
        else:
            assert ivs == []
        assert b.at("sensitivity", k, i)                       # which applies everywhere


@pytest.mark.parametrize("d, field", [
    ({"omegas_rad_s": [1.0], "robust_stability_m": {"value": 1.2, "omegas_rad_s": [-1.0]}},
     "robust_stability_m.omegas_rad_s"),
    ({"omegas_rad_s": [1.0], "robust_stability_m": {"value": 0.9, "omegas_rad_s": [1.0]}}, "robust_stability_m"),
    ({"omegas_rad_s": [1.0], "robust_stability_m": {"omegas_rad_s": [1.0]}}, "robust_stability_m"),
    ({"omegas_rad_s": [1.0], "robust_stability_m": {"value": 1.2, "omega": [1.0]}}, "robust_stability_m.omega"),
    ({"omegas_rad_s": [1.0], "robust_stability_omegas_rad_s": [1.0]}, "robust_stability_omegas_rad_s"),
])
def test_bad_robust_stability_tables_name_the_key(d, field):
    with pytest.raises(SpecError) as exc:
        Spec.from_dict(d)
    assert exc.value.field == field
