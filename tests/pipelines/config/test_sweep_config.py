"""Sweep definitions: strict TOML, distributions mapped from the unit cube, seeded samplers."""

from __future__ import annotations

import numpy as np
import pytest

from workbench.pipelines.config.sweep import (
    Distribution,
    load_sweep,
    paper_sweep,
    sample_seeds,
    sweep_from_mapping,
)
from workbench.pipelines.errors import CampaignError

BASE = {"controllers": ["paper", "pid75"], "scenarios": ["ladder_50kN"], "samples": 64}


def _sweep(**changes):
    return sweep_from_mapping({**BASE, **changes})


@pytest.mark.parametrize("data, words", [
    ({"sampels": 10}, ["sampels", "samples"]),
    ({"params": {"stifness_n_per_m": {"dist": "uniform", "low": 2e4, "high": 9e4}}},
     ["stifness_n_per_m", "stiffness_n_per_m"]),
    ({"params": {"stiffness_n_per_m": {"dist": "uniform", "low": 1.0, "high": 9e4}}},
     ["params.stiffness_n_per_m.low", "out of range"]),
    ({"params": {"air_fraction": {"dist": "normal", "mean": 0.01, "std": 0.0}}}, ["params.air_fraction.std"]),
    ({"params": {"air_fraction": {"dist": "normal", "mean": 0.01, "sd": 0.1}}}, ["params.air_fraction", "'sd'"]),
    ({"params": {"air_fraction": {"dist": "choice", "values": [0.01, 0.9]}}}, ["params.air_fraction.values[1]"]),
    ({"params": {"air_fraction": {"dist": "gamma"}}}, ["params.air_fraction.dist", "gamma"]),
    ({"params": {"moving_mass_kg": {"value": -1.0}}}, ["params.moving_mass_kg.value"]),
    ({"params": {"ts_s": {"value": 0.02}}}, ["params.ts_s"]),
    ({"params": {"compute_delay_samples": {"dist": "choice", "values": [0, 99]}}},
     ["compute_delay_samples.values[1]"]),
    ({"sampler": "halton"}, ["sampler", "halton"]),
    ({"samples": 0}, ["samples"]),
    ({"scenarios": ["ladder_55kN"]}, ["ladder_55kN", "ladder_50kN"]),
    ({"spec": {"overshoot_max": 2.0}}, ["spec.overshoot_max"]),
    ({"spec": {"sorce": "paper"}}, ["sorce"]),
    ({"controllers": ["paper", "paper"]}, ["repeat"]),
])
def test_bad_definitions_name_the_field(data, words):
    with pytest.raises(CampaignError) as err:
        _sweep(**data)
    for w in words:
        assert w in str(err.value)


def test_a_sample_the_rig_refuses_is_an_error_before_anything_runs():
    # Coulomb friction above the default breakaway (80 N) for some samples
    sw = _sweep(params={"seal_coulomb_n": {"dist": "uniform", "low": 40.0, "high": 120.0}})
    with pytest.raises(CampaignError, match=r"sample \d+ .*seal_breakaway_n"):
        sw.samples_table()


def test_toml_file_and_inline_scenario(tmp_path):
    p = tmp_path / "s.toml"
    p.write_text('name = "x"\nsamples = 5\ncontrollers = ["pid30"]\n'
                 '[[scenario]]\nname = "step"\nlevels_n = [1500.0]\nstep_duration_s = 2.0\n'
                 '[params.load_cell_noise_n]\nvalue = 3.0\n', encoding="utf-8")
    sw = load_sweep(p)
    assert sw.scenarios[0].name == "step" and sw.spec.source == "paper"  # no design: the paper's spec
    df = sw.samples_table()
    assert len(df) == 5 and (df["load_cell_noise_n"] == 3.0).all()
    (tmp_path / "bad.toml").write_text('samples = 5\n[[scenario]]\nname = "s"\nstifnes = 1\n', encoding="utf-8")
    with pytest.raises(CampaignError, match="stifnes"):
        load_sweep(tmp_path / "bad.toml")


@pytest.mark.parametrize("sampler", ["sobol", "lhs", "random"])
def test_samplers_are_seeded_and_stay_inside_the_distributions(sampler):
    params = {"stiffness_n_per_m": {"dist": "uniform", "low": 2e4, "high": 9e4},
              "moving_mass_kg": {"dist": "normal", "mean": 10.0, "std": 3.0, "low": 6.0, "high": 12.0},
              "internal_leakage_m3_per_s_pa": {"dist": "lognormal", "median": 3e-12, "sigma": 0.5},
              "compute_delay_samples": {"dist": "choice", "values": [0, 1, 2]}}
    a = _sweep(sampler=sampler, seed=3, params=params, samples=256).samples_table()
    b = _sweep(sampler=sampler, seed=3, params=params, samples=256).samples_table()
    c = _sweep(sampler=sampler, seed=4, params=params, samples=256).samples_table()
    assert a.equals(b) and not a.equals(c)
    assert a["stiffness_n_per_m"].between(2e4, 9e4).all()
    assert a["moving_mass_kg"].between(6.0, 12.0).all()  # truncated normal
    assert set(a["compute_delay_samples"]) == {0, 1, 2}
    # lognormal: median near the given one (256 samples; sampling error of the median ~ 0.08 sigma)
    assert abs(np.log(np.median(a["internal_leakage_m3_per_s_pa"]) / 3e-12)) < 0.15
    assert a["seed"].nunique() == 256


