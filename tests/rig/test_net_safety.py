"""The rig side is safe whatever the client does: its own supervisor, watchdog, ramp, control slot.

Every server here is real (threads, sockets on 127.0.0.1); what the rig side did is read from
its own recording (the ``recorder`` callback the ``rig serve --record`` command writes to MCAP).
"""

from __future__ import annotations

import logging
import math
import socket
import threading
import time

import numpy as np
import pytest

from workbench.rig.base import RigError, SafetyAbort
from workbench.rig.linear import LinearRig
from workbench.rig.loop import run_open_loop
from workbench.rig.net import (
    PROTOCOL_NAME,
    PROTOCOL_VERSION,
    FrameStream,
    NetworkRig,
    RigObserver,
    ServerThread,
    rig_side_limits,
    tighten,
)
from workbench.rig.params import RigParams
from workbench.rig.safety import SafetyLimits
from workbench.rig.sim import SimulatedRig

PRELOAD = 5000.0
K, T1, T2 = 11310.0, 0.13, 6.8


class ListRecorder:
    """The server's recording, in memory: (topic, t_ns, message) in order."""

    def __init__(self) -> None:
        self.rows: list[tuple[str, int, dict]] = []
        self._lock = threading.Lock()

    def __call__(self, topic, t_ns, message) -> None:
        with self._lock:
            self.rows.append((topic, t_ns, dict(message)))

    def topic(self, name: str) -> list[dict]:
        with self._lock:
            return [m for t, _, m in self.rows if t == name]


def linear_factory(setup):
    return LinearRig(K, T1, T2, seed=int(setup.get("seed", 0)), stiffness_n_per_m=setup.get("stiffness_n_per_m"))


def _raw(srv) -> tuple[socket.socket, FrameStream]:
    sock = socket.create_connection((srv.host, srv.port), timeout=5)
    return sock, FrameStream(sock)


def _hello(stream, **kw) -> dict:
    stream.send({"type": "hello", "protocol": PROTOCOL_NAME, "version": PROTOCOL_VERSION, **kw})
    return stream.recv(5.0)


def _wait_for(predicate, timeout_s: float = 5.0) -> None:
    deadline = time.monotonic() + timeout_s
    while not predicate():
        if time.monotonic() > deadline:
            raise AssertionError("condition not met in time")
        time.sleep(0.01)


# --- fail-safe on silence ------------------------------------------------------------------------

def test_silent_client_after_full_duty_realtime_duty_zero_within_watchdog_plus_ramp():
    """Duty 1.0, then silence: the server's own recording shows duty 0 within 0.05 + 0.1 s."""
    rec = ListRecorder()
    with ServerThread(linear_factory, pace="realtime", recorder=rec, idle_timeout_s=5.0) as srv:
        sock, stream = _raw(srv)
        with sock:
            welcome = _hello(stream)
            assert welcome["watchdog_s"] == 0.05 and welcome["stop_ramp_per_s"] == 10.0
            stream.send({"type": "start", "preload_n": PRELOAD})
            assert stream.recv(5.0)["k"] == 0
            stream.send({"type": "command", "k": 0, "duty": 1.0})
            frames = []
            deadline = time.monotonic() + 3.0
            while time.monotonic() < deadline:
                msg = stream.recv(0.5)
                if msg is None:
                    break
                frames.append(msg)
            stream.send({"type": "close"})
            assert stream.recv(5.0)["type"] == "bye"
    stops = [f for f in frames if f["type"] == "safety_stop"]
    assert [s["reason"] for s in stops] == ["watchdog"]
    samples = rec.topic("/rig_server/sample")
    commands = rec.topic("/rig_server/command")
    assert [c["duty"] for c in commands] == [1.0]
    t_cmd = next(s["t_s"] for s in samples if s["k"] == 0)
    zero = [s for s in samples if s["safe"] and s["duty"] == 0.0]
    assert zero, "the ramp never reached duty 0"
    assert zero[0]["t_s"] - t_cmd <= 0.15 + 1e-9
    duties = [s["duty"] for s in samples if s["k"] >= 1]
    assert duties[0] == 1.0 and max(abs(np.diff(duties))) <= 0.1 + 1e-9  # a ramp, not a jump
    assert all(s["duty"] == 0.0 for s in samples if s["k"] > zero[0]["k"])
    assert [e["kind"] for e in rec.topic("/rig_server/events")] == ["watchdog", "safe_state"]


