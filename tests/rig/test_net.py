"""The TCP rig: protocol, server robustness, client errors, real-time counting."""

from __future__ import annotations

import logging
import math
import socket
import struct
import threading
import time

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from workbench.rig.base import CHANNEL_UNITS, RigError, RigParamError, Sample
from workbench.rig.linear import LinearRig
from workbench.rig.loop import run_closed_loop, run_open_loop
from workbench.rig.net import (
    MAX_FRAME_BYTES,
    PROTOCOL_NAME,
    PROTOCOL_VERSION,
    FrameStream,
    NetworkRig,
    ServerThread,
    SetupRefused,
    decode_payload,
    encode_frame,
    parse_url,
    sample_from_message,
    sample_message,
    serve,
)

PRELOAD = 5000.0
K, T1, T2 = 11310.0, 0.13, 6.8


class TrackingFactory:
    """Builds LinearRigs from a setup, remembers them (to check the server closes them)."""

    def __init__(self) -> None:
        self.rigs: list[LinearRig] = []

    def __call__(self, setup: dict) -> LinearRig:
        unknown = set(setup) - {"seed", "stiffness_n_per_m"}
        if unknown:
            raise SetupRefused(f"unknown setup keys {sorted(unknown)}")
        rig = LinearRig(K, T1, T2, seed=int(setup.get("seed", 0)), stiffness_n_per_m=setup.get("stiffness_n_per_m"))
        self.rigs.append(rig)
        return rig


@pytest.fixture
def server():
    factory = TrackingFactory()
    with ServerThread(factory, idle_timeout_s=5.0) as srv:
        srv.factory = factory
        yield srv


def _raw_client(srv) -> tuple[socket.socket, FrameStream]:
    sock = socket.create_connection((srv.host, srv.port), timeout=5)
    return sock, FrameStream(sock)


def _hello(stream: FrameStream, **kw) -> dict:
    stream.send({"type": "hello", "protocol": PROTOCOL_NAME, "version": PROTOCOL_VERSION, **kw})
    return stream.recv(5.0)


def _serves_a_new_client(srv) -> None:
    with NetworkRig(srv.url, timeout_s=5.0) as rig:
        rig.start(PRELOAD)
        assert rig.step(0.5).k == 1


# --- framing and URLs -------------------------------------------------------------------------

def test_frame_roundtrip_and_nan_as_null():
    s = Sample(k=7, t_s=0.07, duty=0.5, force_n=math.nan, pressure_a_pa=1.0, pressure_b_pa=2.0, current_a=3.0,
               speed_rad_s=4.0, position_m=0.1, supply_power_w=math.inf)
    frame = encode_frame(sample_message(s, held=True))
    (length,) = struct.unpack(">I", frame[:4])
    assert length == len(frame) - 4
    msg = decode_payload(frame[4:])
    assert msg["force_n"] is None and msg["held"] is True
    back = sample_from_message(msg)
    assert math.isnan(back.force_n) and math.isnan(back.supply_power_w) and back.duty == 0.5 and back.k == 7


@settings(derandomize=True, deadline=None, max_examples=200)
@given(k=st.integers(0, 2**53), held=st.booleans(),
       values=st.lists(st.floats(allow_nan=False, allow_infinity=False), min_size=9, max_size=9))
def test_sample_frames_roundtrip_bit_exactly(k, held, values):
    s = Sample(k, *values)
    msg = decode_payload(encode_frame(sample_message(s, held=held))[4:])
    assert msg["held"] is held
    back = sample_from_message(msg)
    assert back == s
    assert [math.copysign(1.0, v) for v in back.as_dict().values()][1:] == [math.copysign(1.0, v) for v in values]


def test_encode_refuses_an_oversized_frame():
    with pytest.raises(RigError) as info:
        encode_frame({"type": "x", "blob": "a" * MAX_FRAME_BYTES})
    assert info.value.reason == "oversized_frame"


@pytest.mark.parametrize("payload", [b"\xff\xfe", b"not json", b"[1, 2]", b'{"no_type": 1}'])
def test_decode_rejects_garbage(payload):
    with pytest.raises(RigError) as info:
        decode_payload(payload)
    assert info.value.reason == "bad_frame"


