"""The seed paper's identification reproduced on the simulated rig, through the CLI, and --import."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from typer.testing import CliRunner

from workbench.datasets import Store
from workbench.design import paper
from workbench.pipelines.cli.app import app

ENV = {"COLUMNS": "250"}


def _realdata() -> Path:
    """The public records shipped with the tests (tests/data/realdata)."""
    return Path(__file__).resolve().parents[2] / "data" / "realdata"


@pytest.fixture(scope="module")
def paper_identification(tmp_path_factory):
    """The default acquisition (8-bit PRBS, 0.3 s bits, 3 periods, +/-0.5 about 0.45, 5 kN) at 30/50/75."""
    root = tmp_path_factory.mktemp("store")
    runner = CliRunner(env=ENV)
    acq = runner.invoke(app, ["--store", str(root), "-q", "acquire"])
    assert acq.exit_code == 0, acq.output
    ids = [line.split()[0] for line in acq.stdout.splitlines()]
    assert len(ids) == 3
    idn = runner.invoke(app, ["--store", str(root), "identify", *ids])
    assert idn.exit_code == 0, idn.output
    return Store(root), idn.stdout.split()[0], idn.stderr


def test_the_identification_shows_its_progress_step_by_step(paper_identification):
    store, vid, stderr = paper_identification
    labels = list(store.load(vid).tables["models"].sort_values("stiffness_n_per_m")["label"])
    lines = [ln for ln in stderr.splitlines() if ln.startswith("identify: ")]
    shown = [ln.split("identify: ", 1)[1].rsplit(" ", 3)[0].rstrip("━ ") for ln in lines]
    assert shown == [f"experiment {label}" for label in labels] + ["joint fit and family"]
    assert all("100/100" in ln for ln in lines)


def test_paper_ranges_reproduced(paper_identification):
    store, vid, _stderr = paper_identification
    v = store.load(vid)
    models = v.tables["models"].sort_values("stiffness_n_per_m")
    k1 = paper.plant_gain_si_to_paper(models["k"].to_numpy())
    lo, hi = paper.PAPER_K1_RANGE
    assert np.all((k1 >= lo) & (k1 <= hi)), k1
    t1 = models["t1_s"].to_numpy()
    assert np.all((t1 >= paper.PAPER_TP1_RANGE_S[0]) & (t1 <= paper.PAPER_TP1_RANGE_S[1])), t1
    t2 = models["t2_s"].to_numpy()
    assert np.all((t2 >= paper.PAPER_TP2_RANGE_S[0]) & (t2 <= paper.PAPER_TP2_RANGE_S[1])), t2
    assert np.all(np.diff(t2) < 0), f"Tp2 must fall with stiffness: {t2}"
    assert np.all(models["fit_percent"] >= 90.0)
    # the paper table says the same
    assert v.tables["paper"][["K1_in_paper_range", "Tp1_in_paper_range", "Tp2_in_paper_range"]].all().all()


def test_family_and_frf_artefacts(paper_identification):
    store, vid, _stderr = paper_identification
    v = store.load(vid)
    fam = v.json["family"]
    env = fam["envelope"]
    models = v.tables["models"]
    # the envelope box contains every experiment's estimate
    for name, col in (("k", "k"), ("t1_s", "t1_s"), ("t2_s", "t2_s")):
        lo, hi = env[name]
        assert (models[col] >= lo).all() and (models[col] <= hi).all()
    frf = v.tables["frf"]
    assert set(frf["label"]) == set(models["label"])
    assert (frf["coherence"].between(0, 1)).all()
    # a constant environment: the recursive estimator flags no drift in any experiment
    assert not v.tables["consistency"]["drift_detected"].any()
    # no figures drawn here: the report draws the paper's Figs. 10 and 11 from these tables and
    # the acquisitions' samples (tests/pipelines/stages/test_run.py checks them in the report)
    assert not [name for name in v.files if name.startswith("fig_")]
    assert fam["acquisitions"] and len(fam["members"]) == len(models)


def test_import_external_record_prefers_delay_for_the_dryer(tmp_path):
    dryer = _realdata() / "dryer.dat"
    if not dryer.is_file():
        pytest.skip(f"real data not found at {dryer}")
    res = CliRunner(env=ENV).invoke(app, ["--store", str(tmp_path), "-q", "identify", "--import", str(dryer),
                                          "--ts-s", "0.08", "--input-col", "0", "--output-col", "1"])
    assert res.exit_code == 0, res.output
    store = Store(tmp_path)
    v = store.load(res.stdout.split()[0])
    table = v.tables["models"].set_index("structure")
    assert table.loc["P2D", "aic"] < table.loc["P2", "aic"]
    assert v.manifest["detrended"] and v.manifest["failed_structures"] == []


def test_identify_errors(tmp_path):
    runner = CliRunner(env=ENV)
    res = runner.invoke(app, ["--store", str(tmp_path), "identify"])
    assert res.exit_code == 1 and "at least one acquisition" in res.output
    res = runner.invoke(app, ["--store", str(tmp_path), "identify", "--import", str(tmp_path / "nope.csv"),
                              "--ts-s", "0.1", "--input-col", "0", "--output-col", "1"])
    assert res.exit_code == 1 and "nope.csv" in res.output and "Traceback" not in res.output
    const = tmp_path / "const.csv"
    const.write_text("u,y\n" + "".join(f"1.0,{i * 0.1}\n" for i in range(200)))
    res = runner.invoke(app, ["--store", str(tmp_path), "identify", "--import", str(const), "--ts-s", "0.1",
                              "--input-col", "u", "--output-col", "y"])
    low = res.output.lower()
    assert res.exit_code == 1 and ("constant" in low or "excitation" in low), res.output
