"""Campaign and scenario files: strict keys, ranges, built-ins."""

from __future__ import annotations

import pytest

from workbench.pipelines.config.campaign import default_campaign, load_campaign, short_campaign
from workbench.pipelines.config.scenarios import load_scenarios, paper_scenarios
from workbench.pipelines.errors import CampaignError


def test_builtin_campaigns_load():
    assert load_campaign(None) == default_campaign()
    assert load_campaign("short") == short_campaign()
    assert default_campaign().acquire.stiffnesses_n_per_m == (30e3, 50e3, 75e3)


def test_unknown_key_is_named_with_a_suggestion(tmp_path):
    f = tmp_path / "c.toml"
    f.write_text("[acquire]\nstifnesses_n_per_m = [30000.0]\n")
    with pytest.raises(CampaignError, match=r"acquire\.stifnesses_n_per_m.*did you mean 'stiffnesses_n_per_m'"):
        load_campaign(f)


def test_out_of_range_value_is_named(tmp_path):
    f = tmp_path / "c.toml"
    f.write_text("[acquire.prbs]\namplitude = 1.5\n")
    with pytest.raises(CampaignError, match=r"prbs\.amplitude = 1\.5 is out of range: expected 0\.0 to 1\.0"):
        load_campaign(f)


def test_wrong_type_and_bad_toml(tmp_path):
    f = tmp_path / "c.toml"
    f.write_text('[acquire]\nseed = "three"\n')
    with pytest.raises(CampaignError, match="acquire.seed must be an integer"):
        load_campaign(f)
    f.write_text("[acquire\n")
    with pytest.raises(CampaignError, match="not valid TOML"):
        load_campaign(f)
    with pytest.raises(CampaignError, match="no such file"):
        load_campaign(tmp_path / "missing.toml")


def test_choices_are_checked(tmp_path):
    f = tmp_path / "c.toml"
    f.write_text('[identify]\nstructure = "P7"\n')
    with pytest.raises(CampaignError, match="P7.*not one of"):
        load_campaign(f)


def test_scenario_file(tmp_path):
    f = tmp_path / "s.toml"
    f.write_text('[[scenario]]\nname = "a"\nstiffness_n_per_m = 40000.0\nlevels_n = [3000.0, 4000.0]\n'
                 'step_duration_s = 2.0\nlead_s = 0.5\n')
    (sc,) = load_scenarios(str(f))
    r, steps = sc.setpoint(0.01)
    assert len(r) == 50 + 2 * 200
    assert steps == [(50, sc.preload_n, 3000.0), (250, 3000.0, 4000.0)]
    assert r[49] == sc.preload_n and r[50] == 3000.0 and r[-1] == 4000.0


def test_scenario_file_errors(tmp_path):
    f = tmp_path / "s.toml"
    f.write_text('[[scenario]]\nname = "a"\nstiffness_n_per_m = -5.0\n')
    with pytest.raises(CampaignError, match="stiffness_n_per_m = -5.0 is out of range"):
        load_scenarios(str(f))
    f.write_text('[[scenario]]\nname = "a"\nbogus = 1\n')
    with pytest.raises(CampaignError, match="unknown key 'scenario\\[0\\].bogus'"):
        load_scenarios(str(f))
    f.write_text('[[scenario]]\nname = "a/b"\n')
    with pytest.raises(CampaignError, match="name"):
        load_scenarios(str(f))


def test_paper_scenarios_cover_the_paper_ladder_and_unseen_stiffnesses():
    sc = paper_scenarios()
    ladders = [s for s in sc if s.kind == "ladder"]
    assert sorted(s.stiffness_n_per_m for s in ladders) == [30e3, 50e3, 75e3]
    assert all(s.levels_n == (2000.0, 4000.0, 6000.0, 8000.0) for s in ladders)
    small = sorted(s.stiffness_n_per_m for s in sc if s.envelope_check)
    assert small == [30e3, 40e3, 50e3, 60e3, 75e3]
