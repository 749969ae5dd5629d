"""RigParams: ranges, relations, TOML/dict round trips, digest."""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import pytest

from workbench.rig import DEFAULT_TOML_PATH, PARAM_GROUPS, RigParamError, RigParams

FIELDS = dataclasses.fields(RigParams)


def test_defaults_are_valid_and_geometry_matches_the_bore() -> None:
    p = RigParams()
    assert p.piston_area_m2 == pytest.approx(math.pi * 0.04**2 / 4.0, rel=1e-12)
    assert p.annulus_area_m2 == pytest.approx(math.pi * (0.04**2 - 0.02**2) / 4.0, rel=1e-12)
    assert p.n_substeps * p.dt_s == pytest.approx(p.ts_s, rel=1e-12)
    assert p.n_substeps == 50


def test_every_field_declares_unit_range_and_group() -> None:
    for f in FIELDS:
        lo, hi = f.metadata["range"]
        assert lo <= f.default <= hi, f.name
        assert isinstance(f.metadata["unit"], str) and f.metadata["unit"], f.name
        assert f.metadata["group"] in PARAM_GROUPS, f.name


@pytest.mark.parametrize("f", FIELDS, ids=lambda f: f.name)
def test_out_of_range_names_field_range_and_value(f: dataclasses.Field) -> None:
    lo, hi = f.metadata["range"]
    for bad in (lo - max(1.0, abs(lo)), hi * 10.0 + 1.0, float("nan"), float("inf")):
        with pytest.raises(RigParamError) as info:
            RigParams(**{f.name: bad})
        err = info.value
        assert err.field == f.name
        assert f"{lo:g}" in err.allowed and f"{hi:g}" in err.allowed
        assert f.name in str(err) and repr(bad) in str(err)


@pytest.mark.parametrize("bad", [True, "1.0", None, [1.0]])
def test_non_numbers_are_rejected(bad: object) -> None:
    with pytest.raises(RigParamError) as info:
        RigParams(stiffness_n_per_m=bad)
    assert info.value.field == "stiffness_n_per_m"


def test_ints_become_floats() -> None:
    p = RigParams(stiffness_n_per_m=30000)
    assert isinstance(p.stiffness_n_per_m, float) and p.stiffness_n_per_m == 30000.0


@pytest.mark.parametrize(("changes", "field"), [
    ({"duty_min": 0.5, "duty_max": 0.5}, "duty_min"),
    ({"seal_coulomb_n": 90.0}, "seal_breakaway_n"),
    ({"motor_coulomb_torque_n_m": 0.06}, "motor_breakaway_torque_n_m"),
    ({"dt_s": 0.0003}, "dt_s"),
    ({"dt_s": 0.02}, "dt_s"),
    ({"contact_position_m": 0.3}, "contact_position_m"),
    ({"annulus_area_m2": 2e-3}, "annulus_area_m2"),
    ({"relief_pressure_pa": 1.5e5}, "relief_pressure_pa"),
])
def test_relations_between_fields(changes: dict, field: str) -> None:
    with pytest.raises(RigParamError) as info:
        RigParams(**changes)
    assert info.value.field == field


def test_negative_stiffness_and_duty_outside_unit_interval() -> None:
    with pytest.raises(RigParamError, match="stiffness_n_per_m"):
        dataclasses.replace(RigParams(), stiffness_n_per_m=-30e3)
    with pytest.raises(RigParamError, match="duty_max"):
        RigParams(duty_max=1.2)


def test_replace_keeps_validating_and_is_frozen() -> None:
    p = dataclasses.replace(RigParams(), stiffness_n_per_m=30e3)
    assert p.stiffness_n_per_m == 30e3
    with pytest.raises(dataclasses.FrozenInstanceError):
        p.stiffness_n_per_m = 1.0  # type: ignore[misc]


def test_from_dict_unknown_key_suggests_closest() -> None:
    with pytest.raises(RigParamError) as info:
        RigParams.from_dict({"stifness_n_per_m": 30e3})
    assert info.value.field == "stifness_n_per_m"
    assert "stiffness_n_per_m" in info.value.allowed


def test_dict_round_trip_and_base() -> None:
    p = RigParams(stiffness_n_per_m=75e3, load_cell_noise_n=0.0)
    assert RigParams.from_dict(p.to_dict()) == p
    q = RigParams.from_dict({"moving_mass_kg": 12.0}, base=p)
    assert q.stiffness_n_per_m == 75e3 and q.moving_mass_kg == 12.0


def test_toml_round_trip_text_and_path(tmp_path: Path) -> None:
    p = dataclasses.replace(RigParams(), stiffness_n_per_m=30e3, internal_leakage_m3_per_s_pa=2.9e-12,
                            dt_s=0.01 / 40)
    text = p.to_toml()
    assert RigParams.from_toml(text) == p
    f = tmp_path / "rig.toml"
    f.write_text(text)
    assert RigParams.from_toml(f) == p
    assert RigParams.from_toml(str(f)) == p


def test_packaged_defaults_file_equals_defaults() -> None:
    assert DEFAULT_TOML_PATH.is_file()
    assert RigParams.from_toml(DEFAULT_TOML_PATH) == RigParams()
    text = DEFAULT_TOML_PATH.read_text()
    for f in FIELDS:  # every field present and commented with its unit
        line = next(ln for ln in text.splitlines() if ln.startswith(f"{f.name} ="))
        assert f"[{f.metadata['unit']}]" in line


def test_toml_partial_flat_keys() -> None:
    p = RigParams.from_toml("stiffness_n_per_m = 75e3\n[cylinder]\nmoving_mass_kg = 11.0\n")
    assert p.stiffness_n_per_m == 75e3 and p.moving_mass_kg == 11.0
    assert p.armature_resistance_ohm == RigParams().armature_resistance_ohm


@pytest.mark.parametrize(("text", "field", "hint"), [
    ("[motor]\narmature_resistence_ohm = 0.4\n", "armature_resistence_ohm", "armature_resistance_ohm"),
    ("[motr]\narmature_resistance_ohm = 0.4\n", "[motr]", "motor"),
    ("[pump]\narmature_resistance_ohm = 0.4\n", "armature_resistance_ohm", "[motor]"),
    ("stiffness_n_per_m = 1e3\n[environment]\nstiffness_n_per_m = 2e3\n", "stiffness_n_per_m", "once"),
    ("[environment]\nstiffness_n_per_m = -5.0\n", "stiffness_n_per_m", "[100"),
    ("stiffness_n_per_m = \n", "toml", "valid TOML"),
    ("no/such/rig.toml", "toml", "existing TOML file"),
])
def test_toml_rejects(text: str, field: str, hint: str) -> None:
    with pytest.raises(RigParamError) as info:
        RigParams.from_toml(text)
    assert info.value.field == field
    assert hint in info.value.allowed


def test_digest_is_stable_and_sensitive() -> None:
    a, b = RigParams(), RigParams()
    assert a.digest() == b.digest() and len(a.digest()) == 64
    c = dataclasses.replace(a, stiffness_n_per_m=a.stiffness_n_per_m * (1 + 1e-12))
    assert c.digest() != a.digest()
    assert RigParams.from_toml(a.to_toml()).digest() == a.digest()
