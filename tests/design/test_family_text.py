"""Families from text (a plant expression in s, measured columns) and the toolbox-style specs:
per-spec design frequencies, improper and tabulated weights, a constant sensitivity below 1."""

from __future__ import annotations

import math
import tomllib

import control
import numpy as np
import pytest

from workbench.design import DesignError, ParametricFamily, Spec, SpecError, Weight, bounds, templates
from workbench.design.family import pade_coefficients
from workbench.design.family_text import family_from_dict, frf_family_from_columns
from workbench.design.paper import paper_family, paper_spec


def _paper_toml() -> str:
    fam = paper_family()
    r, nom = fam.param_ranges, fam.nominal_params
    return (f'name = "paper-as-text"\nplant = "k/((1 + t1*s)*(1 + t2*s))"\n'
            f'nominal = {{ k = {nom["k"]!r}, t1 = {nom["t1"]!r}, t2 = {nom["t2"]!r} }}\n'
            "[params]\n" + "".join(f"{k} = [{lo!r}, {hi!r}]\n" for k, (lo, hi) in r.items()))


def test_a_family_toml_equal_to_the_paper_family_gives_the_same_bounds():
    built_in = paper_family()
    text = family_from_dict(tomllib.loads(_paper_toml()))
    assert text.param_ranges == built_in.param_ranges and text.nominal_params == built_in.nominal_params
    pts = built_in.samples(n_edge=30, n_interior=20)
    for a, b in zip(text.polys(pts), built_in.polys(pts), strict=True):
        np.testing.assert_array_equal(a, b)
    spec = paper_spec()
    kw = {"n_edge": 40, "n_interior": 20, "max_refine": 0}
    b_text = bounds(templates(text, spec.omegas_rad_s, **kw), spec)
    b_ref = bounds(templates(built_in, spec.omegas_rad_s, **kw), spec)
    assert b_text.specs == b_ref.specs
    for name, ref in b_ref.intervals.items():
        got = b_text.intervals[name]
        assert np.array_equal(np.isnan(got), np.isnan(ref)) and np.array_equal(np.isinf(got), np.isinf(ref))
        finite = np.isfinite(ref)
        assert finite.any()
        assert np.max(np.abs(got[finite] - ref[finite])) <= 1e-9, name


def _point_family() -> ParametricFamily:
    """One plant 2/(s + 1): the template at every frequency is the single point q = 1."""
    return family_from_dict({"plant": "k/(s + a)", "params": {"k": 2.0, "a": 1.0}})


def _at_minus_180(spec: Spec, name: str):
    tpl = templates(_point_family(), spec.omegas_rad_s, n_edge=2, n_interior=0, max_refine=0)
    b = bounds(tpl, spec)
    i = int(np.argmin(np.abs(b.phases_deg + 180)))
    return b, [b.at(name, k, i) for k in range(len(b.omegas_rad_s))]


def test_frequency_limited_improper_weight_closed_form_at_minus_180():
    # W(s) = (s + 0.2)/0.5 rises with frequency (improper); on L = -g: |1/(1 - g)| <= W
    # <=> |1 - g| >= 1/W: g outside (1 - 1/W, 1 + 1/W), or g < 1 + 1/W when 1/W >= 1
    spec = Spec.from_dict({"omegas_rad_s": [0.05, 3.0, 50.0], "robust_stability_m": 1.5,
                           "sensitivity": {"num": [1.0, 0.2], "den": [0.5], "omegas_rad_s": [0.05, 3.0]}})
    b, ivs = _at_minus_180(spec, "sensitivity")
    assert list(b.omegas_rad_s) == [0.05, 3.0, 50.0]
    for k, om in enumerate((0.05, 3.0)):
        w = abs(1j * om + 0.2) / 0.5
        (lo, hi), = ivs[k]
        assert hi == pytest.approx(20 * math.log10(1 + 1 / w), abs=1e-9)
        if 1 / w < 1:
            assert lo == pytest.approx(20 * math.log10(1 - 1 / w), abs=1e-9)
        else:
            assert lo == -math.inf
    assert ivs[2] == []       # 50 rad/s is outside the weight's own frequencies: no bound there
    assert b.at("robust_stability", 2, int(np.argmin(np.abs(b.phases_deg + 180))))  # which applies everywhere


