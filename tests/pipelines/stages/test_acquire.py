"""The acquire stage through the CLI: simulation, TCP rig, replay, faults, cache hits."""

from __future__ import annotations

import os

import numpy as np
import pytest
from typer.testing import CliRunner

from workbench.datasets import Store
from workbench.pipelines.cli.app import app
from workbench.rig import RigParams, SimulatedRig
from workbench.rig.net import ServerThread

SHORT = ["--prbs-bits", "5", "--prbs-periods", "2"]


@pytest.fixture()
def runner():
    return CliRunner(env={"COLUMNS": "250"})


def _acquire(runner, store, *args):
    return runner.invoke(app, ["--store", str(store), "-q", "acquire", *SHORT, *args])


def test_acquire_sim_then_cache_hit(runner, tmp_path):
    res = _acquire(runner, tmp_path, "-k", "50000")
    assert res.exit_code == 0, res.output
    vid = res.stdout.split()[0]
    again = _acquire(runner, tmp_path, "-k", "50000")
    assert again.exit_code == 0 and again.stdout.split()[0] == vid and "cached" in again.stdout
    store = Store(tmp_path)
    v = store.load(vid)
    samples = v.tables["samples"]
    n_expected = (2**5 - 1) * 2 * 30 + 1  # bits * periods * samples per bit, plus sample 0
    assert len(samples) == n_expected
    assert samples["t_ns"].dtype == np.int64 and (np.diff(samples["t_ns"]) == 10_000_000).all()
    assert samples.attrs["units"]["force_n"] == "N"
    rec = v.recordings["recording"]
    assert len(rec["/rig/load_cell/force"]) == n_expected
    # the recording and the table hold the same force samples
    assert np.array_equal(rec["/rig/load_cell/force"]["force_n"].to_numpy(), samples["force_n"].to_numpy())
    assert v.manifest["n_late"] == 0 and v.manifest["n_missing"] == 0


def test_acquire_over_tcp_matches_in_process(runner, tmp_path):
    def factory(setup):
        params = RigParams(stiffness_n_per_m=float(setup.get("stiffness_n_per_m", 50e3)))
        return SimulatedRig(params, seed=int(setup.get("seed", 0)), noise=bool(setup.get("noise", True)))

    with ServerThread(factory) as server:
        res = _acquire(runner, tmp_path, "-k", "30000", "--rig", server.url)
    assert res.exit_code == 0, res.output
    tcp_id = res.stdout.split()[0]
    local = _acquire(runner, tmp_path, "-k", "30000")
    store = Store(tmp_path)
    a = store.load(tcp_id).tables["samples"]["force_n"].to_numpy()
    b = store.load(local.stdout.split()[0]).tables["samples"]["force_n"].to_numpy()
    assert np.array_equal(a, b), "the TCP rig must deliver exactly the in-process samples"


def test_replay_of_a_recording_reproduces_it(runner, tmp_path):
    res = _acquire(runner, tmp_path, "-k", "75000")
    vid = res.stdout.split()[0]
    store = Store(tmp_path)
    path = store.artefact_path(vid, "recording.mcap")
    rep = _acquire(runner, tmp_path, "-k", "75000", "--rig", f"replay:{path}")
    assert rep.exit_code == 0, rep.output
    a = store.load(vid).tables["samples"]["force_n"].to_numpy()
    b = store.load(rep.stdout.split()[0]).tables["samples"]["force_n"].to_numpy()
    assert np.array_equal(a, b)
    # replaying with another excitation is refused: the recorded commands differ
    bad = _acquire(runner, tmp_path, "-k", "75000", "--rig", f"replay:{path}", "--prbs-offset", "0.3")
    assert bad.exit_code != 0


class _DyingRig(SimulatedRig):
    """A rig whose controller 'crashes' after 200 periods (the server then drops the client)."""

    def step(self, duty):
        if self.k >= 200:
            raise OSError("rig controller lost power")
        return super().step(duty)


def test_disconnect_mid_experiment_keeps_samples_as_incomplete(runner, tmp_path):
    with ServerThread(lambda setup: _DyingRig(RigParams(), seed=0)) as server:
        res = _acquire(runner, tmp_path, "-k", "50000", "--rig", server.url)
    assert res.exit_code == 4, res.output
    store = Store(tmp_path)
    cat = store.catalog()
    (row,) = cat.itertuples()
    assert row.status == "incomplete"
    v = store.load(row.id)
    assert 150 <= len(v.tables["samples"]) <= 201
    assert v.manifest["outcome"]["status"] == "incomplete"


def test_port_in_use_is_a_clear_error(tmp_path):
    import socket
    import subprocess
    import sys

    sock = socket.socket()
    sock.bind(("127.0.0.1", 0))
    sock.listen(1)
    port = sock.getsockname()[1]
    try:
        out = subprocess.run([sys.executable, "-m", "workbench.pipelines", "rig", "serve", "--port", str(port)],
                             capture_output=True, text=True, timeout=120, env={**os.environ, "COLUMNS": "250"})
    finally:
        sock.close()
    assert out.returncode == 1
    assert "in use" in out.stderr and "Traceback" not in out.stderr


def test_bad_options_are_named(runner, tmp_path):
    res = runner.invoke(app, ["--store", str(tmp_path), "acquire", "--prbs-amplitude", "1.5"])
    assert res.exit_code == 1 and "amplitude = 1.5 is out of range" in res.output
    res = runner.invoke(app, ["--store", str(tmp_path), "acquire", "-k", "-5"])
    assert res.exit_code == 1 and "stiffnesses_n_per_m = -5.0 is out of range" in res.output
    res = runner.invoke(app, ["--store", str(tmp_path), "acquire", "--rig", "serial:/dev/ttyS0"])
    assert res.exit_code == 1 and "unknown rig" in res.output