def test_parse_url():
    assert parse_url("tcp://127.0.0.1:5555") == ("127.0.0.1", 5555)
    assert parse_url("rig.lab", 7000) == ("rig.lab", 7000)
    for bad in ("http://h:1", "tcp://h", "tcp://h:99999"):
        with pytest.raises(RigParamError):
            parse_url(bad)
    with pytest.raises(RigParamError):
        parse_url("h")


# --- handshake ----------------------------------------------------------------------------------

def test_handshake_and_setup(server):
    with NetworkRig(server.url, setup={"seed": 2, "stiffness_n_per_m": 30e3}) as rig:
        assert rig.ts_s == 0.01 and rig.rig_id.startswith("linear-")
        assert rig.channels == CHANNEL_UNITS and rig.pace == "lockstep" and not rig.paced
        s0 = rig.start(PRELOAD)
        assert rig.equilibrium_duty == pytest.approx(PRELOAD / K)
        assert s0.position_m == pytest.approx(PRELOAD / 30e3)
    assert server.factory.rigs[-1].stiffness_n_per_m == 30e3 and server.factory.rigs[-1].seed == 2
    assert rig.server_stats == {"n_commands": 0, "n_commands_missing": 0, "n_commands_late": 0}


def test_refused_setup_is_a_clear_error(server):
    with pytest.raises(RigError) as info:
        NetworkRig(server.url, setup={"stifness": 1})
    assert info.value.reason == "setup_refused" and "stifness" in str(info.value)
    _serves_a_new_client(server)


def test_version_mismatch_is_refused(server):
    sock, stream = _raw_client(server)
    with sock:
        stream.send({"type": "hello", "protocol": PROTOCOL_NAME, "version": 99})
        reply = stream.recv(5.0)
    assert reply["type"] == "error" and reply["reason"] == "version_mismatch"
    _serves_a_new_client(server)


def test_connection_refused():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]  # bound, not listening
        with pytest.raises(RigError) as info:
            NetworkRig("127.0.0.1", port, timeout_s=1.0)
    assert info.value.reason == "connection_refused"


def test_port_already_in_use_is_a_clear_error():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen(1)
        port = s.getsockname()[1]
        with pytest.raises(RigError) as info:
            serve(TrackingFactory(), "127.0.0.1", port, max_connections=1)
    assert info.value.reason == "port_in_use" and "already in use" in str(info.value)


# --- server robustness (misbehaving clients) ---------------------------------------------------

def test_server_survives_a_garbage_client(server, caplog):
    caplog.set_level(logging.WARNING, logger="workbench.rig.net")
    sock, stream = _raw_client(server)
    with sock:
        sock.sendall(struct.pack(">I", 9) + b"garbage!!")
        reply = stream.recv(5.0)
    assert reply["type"] == "error" and reply["reason"] == "bad_frame"
    _serves_a_new_client(server)
    assert any("bad_frame" in r.getMessage() for r in caplog.records)


def test_server_survives_an_oversized_frame(server, caplog):
    caplog.set_level(logging.WARNING, logger="workbench.rig.net")
    sock, stream = _raw_client(server)
    with sock:
        sock.sendall(b"GET / HTTP/1.1\r\n\r\n")  # reads as a 1.2 GB length prefix
        reply = stream.recv(5.0)
    assert reply["type"] == "error" and reply["reason"] == "oversized_frame"
    _serves_a_new_client(server)
    assert any("oversized_frame" in r.getMessage() for r in caplog.records)


def test_server_survives_a_client_that_disconnects_mid_experiment(server, caplog):
    caplog.set_level(logging.WARNING, logger="workbench.rig.net")
    rig = NetworkRig(server.url)
    rig.start(PRELOAD)
    for _ in range(5):
        rig.step(0.5)
    rig._stream.sock.close()  # vanish without a close frame
    _serves_a_new_client(server)
    assert any("closed the connection" in r.getMessage() for r in caplog.records)
    assert server.factory.rigs[0]._closed  # the server released the abandoned rig


def test_out_of_sequence_command_is_refused(server):
    sock, stream = _raw_client(server)
    with sock:
        assert _hello(stream)["type"] == "welcome"
        stream.send({"type": "start", "preload_n": PRELOAD})
        assert stream.recv(5.0)["k"] == 0
        stream.send({"type": "command", "k": 4, "duty": 0.5})
        reply = stream.recv(5.0)
    assert reply["type"] == "error" and reply["reason"] == "bad_sequence"
    _serves_a_new_client(server)


