"""ReplayRig: plays a recording back; strict mode proves the same commands are sent again."""

from __future__ import annotations

import numpy as np
import pytest

from workbench.rig.base import RigError, RigParamError, Sample
from workbench.rig.linear import LinearRig
from workbench.rig.loop import run_open_loop
from workbench.rig.replay import ReplayRig

PRELOAD = 5000.0
DUTY = np.r_[np.full(10, 0.5), np.full(10, 1.5), np.full(10, 0.3)]  # 1.5 is saturated by the rig


@pytest.fixture(scope="module")
def recording():
    return run_open_loop(LinearRig(11310.0, 0.13, 6.8, seed=9), DUTY, preload_n=PRELOAD)


def test_rerunning_the_experiment_gives_the_recording(recording):
    replay = ReplayRig(recording)
    assert len(replay) == len(DUTY) and replay.ts_s == pytest.approx(0.01)
    again = run_open_loop(replay, DUTY, preload_n=PRELOAD)
    for name in recording.columns:
        np.testing.assert_array_equal(again[name], recording[name])


def test_strict_refuses_a_different_command(recording):
    replay = ReplayRig(recording)
    replay.start(PRELOAD)
    for u in DUTY[:4]:
        replay.step(float(u))
    with pytest.raises(RigError) as info:
        replay.step(0.51)
    assert info.value.reason == "duty_mismatch" and "sample 5" in str(info.value)


def test_non_strict_plays_back_whatever_is_commanded(recording):
    replay = ReplayRig(recording, strict=False)
    replay.start(PRELOAD)
    got = [replay.step(-1.0).force_n for _ in DUTY]
    np.testing.assert_array_equal(got, recording["force_n"][1:])


def test_preload_must_match_the_first_force(recording):
    with pytest.raises(RigError) as info:
        ReplayRig(recording).start(PRELOAD + 100.0)
    assert info.value.reason == "preload_mismatch"
    ReplayRig(recording, preload_tol_n=200.0).start(PRELOAD + 100.0)


def test_end_of_recording(recording):
    replay = ReplayRig(recording, strict=False)
    replay.start(PRELOAD)
    for _ in DUTY:
        replay.step(0.0)
    with pytest.raises(RigError) as info:
        replay.step(0.0)
    assert info.value.reason == "end_of_recording"
    rec = run_open_loop(ReplayRig(recording), np.r_[DUTY, 0.5], preload_n=PRELOAD)
    assert rec.aborted == "end_of_recording" and len(rec) == len(recording)


def test_dict_of_arrays_without_k_and_with_a_gap(recording):
    cols = {n: np.asarray(recording[n]) for n in Sample.field_names() if n != "k"}
    replay = ReplayRig(cols, strict=False)
    assert replay.start(PRELOAD).k == 0
    keep = np.r_[0:5, 7:len(recording)]  # samples 5 and 6 were never received
    gapped = {n: np.asarray(recording[n])[keep] for n in Sample.field_names()}
    replay = ReplayRig(gapped, strict=False)
    assert replay.ts_s == pytest.approx(0.01)
    replay.start(PRELOAD)
    assert [replay.step(0.0).k for _ in range(6)] == [1, 2, 3, 4, 7, 8]


def test_bad_recordings_are_rejected(recording):
    cols = {n: np.asarray(recording[n]) for n in Sample.field_names()}
    missing = {n: v for n, v in cols.items() if n != "current_a"}
    with pytest.raises(RigParamError) as info:
        ReplayRig(missing)
    assert "current_a" in str(info.value)
    warped = dict(cols, t_s=cols["t_s"] * np.linspace(1, 1.5, len(recording)))
    with pytest.raises(RigParamError) as info:
        ReplayRig(warped)
    assert info.value.field == "t_s"
    with pytest.raises(RigParamError):
        ReplayRig({n: v[:0] for n, v in cols.items()})


def test_rig_id_is_a_digest_of_the_data(recording):
    a, b = ReplayRig(recording), ReplayRig(recording)
    assert a.rig_id == b.rig_id and a.rig_id.startswith("replay-")
    other = run_open_loop(LinearRig(11310.0, 0.13, 6.8, seed=10), DUTY, preload_n=PRELOAD)
    assert ReplayRig(other).rig_id != a.rig_id
    assert ReplayRig(recording, rig_id="sim-abc").rig_id == "sim-abc"


