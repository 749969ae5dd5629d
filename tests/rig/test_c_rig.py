"""The reference rig side in C (rig/c): built with make, run as a real subprocess on 127.0.0.1.

It must pass the rig contract suite unchanged (the tests of tests/rig/test_contract.py run here
against it), serve ``workbench acquire --rig tcp://...``, let the P2 it simulates be identified
within 1 % in K and T2, and enforce the rig side's safety: limits, watchdog and ramp, busy, strict
frames.
"""

from __future__ import annotations

import os
import shutil
import socket
import struct
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

from workbench.rig.base import RigError, SafetyAbort
from workbench.rig.loop import run_open_loop
from workbench.rig.net import PROTOCOL_NAME, PROTOCOL_VERSION, FrameStream, NetworkRig, parse_url

from .test_contract import (  # noqa: F401 - collected here against the C rig
    test_close_is_idempotent_and_final,
    test_duty_is_held_over_the_period,
    test_force_follows_the_duty,
    test_is_a_rig_with_id_and_period,
    test_open_loop_behind_supervisor_equals_stepping,
    test_run_open_loop_equals_stepping,
    test_same_seed_same_samples,
    test_sample_zero_carries_the_equilibrium_duty,
    test_samples_carry_every_channel_finite,
    test_start_gives_sample_zero_at_the_preload,
    test_step_increments_k_and_t_by_ts,
)
from .test_net_access import BAD_FRAMES

SOURCE = Path(__file__).resolve().parents[2] / "rig" / "c"
K, T1, T2 = 11310.0, 0.13, 6.8

pytestmark = pytest.mark.skipif(shutil.which("cc") is None or shutil.which("make") is None,
                                reason="needs a C compiler and make")


