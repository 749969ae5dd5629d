"""``identify --import`` of any record: parquet and MCAP (a real ``workbench acquire`` recording
included), a checked time column, estimation/validation splits with MATLAB-style ``compare`` and
``resid``, and a family at a stated confidence that ``workbench design`` takes end to end.

The CLI runs in real subprocesses (the installed ``workbench`` console script)."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from scipy import stats

from workbench.datasets import McapRecorder, Store
from workbench.ident import ProcessModel, residual_test
from workbench.pipelines.stages import STAGE_PREFIXES

WORKBENCH = shutil.which("workbench", path=str(Path(sys.executable).parent)) or "workbench"
ENV = {**os.environ, "COLUMNS": "250", "PYTHONWARNINGS": "ignore"}


def _wb(store: Path, *args: str, timeout: float = 900) -> subprocess.CompletedProcess:
    return subprocess.run([WORKBENCH, "--store", str(store), "-q", *args], capture_output=True, text=True,
                          env=ENV, timeout=timeout)


def _ok(out: subprocess.CompletedProcess) -> str:
    assert out.returncode == 0, (out.returncode, out.stdout, out.stderr)
    return out.stdout.split()[0]


def _refused(out: subprocess.CompletedProcess, *needles: str) -> str:
    """One line on stderr starting with ``error:``, exit 1, nothing on stdout, no traceback."""
    assert out.returncode == 1, (out.returncode, out.stdout, out.stderr)
    assert out.stdout == ""
    lines = [ln for ln in out.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error:"), out.stderr
    for needle in needles:
        assert needle in lines[0], (needle, lines[0])
    return lines[0]


def _store(root: Path) -> Store:
    return Store(root, stage_prefixes=STAGE_PREFIXES)


def _nrmse_fit(y: np.ndarray, y_hat: np.ndarray) -> float:
    """MATLAB's compare fit, written out here: 100 (1 - ||y - y_hat|| / ||y - mean(y)||)."""
    return 100.0 * (1.0 - np.sqrt(np.sum((y - y_hat) ** 2)) / np.sqrt(np.sum((y - y.mean()) ** 2)))


# -- a real acquisition on the simulated rig, shared by the MCAP, parquet and design tests ----------

@pytest.fixture(scope="module")
def rig_record(tmp_path_factory):
    """A short PRBS acquisition at 50 kN/m (6-bit register, 2 periods), its recording exported as
    a file, and the identify stage's own identification of it."""
    root = tmp_path_factory.mktemp("rig")
    store = root / "store"
    acq = _ok(_wb(store, "acquire", "-k", "50e3", "--prbs-bits", "6", "--prbs-periods", "2"))
    mcap = root / "recording.mcap"
    assert _wb(store, "export-file", acq, "recording.mcap", "-o", str(mcap)).returncode == 0
    samples = root / "samples.parquet"
    assert _wb(store, "export-file", acq, "samples", "-o", str(samples)).returncode == 0
    idn = _ok(_wb(store, "identify", acq))
    return {"store": store, "acq": acq, "mcap": mcap, "samples": samples, "idn": idn}


def test_the_mcap_recording_of_a_real_acquisition_gives_the_identify_stage_model(rig_record):
    """By channel (the force channel has one field; the duty channel by channel:field): the
    recording is aligned like the identify stage aligns it, and the P2 model is the stage's."""
    store = rig_record["store"]
    out = _wb(store, "identify", "--import", str(rig_record["mcap"]), "--input", "/rig/command/duty:duty",
              "--output", "/rig/load_cell/force", "--json")
    assert out.returncode == 0, out.stderr
    result = json.loads(out.stdout)[0]
    assert result["stage"] == "identify_import" and result["id"].startswith("imp-")
    s = _store(store)
    v = s.load(result["id"])
    rec = v.manifest["record"]
    acq = s.load(rig_record["acq"])
    assert rec["time_source"] == "mcap log time" and rec["aligned"] == "rig convention"
    assert rec["ts_s"] == acq.manifest["ts_s"] and rec["n_read"] == acq.manifest["n_samples"]
    assert rec["n_samples"] == rec["n_read"] - 1 and rec["input"] == "/rig/command/duty:duty"
    assert rec["output"] == "/rig/load_cell/force:force_n"
    mine = v.tables["models"].set_index("structure").loc["P2"]
    stage = s.load(rig_record["idn"]).tables["models"].iloc[0]
    for p in ("k", "t1_s", "t2_s"):
        assert abs(mine[p] - stage[p]) < 0.01 * stage[f"{p}_std"], (p, mine[p], stage[p], stage[f"{p}_std"])
    # nothing of this moved latest:identify
    assert s.resolve("latest:identify") == rig_record["idn"]