def test_sobol_prefix_and_seeds_do_not_depend_on_the_sample_count():
    params = {"stiffness_n_per_m": {"dist": "uniform", "low": 2e4, "high": 9e4}}
    small = _sweep(params=params, samples=40).samples_table()
    big = _sweep(params=params, samples=200).samples_table()
    assert small.equals(big.iloc[:40])
    assert (sample_seeds(0, 10) == sample_seeds(0, 50)[:10]).all()


def test_truncated_normal_ppf_matches_scipy_truncnorm():
    from scipy import stats

    d = Distribution.from_mapping("moving_mass_kg", {"dist": "normal", "mean": 10.0, "std": 2.0,
                                                     "low": 7.0, "high": 12.0})
    u = np.linspace(0.01, 0.99, 11)
    ref = stats.truncnorm((7.0 - 10.0) / 2.0, (12.0 - 10.0) / 2.0, loc=10.0, scale=2.0).ppf(u)
    np.testing.assert_allclose(d.ppf(u), ref, rtol=1e-12)


def test_paper_sweep_is_the_papers_question():
    sw = paper_sweep()
    assert sw.samples == 1000 and sw.controllers == ("latest:design", "paper", "pid75", "pid30")
    names = {p.name for p in sw.params}
    assert {"stiffness_n_per_m", "internal_leakage_m3_per_s_pa", "air_fraction", "seal_coulomb_n",
            "moving_mass_kg"} <= names
    df = sw.with_samples(64).samples_table()
    assert df["stiffness_n_per_m"].between(20e3, 90e3).all()


SCENARIO_FILE = """
[[scenario]]
name = "soft"
stiffness_n_per_m = 25000.0
preload_n = 1000.0
levels_n = [1500.0, 1200.0]
step_duration_s = 2.0

[[scenario]]
name = "stiff"
stiffness_n_per_m = 80000.0
levels_n = [2500.0]
"""


def test_scenario_files_join_the_sweep_relative_to_the_sweep_file(tmp_path):
    (tmp_path / "scen").mkdir()
    (tmp_path / "scen" / "rig-b.toml").write_text(SCENARIO_FILE, encoding="utf-8")
    p = tmp_path / "s.toml"
    p.write_text('samples = 4\ncontrollers = ["pid30"]\nscenarios = ["ladder_50kN", "scen/rig-b.toml"]\n',
                 encoding="utf-8")
    sw = load_sweep(p)
    assert [s.name for s in sw.scenarios] == ["ladder_50kN", "soft", "stiff"]
    soft = sw.scenarios[1]
    assert soft.stiffness_n_per_m == 25000.0 and soft.levels_n == (1500.0, 1200.0) and soft.step_duration_s == 2.0
    # an absolute path works from anywhere; the file's scenarios (not its path) are the parameters
    again = sweep_from_mapping({"samples": 4, "controllers": ["pid30"],
                                "scenarios": ["ladder_50kN", str(tmp_path / "scen" / "rig-b.toml")]})
    assert again.to_dict() == sw.to_dict()
    (tmp_path / "scen" / "rig-b.toml").write_text(SCENARIO_FILE.replace("25000.0", "26000.0"), encoding="utf-8")
    assert load_sweep(p).to_dict() != sw.to_dict()


@pytest.mark.parametrize("content, words", [
    (None, ["scenarios[0]", "missing.toml", "no such scenario file"]),
    ('[[scenario]]\nname = "x"\nstifness_n_per_m = 1.0\n', ["scenarios[0]", "stifnes"]),
    ('[[scenario]]\nname = "x"\nstiffness_n_per_m = 1.0\n', ["scenarios[0]", "stiffness_n_per_m", "range"]),
    ('[[scenario]]\nname = "ladder_50kN"\n', ["repeat", "ladder_50kN"]),
    ("not toml [", ["scenarios[0]", "not valid TOML"]),
])
def test_a_bad_scenario_file_is_an_error_naming_it_before_anything_runs(tmp_path, content, words):
    if content is not None:
        (tmp_path / "missing.toml").write_text(content, encoding="utf-8")
    p = tmp_path / "s.toml"
    p.write_text('samples = 4\ncontrollers = ["pid30"]\nscenarios = ["missing.toml", "ladder_50kN"]\n',
                 encoding="utf-8")
    with pytest.raises(CampaignError) as err:
        load_sweep(p)
    for w in words:
        assert w in str(err.value)


def test_the_sweep_command_refuses_a_bad_scenario_file_in_one_line(tmp_path):
    from typer.testing import CliRunner

    from workbench.pipelines.cli.app import app

    p = tmp_path / "s.toml"
    p.write_text('samples = 4\ncontrollers = ["pid30"]\nscenarios = ["nope.toml"]\n', encoding="utf-8")
    res = CliRunner().invoke(app, ["--store", str(tmp_path / "store"), "sweep", str(p)])
    assert res.exit_code == 1 and "Traceback" not in res.output
    (line,) = res.stderr.strip().splitlines()
    assert "nope.toml" in line and "no such scenario file" in line
    assert not (tmp_path / "store" / "cache").exists()  # nothing ran