def test_lockstep_idle_timeout_is_a_safe_stop():
    rec = ListRecorder()
    with ServerThread(linear_factory, recorder=rec, idle_timeout_s=0.3) as srv:
        sock, stream = _raw(srv)
        with sock:
            _hello(stream)
            stream.send({"type": "start", "preload_n": PRELOAD})
            stream.recv(5.0)
            stream.send({"type": "command", "k": 0, "duty": 1.0})
            assert stream.recv(5.0)["duty"] == 1.0
            replies = [stream.recv(5.0), stream.recv(5.0)]
    assert replies[0]["type"] == "safety_stop" and replies[0]["reason"] == "watchdog"
    assert replies[1]["type"] == "error" and replies[1]["reason"] == "timeout"
    duties = [s["duty"] for s in rec.topic("/rig_server/sample")]
    assert duties[-1] == 0.0 and duties[1] == 1.0
    np.testing.assert_allclose(duties[2:], np.round(np.arange(0.9, -0.05, -0.1), 12), atol=1e-12)


def test_a_vanished_client_leaves_the_rig_at_duty_zero():
    rec = ListRecorder()
    factory_rigs: list[LinearRig] = []

    def factory(setup):
        factory_rigs.append(linear_factory(setup))
        return factory_rigs[-1]

    with ServerThread(factory, recorder=rec) as srv:
        rig = NetworkRig(srv.url)
        rig.start(PRELOAD)
        rig.step(0.8)
        rig._stream.sock.close()  # vanish mid-experiment
        _wait_for(lambda: any(e["kind"] == "safe_state" for e in rec.topic("/rig_server/events")))
        with NetworkRig(srv.url, timeout_s=2.0) as again:  # and the next client is served
            again.start(PRELOAD)
    assert [e["kind"] for e in rec.topic("/rig_server/events")][:2] == ["connection_lost", "safe_state"]
    assert factory_rigs[0]._last.duty == 0.0 and factory_rigs[0]._closed


# --- the server's own supervisor -----------------------------------------------------------------

@pytest.mark.parametrize("duty", [1.0, -1.0])
def test_driving_toward_an_end_stop_stops_on_the_server_before_it(duty):
    """Lockstep +/-1 for 6000 periods, no client-side limits: the server stops before the end stop."""
    params = RigParams(stiffness_n_per_m=20e3)
    limits = rig_side_limits(params)
    rec = ListRecorder()
    with ServerThread(lambda setup: SimulatedRig(params, seed=0), recorder=rec, limits=limits) as srv:
        rig = NetworkRig(srv.url)
        result = run_open_loop(rig, np.full(6000, duty), preload_n=1000.0, supervisor_limits={})
        rig.close()
    assert result.aborted == "stroke_limit"
    assert len(result) < 6000
    samples = rec.topic("/rig_server/sample")
    position = np.array([s["position_m"] for s in samples])
    assert position.max() < params.stroke_m and position.min() > 0.0  # never at an end stop
    assert samples[-1]["duty"] == 0.0 and samples[-1]["safe"]
    kinds = [e["kind"] for e in rec.topic("/rig_server/events")]
    assert kinds[:2] == ["stroke_limit", "safe_state"]


def test_client_limits_only_tighten():
    base = SafetyLimits(force_max_n=8000.0, stroke_min_m=0.01, stroke_max_m=0.29)
    t = tighten(base, {"force_max_n": 6000.0, "stroke_max_m": 0.5, "stroke_min_m": 0.0})
    assert t.force_max_n == 6000.0 and t.stroke_max_m == 0.29 and t.stroke_min_m == 0.01
    with ServerThread(linear_factory, limits=SafetyLimits(force_max_n=8000.0)) as srv:
        loose = NetworkRig(srv.url, limits={"force_max_n": 1e9})
        assert loose.server_limits["force_max_n"] == 8000.0
        loose.close()
        rig = NetworkRig(srv.url, limits={"force_max_n": 5500.0})
        assert rig.server_limits["force_max_n"] == 5500.0
        rig.start(PRELOAD)
        with pytest.raises(SafetyAbort) as info:
            for _ in range(400):
                rig.step(1.0)
        assert info.value.reason == "force_limit"
        with pytest.raises(SafetyAbort):  # latched
            rig.step(0.5)
        rig.close()