def test_the_workbench_samples_parquet_with_its_ns_time_column(rig_record):
    """The acquisition's own table: t_ns (integer ns, the unit the table stores) as --time."""
    store = rig_record["store"]
    vid = _ok(_wb(store, "identify", "--import", str(rig_record["samples"]), "--input", "duty",
                  "--output", "force_n", "--time", "t_ns"))
    s = _store(store)
    v = s.load(vid)
    rec = v.manifest["record"]
    assert rec["time_source"] == "column t_ns" and rec["aligned"] == "rig convention"
    assert rec["ts_s"] == s.load(rig_record["acq"]).manifest["ts_s"]
    mine = v.tables["models"].set_index("structure").loc["P2"]
    stage = s.load(rig_record["idn"]).tables["models"].iloc[0]
    for p in ("k", "t1_s", "t2_s"):
        assert abs(mine[p] - stage[p]) < 0.01 * stage[f"{p}_std"], p


@pytest.mark.slow
def test_an_imported_model_designed_end_to_end(rig_record, tmp_path):
    """identify --import ... --family-confidence 0.95 is an identify version with the family.json
    the identify stage writes; `workbench design` on it (the fastest structure, pi_lead) works."""
    store = tmp_path / "store"
    t0 = time.perf_counter()
    out = _wb(store, "identify", "--import", str(rig_record["mcap"]), "--input", "/rig/command/duty",
              "--output", "/rig/load_cell/force", "--family-confidence", "0.95", "--json")
    t_identify = time.perf_counter() - t0
    assert out.returncode == 0, out.stderr
    idn = json.loads(out.stdout)[0]
    assert idn["stage"] == "identify" and idn["id"].startswith("idn-")
    s = _store(store)
    assert s.resolve("latest:identify") == idn["id"]
    v = s.load(idn["id"])
    fam = v.json["family"]
    assert fam["schema"] == "workbench.ident.family/1" and fam["confidence"] == 0.95
    p2 = ProcessModel.from_dict(fam["members"][0]["model"])
    z = stats.norm.ppf(0.975)
    for p in ("k", "t1_s", "t2_s"):  # the box is the estimate -/+ z robust std
        sd = p2.std_robust[p]
        assert fam["envelope"][p] == pytest.approx([p2.params[p] - z * sd, p2.params[p] + z * sd], rel=1e-12)
    assert fam["meta"]["source"] == "import"
    t0 = time.perf_counter()
    out = _wb(store, "design", idn["id"], "--structure", "pi_lead", "--json", timeout=1800)
    t_design = time.perf_counter() - t0
    assert out.returncode == 0, out.stderr
    dsg = json.loads(out.stdout)[0]
    assert dsg["stage"] == "design" and dsg["status"] == "complete"
    d = s.load(dsg["id"])
    assert d.info["inputs"] == [idn["id"]]
    assert d.manifest["family"]["envelope"] == fam["envelope"]
    assert "G" in d.json["controller"]
    # one experiment's box is narrow: the designed G and F hold every spec over it, and `design
    # check` with this family and that controller says so (exit 0)
    assert d.json["check"]["passed"] and d.manifest["failed_specs"] == []
    out = _wb(store, "design", "check", "--family", idn["id"], "--controller", dsg["id"], "--n-omega", "500",
              "--json")
    assert out.returncode == 0, out.stderr
    assert json.loads(out.stdout)["passed"] is True
    # the lineage report shows the import's compare/resid figure in its identification section
    out = _wb(store, "report", dsg["id"], "--out", str(tmp_path / "rep"))
    assert out.returncode == 0, out.stderr
    html = next((tmp_path / "rep").glob("*.html")).read_text()
    assert f"fig-compare-{idn['id']}" in html
    print(f"\nimported-model end to end: identify --import {t_identify:.1f} s, design {t_design:.1f} s")