def test_stop_event_and_max_connections_end_serve():
    ready = threading.Event()
    port: list[int] = []
    t = threading.Thread(target=serve, args=(TrackingFactory(),), daemon=True,
                         kwargs={"max_connections": 1, "ready_callback": lambda h, p: (port.append(p), ready.set())})
    t.start()
    assert ready.wait(5)
    with NetworkRig("127.0.0.1", port[0]) as rig:
        rig.start(PRELOAD)
    t.join(5)
    assert not t.is_alive()
    srv = ServerThread(TrackingFactory()).start()
    srv.stop()
    assert not srv._thread.is_alive()


# --- client errors (misbehaving servers) -------------------------------------------------------

def _fake_server(script) -> tuple[int, threading.Thread]:
    """A server that handshakes like the real one, then runs ``script(stream)`` and hangs up."""
    listener = socket.create_server(("127.0.0.1", 0))
    port = listener.getsockname()[1]

    def run():
        conn, _ = listener.accept()
        with conn, listener:
            stream = FrameStream(conn)
            stream.recv(5.0)
            stream.send({"type": "welcome", "protocol": PROTOCOL_NAME, "version": PROTOCOL_VERSION,
                         "rig_id": "fake", "ts_s": 0.01, "channels": CHANNEL_UNITS, "pace": "lockstep"})
            try:
                script(stream, conn)
            except RigError:  # the client hung up first
                pass

    t = threading.Thread(target=run, daemon=True)
    t.start()
    return port, t


def _sample(k: int, held: bool = False) -> dict:
    s = Sample(k=k, t_s=0.01 * k, duty=0.5, force_n=PRELOAD + k, pressure_a_pa=0.0, pressure_b_pa=0.0,
               current_a=0.0, speed_rad_s=0.0, position_m=0.0, supply_power_w=0.0)
    return sample_message(s, held=held)


def _serve_samples(n_good: int, then):
    def script(stream, conn):
        stream.recv(5.0)  # start
        stream.send(_sample(0))
        for k in range(1, n_good + 1):
            stream.recv(5.0)
            stream.send(_sample(k))
        stream.recv(5.0)
        then(stream, conn)
    return script


def test_client_gets_a_clear_error_for_garbage():
    port, t = _fake_server(_serve_samples(3, lambda s, c: c.sendall(struct.pack(">I", 5) + b"\x00{[}]")))
    rec = run_open_loop(NetworkRig("127.0.0.1", port), np.full(10, 0.5), preload_n=PRELOAD,
                        supervisor_limits={})
    assert rec.aborted == "bad_frame" and len(rec) == 4
    np.testing.assert_array_equal(rec["k"], np.arange(4))
    assert "garbage" in rec.events[-1]["detail"]


def test_client_gets_a_clear_error_for_an_oversized_frame():
    port, t = _fake_server(_serve_samples(2, lambda s, c: c.sendall(struct.pack(">I", 10**8) + b"x" * 100)))
    rig = NetworkRig("127.0.0.1", port)
    rig.start(PRELOAD)
    rig.step(0.5)
    rig.step(0.5)
    with pytest.raises(RigError) as info:
        rig.step(0.5)
    assert info.value.reason == "oversized_frame" and "maximum" in str(info.value)
    with pytest.raises(RigError):  # unusable afterwards
        rig.step(0.5)
    rig.close()


def test_disconnect_mid_experiment_keeps_the_samples_so_far():
    port, t = _fake_server(_serve_samples(7, lambda s, c: None))
    rec = run_open_loop(NetworkRig("127.0.0.1", port), np.full(20, 0.5), preload_n=PRELOAD,
                        supervisor_limits={"force_max_n": 1e6})
    assert rec.aborted == "connection_lost" and len(rec) == 8
    np.testing.assert_array_equal(rec["force_n"], PRELOAD + np.arange(8))
    assert "closed the connection" in rec.events[-1]["detail"]


