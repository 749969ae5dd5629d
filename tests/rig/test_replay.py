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