# -- parquet and MCAP files written here ----------------------------------------------------------

def _synthetic(prbs, ref_sim, n_bits=7, bit=4, periods=3, k=2.0, t1=0.05, t2=0.4, ts=0.01, noise=0.01):
    u = prbs(n_bits, bit, periods)
    y = ref_sim(k, t1, t2, u, ts) + np.random.default_rng(1).normal(0, noise, u.size)
    return u, y, ts


def test_parquet_written_by_pyarrow_with_a_time_column_in_seconds(tmp_path, prbs, ref_sim):
    u, y, ts = _synthetic(prbs, ref_sim)
    t = 3.0 + np.arange(u.size) * ts  # the record's clock starts anywhere
    path = tmp_path / "log.parquet"
    pq.write_table(pa.table({"time": t, "valve": u, "flow": y}), path)
    vid = _ok(_wb(tmp_path / "store", "identify", "--import", str(path), "--input", "valve", "--output", "flow",
                  "--time", "time", "--estimate", "0:1000", "--validate", "1000:"))
    v = _store(tmp_path / "store").load(vid)
    assert v.manifest["record"]["ts_s"] == ts and v.manifest["record"]["aligned"] == ""
    m = v.tables["models"].set_index("structure").loc["P2"]
    for p, true in (("k", 2.0), ("t1_s", 0.05), ("t2_s", 0.4)):
        assert abs(m[p] - true) < 4 * m[f"{p}_std"], (p, m[p], true, m[f"{p}_std"])
    assert v.manifest["estimate"] == [0, 1000] and v.manifest["validate"] == [1000, u.size]


def test_mcap_written_by_the_workbench_recorder_by_channel_and_field(tmp_path, prbs, ref_sim):
    """Two channels of another logger (the input one of two fields), paired on their log times."""
    u, y, ts = _synthetic(prbs, ref_sim)
    t_ns = 1_700_000_000_000_000_000 + np.arange(u.size, dtype=np.int64) * 10_000_000
    path = tmp_path / "log.mcap"
    with McapRecorder(path, session={"logger": "test"}) as rec:
        rec.write_columns("/plant/valve", t_ns, {"cmd": u, "temp_c": np.full(u.size, 20.0)},
                          message_type="test_msgs/msg/Valve")
        rec.write_columns("/plant/flow", t_ns, {"q": y}, message_type="test_msgs/msg/Flow")
    store = tmp_path / "store"
    vid = _ok(_wb(store, "identify", "--import", str(path), "--input", "/plant/valve.cmd", "--output",
                  "/plant/flow", "--estimate", "0s:10s", "--validate", "10s:"))
    v = _store(store).load(vid)
    assert v.manifest["record"]["ts_s"] == ts and v.manifest["record"]["aligned"] == ""
    assert v.manifest["estimate"] == [0, 1000]  # 10 s at 10 ms
    m = v.tables["models"].set_index("structure").loc["P2"]
    for p, true in (("k", 2.0), ("t1_s", 0.05), ("t2_s", 0.4)):
        assert abs(m[p] - true) < 4 * m[f"{p}_std"], (p, m[p], true, m[f"{p}_std"])
    # a channel of two fields names the one it means
    _refused(_wb(store, "identify", "--import", str(path), "--input", "/plant/valve", "--output", "/plant/flow"),
             "/plant/valve", "cmd, temp_c")