def test_missing_and_held_samples_are_counted_not_interpolated():
    def script(stream, conn):
        stream.recv(5.0)
        stream.send(_sample(0))
        stream.recv(5.0)
        stream.send(_sample(1))
        stream.recv(5.0)
        stream.send(_sample(4))  # 2 and 3 never sent
        stream.recv(5.0)
        stream.send(_sample(5, held=True))  # the server held the last duty
        stream.recv(5.0)
        stream.send(_sample(5))  # stale duplicate: dropped
        stream.send(_sample(6))
        stream.recv(5.0)

    port, t = _fake_server(script)
    rec = run_open_loop(NetworkRig("127.0.0.1", port), np.full(4, 0.5), preload_n=PRELOAD, supervisor_limits={})
    assert rec.aborted is None
    np.testing.assert_array_equal(rec["k"], [0, 1, 4, 5, 6])
    np.testing.assert_array_equal(rec["force_n"], PRELOAD + np.array([0, 1, 4, 5, 6]))
    assert rec.n_missing == 2 and rec.n_late == 2


# --- real-time pace ---------------------------------------------------------------------------

class SometimesSlowP:
    """Proportional controller that oversleeps a period every ``every`` steps."""

    ts_s = 0.01

    def __init__(self, every: int) -> None:
        self.every, self.n = every, 0

    def reset(self, r_n, y_n, u0):
        self.u0 = u0

    def step(self, r_n, y_n):
        self.n += 1
        if self.n % self.every == 0:
            time.sleep(0.035)
        return self.u0 + 1e-4 * (r_n - y_n)


def test_realtime_server_holds_and_counts_late_commands():
    with ServerThread(TrackingFactory(), pace="realtime", idle_timeout_s=5.0, watchdog_s=0.5) as srv:
        rig = NetworkRig(srv.url, timeout_s=5.0)
        assert rig.paced
        rec = run_closed_loop(rig, SometimesSlowP(every=10), np.full(40, PRELOAD + 200.0), preload_n=PRELOAD,
                              realtime=True)
        rig.close()
    assert rec.aborted is None
    k = rec["k"]
    assert np.all(np.diff(k) >= 1) and k[0] == 0
    assert rec.n_late >= 3  # at least one held period per stall
    assert rig.server_stats["n_commands_missing"] >= 3
    assert rig.server_stats["n_commands_late"] >= 1
    # never interpolated: every recorded duty is one the controller produced (held or not)
    produced = set(np.round(rec["duty_unsat"][1:], 12)) | {round(PRELOAD / K, 12)}
    assert set(np.round(rec["duty"][1:], 12)) <= produced


def test_realtime_server_holds_the_equilibrium_duty_before_the_first_command():
    with ServerThread(TrackingFactory(), pace="realtime", idle_timeout_s=5.0, watchdog_s=0.5) as srv:
        with NetworkRig(srv.url, timeout_s=5.0) as rig:
            s0 = rig.start(PRELOAD)
            time.sleep(0.035)  # miss the first periods
            s = rig.step(0.9)
    assert s.duty == s0.duty == pytest.approx(PRELOAD / K)
    assert rig.n_late >= 1 and rig.server_stats["n_commands_missing"] >= 1


def test_safety_stop_over_tcp_reaches_the_served_rig(server):
    rig = NetworkRig(server.url, setup={"seed": 1})
    rec = run_open_loop(rig, np.full(400, 1.0), preload_n=PRELOAD, supervisor_limits={"force_max_n": 5500.0})
    rig.close()
    assert rec.aborted == "force_limit" and rec["duty"][-1] == 0.0
    served = server.factory.rigs[-1]
    assert served._last.duty == 0.0 and served._closed  # the duty-0 command reached the rig


def test_silent_server_times_out():
    port, t = _fake_server(lambda stream, conn: time.sleep(1.0))
    rig = NetworkRig("127.0.0.1", port, timeout_s=0.2)
    with pytest.raises(RigError) as info:
        rig.start(PRELOAD)
    assert info.value.reason == "timeout" and "within 0.2 s" in str(info.value)
    rig.close()


def test_server_drops_a_silent_client_and_serves_the_next(caplog):
    caplog.set_level(logging.WARNING, logger="workbench.rig.net")
    with ServerThread(TrackingFactory(), idle_timeout_s=0.3) as srv:
        sock, stream = _raw_client(srv)
        with sock:
            reply = stream.recv(5.0)  # we never said hello
        assert reply["type"] == "error" and reply["reason"] == "timeout"
        _serves_a_new_client(srv)
    assert any("no hello" in r.getMessage() for r in caplog.records)