@pytest.fixture(scope="module")
def binary(tmp_path_factory) -> Path:
    build = tmp_path_factory.mktemp("c_rig")
    for f in SOURCE.iterdir():
        if f.suffix in (".c", ".h") or f.name == "Makefile":
            shutil.copy(f, build / f.name)
    out = subprocess.run(["make", "-C", str(build)], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stdout + out.stderr
    assert "warning" not in out.stderr.lower(), out.stderr
    return build / "workbench-rig"


class CRig:
    """The C rig side as a subprocess; ``url`` once it listens."""

    def __init__(self, binary: Path, *args: str) -> None:
        self.proc = subprocess.Popen([str(binary), "--port", "0", *args], stdout=subprocess.PIPE,
                                     stderr=subprocess.PIPE, text=True)
        assert self.proc.stdout is not None
        self.url = self.proc.stdout.readline().strip()
        assert self.url.startswith("tcp://127.0.0.1:"), self.url

    def stop(self) -> str:
        self.proc.terminate()
        try:
            _, err = self.proc.communicate(timeout=10)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            _, err = self.proc.communicate()
        return err


@pytest.fixture(scope="module")
def c_server(binary):
    srv = CRig(binary)
    yield srv
    srv.stop()


@pytest.fixture
def make_rig(c_server):
    opened: list[NetworkRig] = []

    def make(seed: int = 1) -> NetworkRig:
        rig = NetworkRig(c_server.url, setup={"seed": seed, "stiffness_n_per_m": 50e3}, timeout_s=20.0)
        opened.append(rig)
        return rig

    yield make
    for rig in opened:
        rig.close()


# --- the workbench against the C rig -------------------------------------------------------------

def test_acquire_against_the_c_rig_identifies_its_p2(c_server, tmp_path):
    from typer.testing import CliRunner

    from workbench.datasets import Store
    from workbench.ident import fit_p2
    from workbench.pipelines.cli import app

    res = CliRunner(env={"COLUMNS": "250"}).invoke(
        app, ["--store", str(tmp_path), "-q", "acquire", "-k", "50000", "--rig", c_server.url])
    assert res.exit_code == 0, res.output
    v = Store(tmp_path).load(res.stdout.split()[0])
    assert v.manifest["rig_id"].startswith("c-p2-") and v.manifest["outcome"]["status"] == "complete"
    samples = v.tables["samples"]
    assert len(samples) == 255 * 30 * 3 + 1
    model = fit_p2(samples["duty"].to_numpy()[1:], samples["force_n"].to_numpy()[:-1], 0.01)
    slow = max(model.t1_s, model.t2_s)
    fast = min(model.t1_s, model.t2_s)
    assert abs(model.k / K - 1) < 0.01, model
    assert abs(slow / T2 - 1) < 0.01, model
    assert abs(fast / T1 - 1) < 0.1, model


# --- the rig side's safety in C --------------------------------------------------------------------

def test_c_rig_limits_stop_and_ramp(binary):
    srv = CRig(binary, "--force-max-n", "5500")
    try:
        rig = NetworkRig(srv.url, setup={"seed": 2})
        assert rig.server_limits["force_max_n"] == 5500.0
        rec = run_open_loop(rig, np.full(400, 1.0), preload_n=5000.0, supervisor_limits={})
        with pytest.raises(SafetyAbort):
            rig.step(0.5)
        rig.close()
    finally:
        log = srv.stop()
    assert rec.aborted == "force_limit" and rec["force_n"].max() <= 5500.0 + 1e-9
    assert "safety stop" in log and "safe state (duty 0)" in log


def test_c_rig_client_limits_only_tighten(binary):
    srv = CRig(binary, "--force-max-n", "8000")
    try:
        with NetworkRig(srv.url, limits={"force_max_n": 1e9}) as loose:
            assert loose.server_limits["force_max_n"] == 8000.0
        with NetworkRig(srv.url, limits={"force_max_n": 5200.0}) as tight:
            assert tight.server_limits["force_max_n"] == 5200.0
    finally:
        srv.stop()


def test_c_rig_realtime_watchdog_ramps_to_zero_within_015_s(binary):
    srv = CRig(binary, "--pace", "realtime")
    try:
        host, port = parse_url(srv.url)
        with socket.create_connection((host, port), timeout=5) as sock:
            stream = FrameStream(sock)
            stream.send({"type": "hello", "protocol": PROTOCOL_NAME, "version": PROTOCOL_VERSION})
            welcome = stream.recv(5.0)
            assert welcome["pace"] == "realtime" and welcome["watchdog_s"] == 0.05
            stream.send({"type": "start", "preload_n": 5000.0})
            s0 = stream.recv(5.0)
            stream.send({"type": "command", "k": 0, "duty": 1.0})
            frames = []
            while (msg := stream.recv(0.5)) is not None:
                frames.append(msg)
            stream.send({"type": "close"})
            assert stream.recv(5.0)["type"] == "bye"
    finally:
        srv.stop()
    stops = [f for f in frames if f["type"] == "safety_stop"]
    assert [s["reason"] for s in stops] == ["watchdog"]
    samples = [f for f in frames if f["type"] == "sample"]
    assert samples[0]["duty"] == 1.0
    zero = next(s for s in samples if s.get("safe") and s["duty"] == 0.0)
    assert zero["t_s"] - s0["t_s"] <= 0.15 + 1e-9
    assert max(abs(np.diff([s["duty"] for s in samples]))) <= 0.1 + 1e-9


def test_c_rig_second_controller_is_busy_and_idle_handshake_times_out(binary):
    srv = CRig(binary, "--handshake-timeout-s", "0.3")
    try:
        with socket.create_connection(parse_url(srv.url), timeout=5) as idle:
            reply = FrameStream(idle).recv(5.0)
            assert reply["type"] == "error" and reply["reason"] == "timeout"
        first = NetworkRig(srv.url)
        first.start(5000.0)
        t0 = time.monotonic()
        with pytest.raises(RigError) as info:
            NetworkRig(srv.url, timeout_s=5.0)
        assert info.value.reason == "busy" and time.monotonic() - t0 < 2.0
        first.step(0.5)
        first.close()
    finally:
        srv.stop()


def test_c_rig_old_version_and_malformed_frames(binary):
    srv = CRig(binary)
    try:
        host, port = parse_url(srv.url)
        with socket.create_connection((host, port), timeout=5) as sock:
            stream = FrameStream(sock)
            stream.send({"type": "hello", "protocol": PROTOCOL_NAME, "version": 1})
            reply = stream.recv(5.0)
        assert reply["reason"] == "version_mismatch"
        for name, payload in BAD_FRAMES.items():
            with socket.create_connection((host, port), timeout=5) as sock:
                stream = FrameStream(sock)
                stream.send({"type": "hello", "protocol": PROTOCOL_NAME, "version": PROTOCOL_VERSION})
                assert stream.recv(5.0)["type"] == "welcome"
                sock.sendall(struct.pack(">I", len(payload)) + payload)
                reply = stream.recv(5.0)
            assert reply["type"] == "error" and reply["reason"] == "bad_frame", (name, reply)
        with NetworkRig(srv.url) as rig:  # still serving
            rig.start(5000.0)
            assert rig.step(0.5).k == 1
    finally:
        srv.stop()


def test_c_sources_use_only_libc_and_libm():
    includes = set()
    for f in SOURCE.glob("*.[ch]"):
        includes |= {line.split()[1] for line in f.read_text().splitlines() if line.startswith("#include")}
    local = {'"json.h"', '"plant.h"'}
    posix = {"<arpa/inet.h>", "<errno.h>", "<math.h>", "<netinet/in.h>", "<netinet/tcp.h>", "<poll.h>",
             "<signal.h>", "<stdarg.h>", "<stdio.h>", "<stdlib.h>", "<string.h>", "<sys/socket.h>", "<time.h>",
             "<unistd.h>", "<stddef.h>", "<stdint.h>"}
    assert includes <= local | posix, includes - local - posix
    assert os.path.exists(SOURCE / "README.md")