def test_equilibrium_duty_comes_from_row_zero(recording):
    assert ReplayRig(recording).equilibrium_duty == recording["duty"][0] == pytest.approx(PRELOAD / 11310.0)
    assert ReplayRig(recording, equilibrium_duty=0.3).equilibrium_duty == 0.3


# --- metadata check --------------------------------------------------------------------------------

META = {"stiffness_n_per_m": 50000.0, "ts_s": 0.01,
        "prbs": {"n_bits": 8, "amplitude": 0.5, "bit_period_s": 0.3, "n_periods": 3, "offset": 0.45},
        "rig_params": {"stiffness_n_per_m": 50000.0, "ts_s": 0.01, "stroke_m": 0.3}}


def test_metadata_that_matches_is_accepted(recording):
    rig = ReplayRig(recording, metadata=META, expect=META)
    assert rig.mismatches == ()


def test_a_replay_of_another_stiffness_is_refused_by_name(recording):
    asked = {**META, "stiffness_n_per_m": 75000.0,
             "rig_params": {**META["rig_params"], "stiffness_n_per_m": 75000.0}}
    with pytest.raises(RigError) as info:
        ReplayRig(recording, metadata=META, expect=asked)
    assert info.value.reason == "replay_mismatch"
    assert "stiffness_n_per_m: recorded 50000.0, expected 75000.0" in str(info.value)
    assert "rig_params.stiffness_n_per_m" in str(info.value)


@pytest.mark.parametrize("change, named", [
    ({"ts_s": 0.005}, "ts_s"),
    ({"prbs": {**META["prbs"], "n_bits": 9}}, "prbs.n_bits"),
    ({"rig_params": {**META["rig_params"], "stroke_m": 0.4}}, "rig_params.stroke_m"),
])
def test_each_checked_field_is_named(recording, change, named):
    with pytest.raises(RigError) as info:
        ReplayRig(recording, metadata=META, expect={**META, **change})
    assert named in str(info.value)


def test_accept_mismatch_keeps_the_mismatch(recording):
    rig = ReplayRig(recording, metadata=META, expect={**META, "stiffness_n_per_m": 75000.0},
                    accept_mismatch=True)
    assert rig.mismatches == ("stiffness_n_per_m: recorded 50000.0, expected 75000.0",)
    again = run_open_loop(rig, DUTY, preload_n=PRELOAD)
    np.testing.assert_array_equal(again["force_n"], recording["force_n"])


def test_no_recorded_metadata_cannot_be_checked(recording):
    with pytest.raises(RigError) as info:
        ReplayRig(recording, expect=META)
    assert "not recorded" in str(info.value)
    assert ReplayRig(recording).mismatches == ()  # nothing asked, nothing checked


def test_acquire_refuses_a_replay_of_another_stiffness_and_names_an_accepted_one(tmp_path):
    from typer.testing import CliRunner

    from workbench.datasets import Store
    from workbench.pipelines.cli import app

    runner = CliRunner(env={"COLUMNS": "250"})
    short = ["--prbs-bits", "5", "--prbs-periods", "2"]
    res = runner.invoke(app, ["--store", str(tmp_path), "-q", "acquire", *short, "-k", "50000"])
    assert res.exit_code == 0, res.output
    store = Store(tmp_path)
    path = store.artefact_path(res.stdout.split()[0], "recording.mcap")
    bad = runner.invoke(app, ["--store", str(tmp_path), "-q", "acquire", *short, "-k", "75000",
                              "--rig", f"replay:{path}"])
    assert bad.exit_code == 1
    assert "stiffness_n_per_m: recorded 50000.0, expected 75000.0" in bad.output
    ok = runner.invoke(app, ["--store", str(tmp_path), "-q", "acquire", *short, "-k", "75000",
                             "--rig", f"replay:{path}", "--accept-mismatch"])
    assert ok.exit_code == 0, ok.output
    vid = ok.stdout.split()[0]
    v = store.load(vid)
    assert any("stiffness_n_per_m" in m for m in v.manifest["replay_mismatch"])
    shown = runner.invoke(app, ["--store", str(tmp_path), "show", vid])
    assert "replay mismatch accepted" in shown.output and "stiffness_n_per_m" in shown.output
