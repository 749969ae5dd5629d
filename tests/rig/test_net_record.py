"""``workbench rig serve --record FILE.mcap``: the rig side's own recording, from a real subprocess."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time

from workbench.datasets import read_mcap
from workbench.rig.net import PROTOCOL_NAME, PROTOCOL_VERSION, FrameStream, NetworkRig, parse_url


def _start_server(tmp_path, *args: str) -> tuple[subprocess.Popen, str]:
    env = {**os.environ, "COLUMNS": "250", "PYTHONUNBUFFERED": "1"}
    proc = subprocess.Popen([sys.executable, "-m", "workbench.pipelines", "rig", "serve", "--port", "0", *args],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
    assert proc.stdout is not None
    url = proc.stdout.readline().strip()
    assert url.startswith("tcp://"), proc.stderr.read() if proc.stderr else url
    return proc, url


def test_silent_client_recorded_by_the_server_reaches_duty_zero_within_015_s(tmp_path):
    path = tmp_path / "server.mcap"
    proc, url = _start_server(tmp_path, "--pace", "realtime", "--record", str(path), "--max-connections", "1")
    try:
        host, port = parse_url(url)
        sock = socket.create_connection((host, port), timeout=5)
        with sock:
            stream = FrameStream(sock)
            stream.send({"type": "hello", "protocol": PROTOCOL_NAME, "version": PROTOCOL_VERSION,
                         "setup": {"stiffness_n_per_m": 50e3}})
            assert stream.recv(10.0)["type"] == "welcome"
            stream.send({"type": "start", "preload_n": 5000.0})
            assert stream.recv(10.0)["k"] == 0
            stream.send({"type": "command", "k": 0, "duty": 1.0})  # full duty, then silence
            time.sleep(0.5)
            stream.send({"type": "close"})
            while (msg := stream.recv(5.0)) is not None and msg["type"] != "bye":
                pass
        proc.wait(60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, proc.stderr.read() if proc.stderr else ""
    data = read_mcap(path)
    samples = data.channels["/rig_server/sample"].sort_values("k")
    commands = data.channels["/rig_server/command"]
    events = data.channels["/rig_server/events"]
    connections = data.channels["/rig_server/connections"]
    assert commands["duty"].tolist() == [1.0] and commands["k"].tolist() == [0]
    assert events["kind"].tolist()[:2] == ["watchdog", "safe_state"]
    assert {"connected", "closed"} <= set(connections["event"])
    t_cmd = float(samples.loc[samples["k"] == 0, "t_s"].iloc[0])
    zero = samples[(samples["duty"] == 0.0) & samples["safe"]]
    assert len(zero) and float(zero["t_s"].iloc[0]) - t_cmd <= 0.15 + 1e-9
    assert float(samples["duty"].iloc[1]) == 1.0
    after = samples[samples["k"] >= int(zero["k"].iloc[0])]
    assert (after["duty"] == 0.0).all()


def test_served_sim_over_the_cli_is_a_working_rig(tmp_path):
    proc, url = _start_server(tmp_path, "--max-connections", "1")
    try:
        with NetworkRig(url, timeout_s=10.0, setup={"stiffness_n_per_m": 30e3}) as rig:
            s0 = rig.start(5000.0)
            s = rig.step(rig.equilibrium_duty)
            assert s.k == 1 and abs(s0.force_n - 5000.0) < 25.0
            assert rig.server_limits["stroke_max_m"] < 0.3
        proc.wait(60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0