def test_a_jittery_time_column_is_resampled_only_on_request(tmp_path, prbs, ref_sim):
    u, y, ts = _synthetic(prbs, ref_sim)
    t = np.arange(u.size) * ts + np.random.default_rng(2).uniform(-0.2, 0.2, u.size) * ts
    t[0] = 0.0
    path = tmp_path / "jitter.csv"
    pd.DataFrame({"t": t, "u": u, "y": y}).to_csv(path, index=False)
    store = tmp_path / "store"
    line = _refused(_wb(store, "identify", "--import", str(path), "--input", "u", "--output", "y", "--time", "t"),
                    "not uniform", "jitter", "--resample")
    jitter = float(np.max(np.abs(np.diff(t) - np.median(np.diff(t)))))
    assert f"jitter {jitter:.3g} s" in line
    vid = _ok(_wb(store, "identify", "--import", str(path), "--input", "u", "--output", "y", "--time", "t",
                  "--ts-s", str(ts), "--resample"))
    rec = _store(store).load(vid).manifest["record"]
    assert rec["resampled"] and rec["ts_s"] == ts and rec["jitter_s"] == pytest.approx(
        float(np.max(np.abs(np.diff(t) - ts))), rel=1e-12)


# -- the dryer record: a split fit with compare and resid -----------------------------------------

def test_split_fit_on_the_dryer_record(tmp_path, realdata_dir):
    dryer = realdata_dir / "dryer.dat"
    raw = np.loadtxt(dryer)
    store = tmp_path / "store"
    vid = _ok(_wb(store, "identify", "--import", str(dryer), "--ts-s", "0.08", "--input", "0", "--output", "1",
                  "--structure", "P2D", "--estimate", "0:500", "--validate", "500:"))
    v = _store(store).load(vid)
    assert v.info["stage"] == "identify_import"
    val, cmp_df, resid = v.tables["validation"].iloc[0], v.tables["compare"], v.tables["resid"]
    assert (val["estimate"], val["validate"], val["compared_on"]) == ("0:500", f"500:{raw.shape[0]}", "validation")
    # the compare table is the validation part of the record (detrended by the estimation means)
    np.testing.assert_array_equal(cmp_df["sample"], np.arange(500, raw.shape[0]))
    np.testing.assert_allclose(cmp_df["y"], raw[500:, 1] - raw[:500, 1].mean(), rtol=0, atol=1e-12)
    np.testing.assert_allclose(cmp_df["u"], raw[500:, 0] - raw[:500, 0].mean(), rtol=0, atol=1e-12)
    fit = float(val["validation_fit_percent"])
    assert fit == pytest.approx(_nrmse_fit(cmp_df["y"].to_numpy(), cmp_df["y_simulated"].to_numpy()), abs=1e-9)
    assert v.manifest["compare_fit_percent"] == fit
    models = v.tables["models"].set_index("structure")
    assert models.loc["P2D", "validation_fit_percent"] == fit
    # a simulation, not a one-step prediction: the model with the initial state and offset
    # re-estimated on the validation data reproduces the stored output...
    model = ProcessModel.from_dict(v.json["model"])
    again, y_hat = model.compare(cmp_df["u"].to_numpy(), cmp_df["y"].to_numpy())
    np.testing.assert_allclose(y_hat, cmp_df["y_simulated"], rtol=0, atol=1e-9)
    # ...and is the plant's zero-state response to the validation input plus a free response:
    # a free response dies out, so after ten slow time constants the two differ by an offset only
    forced = model.simulate(cmp_df["u"].to_numpy(), x0="zero", offset=False)
    settle = int(10 * (model.t1_s + model.t2_s) / 0.08)
    assert settle < 250
    diff = cmp_df["y_simulated"].to_numpy()[settle:] - forced[settle:]
    assert np.ptp(diff) < 1e-3 * np.ptp(forced)
    # the dryer is a good P2D: high but not perfect, and the delay structure beats P2 on validation
    assert 85.0 < fit < 99.0
    assert models.loc["P2D", "validation_fit_percent"] > models.loc["P2", "validation_fit_percent"]
    # resid: the stored correlations and bands are those of the stored residual
    test = residual_test(cmp_df["residual"].to_numpy(), cmp_df["u"].to_numpy(), max_lag=25)
    auto = resid[resid["test"] == "autocorrelation"]
    xc = resid[resid["test"] == "input cross-correlation"]
    np.testing.assert_allclose(auto["value"], test.autocorr, atol=1e-12)
    np.testing.assert_allclose(xc["value"], test.xcorr, atol=1e-12)
    assert auto["band"].iloc[0] == pytest.approx(2.58 / np.sqrt(len(cmp_df)))
    assert int(val["resid_auto_n_outside"]) == int((np.abs(auto["value"]) > auto["band"]).sum())
    assert "fig_compare.png" in v.files and v.files["fig_compare.png"].read_bytes()[:4] == b"\x89PNG"