def test_constant_sensitivity_bound_below_one_closed_form_at_minus_180():
    # |S| <= 0.3 below 1 rad/s: |1 - g| >= 1/0.3 forbids every g in (0, 1 + 1/0.3) at -180 deg
    w = 0.3
    spec = Spec.from_dict({"omegas_rad_s": [10.0], "sensitivity": {"value": w, "omegas_rad_s": [0.1, 1.0]}})
    assert spec.omegas_rad_s == (0.1, 1.0, 10.0)
    b, ivs = _at_minus_180(spec, "sensitivity")
    for k in (0, 1):
        (lo, hi), = ivs[k]
        assert lo == -math.inf
        assert hi == pytest.approx(20 * math.log10(1 + 1 / w), abs=1e-9)
    assert ivs[2] == []
    # the flat form keeps refusing a constant below 1 (it would apply at every frequency)
    with pytest.raises(SpecError) as exc:
        Spec.from_dict({"omegas_rad_s": [1.0], "sensitivity": w})
    assert exc.value.field == "sensitivity"


def test_points_weight_is_log_log_interpolated_and_round_trips():
    wt = Weight(points=((1.0, 1.0), (100.0, 10.0)))
    np.testing.assert_allclose(wt.mag(np.array([1.0, 10.0, 100.0, 0.1, 1e3])),
                               [1.0, math.sqrt(10.0), 10.0, 1.0, 10.0], rtol=1e-12)
    spec = Spec.from_dict({"omegas_rad_s": [1.0, 10.0], "sensitivity": {"points": [[1, 1.5], [100, 10]]},
                           "tracking": {"settling_time_s": 1.5, "overshoot_max": 0.1, "omegas_rad_s": [0.5, 2.0]}})
    assert Spec.from_dict(spec.to_dict()) == spec
    assert spec.omegas_rad_s == (0.5, 1.0, 2.0, 10.0)
    assert list(spec.applies("tracking", np.array([0.4, 1.0, 3.0]))) == [False, True, False]
    assert spec.tracking_omega_max_rad_s() == 2.0
    flat = paper_spec()
    assert Spec.from_dict(flat.to_dict()).to_dict() == flat.to_dict()
    assert flat.to_dict()["sensitivity"] == 1.2     # the flat form stays flat


@pytest.mark.parametrize("d, field", [
    ({"omegas_rad_s": [1.0], "sensitivity": {"value": 0.5, "omegas_rad_s": [-1.0]}}, "sensitivity.omegas_rad_s"),
    ({"omegas_rad_s": [1.0], "sensitivity": {"points": [[1, 2]]}}, "sensitivity.points"),
    ({"omegas_rad_s": [1.0], "sensitivity": {"value": 2.0, "num": [1.0], "den": [1.0]}}, "sensitivity"),
    ({"omegas_rad_s": [1.0], "sensitivity": {"points": [[1, 2], [10, 3]], "omegas_rad_s": [20.0]}},
     "sensitivity.omegas_rad_s"),
    ({"sensitivity": 2.0}, "omegas_rad_s"),
])
def test_bad_toolbox_specs_name_the_key(d, field):
    with pytest.raises(SpecError) as exc:
        Spec.from_dict(d)
    assert exc.value.field == field


@pytest.mark.parametrize("plant, needle", [
    ("k/(s + a) + __import__('os').system('true')", "Call"),
    ("k/(s + b)", "unknown name 'b'"),
    ("k.real/(s + a)", "Attribute"),
    ("'k'/(s + a)", "Constant"),
    ("k/(s + a", "valid expression"),
    ("exp(-s)*k/(s + a)", "Call"),
    ("k/(s + a) if k else 1", "IfExp"),
    ("k/(s^0.5 + a)", "rational function"),
])
def test_bad_expressions_name_the_key(plant, needle):
    with pytest.raises(SpecError) as exc:
        family_from_dict({"plant": plant, "params": {"k": [1, 2], "a": [1, 2]}})
    assert exc.value.field == "plant" and needle in str(exc.value)