def test_safety_stop_reaches_observers():
    with ServerThread(linear_factory, limits={"force_max_n": 5500.0}) as srv:
        with RigObserver(srv.url) as obs:
            assert obs.welcome["role"] == "observer"
            rig = NetworkRig(srv.url)
            rec = run_open_loop(rig, np.full(400, 1.0), preload_n=PRELOAD, supervisor_limits={})
            rig.close()
            seen = []
            # read until the stop has come (the observer's stream may lag the controller on a slow
            # machine), then what follows it until the stream is quiet
            deadline = time.monotonic() + 30.0
            while time.monotonic() < deadline and not any(m["type"] == "safety_stop" for m in seen):
                if (msg := obs.recv(0.5)) is not None:
                    seen.append(msg)
            while (msg := obs.recv(0.5)) is not None:
                seen.append(msg)
    assert rec.aborted == "force_limit"
    kinds = [m["type"] for m in seen]
    assert "safety_stop" in kinds and kinds.count("sample") >= len(rec)
    assert [m for m in seen if m["type"] == "sample"][-1]["duty"] == 0.0


# --- one controller, never blocked -----------------------------------------------------------------

def test_a_second_controller_is_busy_at_once():
    with ServerThread(linear_factory) as srv:
        first = NetworkRig(srv.url)
        first.start(PRELOAD)
        t0 = time.monotonic()
        with pytest.raises(RigError) as info:
            NetworkRig(srv.url, timeout_s=5.0)
        assert info.value.reason == "busy" and time.monotonic() - t0 < 2.0
        first.step(0.5)  # the first is undisturbed
        first.close()
        with NetworkRig(srv.url) as second:  # and control is free again after close
            second.start(PRELOAD)


def test_100_idle_connections_do_not_block_a_correct_client():
    with ServerThread(linear_factory) as srv:
        idle = [socket.create_connection((srv.host, srv.port), timeout=5) for _ in range(100)]
        try:
            rig = NetworkRig(srv.url, timeout_s=1.0, setup={"seed": 4})  # a blocked handshake would time out
            rec = run_open_loop(rig, np.full(200, 0.5), preload_n=PRELOAD, supervisor_limits={})
            rig.close()
        finally:
            for s in idle:
                s.close()
    assert rec.aborted is None and len(rec) == 201


def test_idle_connection_gets_a_handshake_timeout(caplog):
    caplog.set_level(logging.WARNING, logger="workbench.rig.net")
    with ServerThread(linear_factory, handshake_timeout_s=0.2) as srv:
        sock, stream = _raw(srv)
        with sock:
            reply = stream.recv(5.0)
    assert reply["type"] == "error" and reply["reason"] == "timeout"
    assert any("no hello within 0.2 s" in r.getMessage() for r in caplog.records)


def test_old_version_client_gets_a_version_error_not_a_hang():
    with ServerThread(linear_factory) as srv:
        sock, stream = _raw(srv)
        with sock:
            stream.send({"type": "hello", "protocol": PROTOCOL_NAME, "version": 1, "setup": {}})
            reply = stream.recv(5.0)
    assert reply["type"] == "error" and reply["reason"] == "version_mismatch"
    assert "version 1" in reply["message"] and f"server {PROTOCOL_VERSION}" in reply["message"]


def test_realtime_supervisor_limits_hold_too():
    with ServerThread(linear_factory, pace="realtime", limits={"force_max_n": 5300.0}, watchdog_s=0.5) as srv:
        rig = NetworkRig(srv.url)
        rec = run_open_loop(rig, np.full(300, 1.0), preload_n=PRELOAD, supervisor_limits={})
        rig.close()
    assert rec.aborted == "force_limit"
    assert math.isfinite(rec["force_n"][-1])