# -- refusals: one line, exit 1 -------------------------------------------------------------------

@pytest.fixture
def small_record(tmp_path, prbs, ref_sim):
    u, y, ts = _synthetic(prbs, ref_sim, n_bits=6, periods=2)
    path = tmp_path / "r.csv"
    pd.DataFrame({"t": np.arange(u.size) * ts, "u": u, "y": y}).to_csv(path, index=False)
    return path, u.size


def test_refusals(tmp_path, small_record, rig_record):
    path, n = small_record
    store = tmp_path / "store"
    base = ("identify", "--import", str(path), "--input", "u", "--output", "y", "--time", "t")
    # a non-uniform time column: one sample 30 % late
    bad = tmp_path / "late.csv"
    df = pd.read_csv(path)
    df.loc[100:, "t"] += 0.003
    df.to_csv(bad, index=False)
    _refused(_wb(store, "identify", "--import", str(bad), "--input", "u", "--output", "y", "--time", "t"),
             "not uniform", "jitter 0.003 s", "30 %")
    _refused(_wb(store, *base, "--estimate", "0-500"), "--estimate", "START:STOP")
    _refused(_wb(store, *base, "--estimate", "0:100", "--validate", "100:ab"), "--validate", "START:STOP")
    _refused(_wb(store, *base, "--estimate", f"0:{n + 1}"), "out of range", f"{n} samples")
    _refused(_wb(store, *base, "--estimate", "0:100", "--validate", "1000s:"), "out of range")
    _refused(_wb(store, *base, "--estimate", "300:200"), "empty")
    _refused(_wb(store, "identify", "--import", str(rig_record["mcap"]), "--input", "/rig/motor/duty",
                 "--output", "/rig/load_cell/force"), "no channel '/rig/motor/duty'", "/rig/command/duty")
    _refused(_wb(store, "identify", "--import", str(rig_record["mcap"]), "--input", "/rig/command/duty:speed",
                 "--output", "/rig/load_cell/force"), "no numeric field 'speed'")
    _refused(_wb(store, *base, "--validate", "100:"), "--validate", "needs --estimate")
    _refused(_wb(store, *base, "--structure", "P2D", "--family-confidence", "0.95"), "needs --structure P2")
    _refused(_wb(store, *base, "--family-confidence", "1.5"), "--family-confidence")
    _refused(_wb(store, "identify", "--import", str(rig_record["mcap"]), "--input", "/rig/command/duty",
                 "--output", "/rig/load_cell/force", "--time", "t"), "log times")
    _refused(_wb(store, "identify", rig_record["acq"], "--estimate", "0:100"), "only apply with --import")
    assert not store.exists() or len(_store(store).catalog()) == 0