def test_the_issue_family_parses_with_a_delay():
    d = tomllib.loads('''
name = "my-plant"
plant = "k*(s + a)/(s*(s^2 + 2*z*wn*s + wn^2))"
delay_s = "tau"
nominal = { k = 10, a = 2, z = 0.2, wn = 30, tau = 0.005 }
[params]
k = [10, 40]
a = [1, 2]
z = [0.1, 0.4]
wn = [20, 30]
tau = [0, 0.01]
''')
    fam = family_from_dict(d)
    pts = fam.samples(n_edge=3, n_interior=5)
    w = np.array([0.3, 3.0, 30.0])
    k, a, z, wn, tau = (pts[n] for n in ("k", "a", "z", "wn", "tau"))
    s = 1j * w[:, None]
    expected = k * (s + a) / (s * (s**2 + 2 * z * wn * s + wn**2)) * np.exp(-s * tau)
    np.testing.assert_allclose(fam.response(w, pts), expected, rtol=1e-12)
    # the nominal phase is continuous: the integrator, the resonance and the delay
    ph = fam.nominal_phase_rad(w)
    ref = np.unwrap(np.angle(fam.nominal_response(np.geomspace(0.01, 30.0, 20000))))
    assert ph[-1] == pytest.approx(ref[-1], abs=1e-6)
    # polys carry the Pade approximant of the delay, as python-control builds it
    num, den = pade_coefficients(np.array([0.01]), 4)
    pn, pd = control.pade(0.01, 4)
    np.testing.assert_allclose(num[0] / den[0, 0], np.asarray(pn) / pd[0], rtol=1e-10)
    np.testing.assert_allclose(den[0] / den[0, 0], np.asarray(pd) / pd[0], rtol=1e-10)


def test_unstable_and_improper_plants_are_refused_unless_allowed():
    base = {"params": {"k": [1, 2], "a": [1, 2]}}
    with pytest.raises(DesignError) as exc:
        family_from_dict({**base, "plant": "k/(s - a)"})
    assert exc.value.reason == "unstable_plant"
    family_from_dict({**base, "plant": "k/(s - a)", "allow_unstable": True})
    with pytest.raises(DesignError) as exc:
        family_from_dict({**base, "plant": "k*s^2/(s + a)"})
    assert exc.value.reason == "improper_plant"
    family_from_dict({**base, "plant": "k*s^2/(s + a)", "allow_improper": True})
    with pytest.raises(SpecError) as se:
        family_from_dict({**base, "plant": "k/(s + a)", "allow_unstable": "yes"})
    assert se.value.field == "allow_unstable"
    with pytest.raises(SpecError) as se:
        family_from_dict({**base, "plant": "k/(s + a)", "nominal": {"k": 5, "a": 1}})
    assert se.value.field == "nominal.k"


def test_frf_columns_mag_phase_and_re_im():
    w = np.geomspace(0.1, 100, 30)
    p1 = 3.0 / (1j * w + 1)
    p2 = 5.0 / (0.5j * w + 1)
    fam = frf_family_from_columns({"omega_rad_s": w, "mag_db_a": 20 * np.log10(np.abs(p1)),
                                   "phase_deg_a": np.degrees(np.angle(p1)), "re_b": p2.real, "im_b": p2.imag},
                                  name="m", nominal_experiment="b")
    assert fam.labels == ("a", "b") and fam.nominal_index == 1
    np.testing.assert_allclose(fam.response(w, fam.samples()), np.stack([p1, p2], axis=1), rtol=1e-12)
    with pytest.raises(SpecError):
        frf_family_from_columns({"omega_rad_s": w, "mag_a": np.abs(p1)})
    with pytest.raises(SpecError):
        frf_family_from_columns({"omega_rad_s": w, "gain_a": np.abs(p1)})
