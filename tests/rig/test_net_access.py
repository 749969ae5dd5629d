"""Access control and strict frames on the rig side: loopback default, HMAC token, bad_frame, fuzz.

Servers bind 127.0.0.1 or ::1 only; the remote opt-in logic is tested with the remote flags
forced on a loopback address, never by binding a non-loopback one.
"""

from __future__ import annotations

import json
import logging
import os
import socket
import struct
import subprocess
import sys

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from workbench.rig.base import RigError, RigParamError
from workbench.rig.linear import LinearRig
from workbench.rig.net import (
    PROTOCOL_NAME,
    PROTOCOL_VERSION,
    TOKEN_ENV,
    FrameStream,
    NetworkRig,
    RigServer,
    ServerConfig,
    ServerThread,
    auth_mac,
    format_url,
    is_loopback,
    load_token,
    serve,
)

PRELOAD = 5000.0
TOKEN = b"correct horse battery staple"


def factory(setup):
    return LinearRig(11310.0, 0.13, 6.8, seed=int(setup.get("seed", 0)))


def _serves_a_correct_client(url: str, **kw) -> None:
    with NetworkRig(url, timeout_s=5.0, **kw) as rig:
        rig.start(PRELOAD)
        assert rig.step(0.5).k == 1


# --- addresses ---------------------------------------------------------------------------------

def test_loopback_and_url_formatting():
    assert is_loopback("127.0.0.1") and is_loopback("::1") and is_loopback("localhost")
    assert not is_loopback("0.0.0.0") and not is_loopback("::") and not is_loopback("rig.lab")
    assert format_url("::1", 7600) == "tcp://[::1]:7600"
    assert format_url("::", 7600) == "tcp://[::]:7600"
    assert format_url("127.0.0.1", 7600) == "tcp://127.0.0.1:7600"


@pytest.mark.parametrize("host", ["0.0.0.0", "::", "192.0.2.1"])
def test_non_loopback_needs_allow_remote_and_a_token(host):
    with pytest.raises(RigParamError) as info:
        RigServer(factory, host, 0)
    assert "allow_remote" in str(info.value)
    with pytest.raises(RigParamError) as info:
        RigServer(factory, host, 0, allow_remote=True)
    assert "token" in str(info.value)


def test_ipv6_loopback_url_is_usable():
    if not socket.has_ipv6:
        pytest.skip("no IPv6")
    try:
        srv = ServerThread(factory, host="::1").start()
    except RigError as exc:
        pytest.skip(f"cannot bind ::1 here: {exc}")
    try:
        assert srv.url.startswith("tcp://[::1]:")
        _serves_a_correct_client(srv.url)
    finally:
        srv.stop()


# --- token ---------------------------------------------------------------------------------------

@pytest.fixture
def remote_server():
    """allow_remote + token forced on 127.0.0.1: the handshake must authenticate."""
    with ServerThread(factory, allow_remote=True, token=TOKEN) as srv:
        yield srv


def test_right_token_is_welcome(remote_server):
    _serves_a_correct_client(remote_server.url, token=TOKEN)
    _serves_a_correct_client(remote_server.url, token=TOKEN.decode())


def test_wrong_token_is_unauthorized_and_logged(remote_server, caplog):
    caplog.set_level(logging.WARNING, logger="workbench.rig.net")
    with pytest.raises(RigError) as info:
        NetworkRig(remote_server.url, token=b"guess")
    assert info.value.reason == "unauthorized"
    assert any("unauthorized" in r.getMessage() for r in caplog.records)
    _serves_a_correct_client(remote_server.url, token=TOKEN)


def test_missing_token_is_unauthorized(remote_server, monkeypatch):
    monkeypatch.delenv(TOKEN_ENV, raising=False)
    with pytest.raises(RigError) as info:
        NetworkRig(remote_server.url)
    assert info.value.reason == "unauthorized"
    sock = socket.create_connection((remote_server.host, remote_server.port), timeout=5)
    with sock:  # a client that skips auth and sends a start is refused, not served
        stream = FrameStream(sock)
        stream.send({"type": "hello", "protocol": PROTOCOL_NAME, "version": PROTOCOL_VERSION})
        challenge = stream.recv(5.0)
        assert challenge["type"] == "challenge" and len(challenge["nonce"]) == 64
        stream.send({"type": "start", "preload_n": PRELOAD})
        reply = stream.recv(5.0)
    assert reply["type"] == "error" and reply["reason"] == "unauthorized"


def test_token_never_crosses_the_wire(remote_server):
    sock = socket.create_connection((remote_server.host, remote_server.port), timeout=5)
    with sock:
        stream = FrameStream(sock)
        stream.send({"type": "hello", "protocol": PROTOCOL_NAME, "version": PROTOCOL_VERSION})
        challenge = stream.recv(5.0)
        assert TOKEN.decode() not in json.dumps(challenge)
        mac = auth_mac(TOKEN, challenge["nonce"])
        assert TOKEN.hex() not in mac and TOKEN.decode() not in mac
        stream.send({"type": "auth", "mac": mac})
        assert stream.recv(5.0)["type"] == "welcome"


def test_token_from_file_and_environment(tmp_path):
    f = tmp_path / "token"
    f.write_text("  s3cret\n")
    assert load_token(f) == b"s3cret"
    assert load_token(None, env={TOKEN_ENV: "abc"}) == b"abc"
    assert load_token(None, env={}) is None
    with pytest.raises(RigParamError):
        load_token(tmp_path / "missing")


def test_token_from_environment_is_used_by_the_client(remote_server, monkeypatch):
    monkeypatch.setenv(TOKEN_ENV, TOKEN.decode())
    _serves_a_correct_client(remote_server.url)


def _serve_cli(*args: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "COLUMNS": "250"}
    env.pop(TOKEN_ENV, None)
    return subprocess.run([sys.executable, "-m", "workbench.pipelines", "rig", "serve", "--port", "0",
                           "--max-connections", "0", *args], capture_output=True, text=True, timeout=120, env=env)


def test_cli_refuses_a_public_host_without_allow_remote():
    out = _serve_cli("--host", "0.0.0.0")
    assert out.returncode == 1 and "--allow-remote" in out.stderr and "Traceback" not in out.stderr
    out = _serve_cli("--host", "0.0.0.0", "--allow-remote")
    assert out.returncode == 1 and "token" in out.stderr and "Traceback" not in out.stderr


def test_cli_prints_a_bracketed_ipv6_url():
    if not socket.has_ipv6:
        pytest.skip("no IPv6")
    out = _serve_cli("--host", "::1")
    if out.returncode != 0 and "bind" in out.stderr:
        pytest.skip(f"cannot bind ::1 here: {out.stderr}")
    assert out.returncode == 0, out.stderr
    assert out.stdout.startswith("tcp://[::1]:")


# --- strict frames -------------------------------------------------------------------------------

@pytest.fixture
def server():
    with ServerThread(factory, handshake_timeout_s=1.0) as srv:
        yield srv


def _send_raw(srv, payload: bytes, *, hello_first: bool) -> dict | None:
    sock = socket.create_connection((srv.host, srv.port), timeout=5)
    with sock:
        stream = FrameStream(sock)
        if hello_first:
            stream.send({"type": "hello", "protocol": PROTOCOL_NAME, "version": PROTOCOL_VERSION})
            assert stream.recv(5.0)["type"] == "welcome"
        sock.sendall(struct.pack(">I", len(payload)) + payload)
        try:
            return stream.recv(5.0)
        except RigError:
            return None


BAD_FRAMES = {
    "nested 60000 deep": b"[" * 60000 + b"]" * 5,
    "nested object 5 deep": b'{"type":"start","preload_n":1,"x":{"a":{"b":{"c":{}}}}}',
    "5000-digit integer": b'{"type":"command","k":' + b"9" * 5000 + b',"duty":0.5}',
    "Infinity": b'{"type":"command","k":0,"duty":Infinity}',
    "NaN": b'{"type":"start","preload_n":NaN}',
    "overflowing float": b'{"type":"start","preload_n":1e999}',
    "duplicate keys": b'{"type":"start","preload_n":1,"preload_n":2}',
    "duty is a string": b'{"type":"command","k":0,"duty":"0.5"}',
    "k is a float": b'{"type":"command","k":0.0,"duty":0.5}',
    "k is a bool": b'{"type":"command","k":true,"duty":0.5}',
    "preload null": b'{"type":"start","preload_n":null}',
    "unknown type": b'{"type":"reboot"}',
    "not an object": b"[1,2,3]",
    "invalid utf-8": b'{"type":"\xff"}',
}


@pytest.mark.parametrize("name", list(BAD_FRAMES))
def test_malformed_frame_gets_bad_frame_and_no_traceback(server, caplog, name):
    caplog.set_level(logging.DEBUG, logger="workbench.rig.net")
    reply = _send_raw(server, BAD_FRAMES[name], hello_first=True)
    assert reply is not None and reply["type"] == "error" and reply["reason"] == "bad_frame", reply
    _serves_a_correct_client(server.url)
    assert not [r for r in caplog.records if r.exc_info], "a traceback was logged for client input"


def test_malformed_hello_is_bad_frame(server):
    for payload in (b'{"type":"hello","protocol":"workbench-rig","version":"2"}',
                    b'{"type":"hello","protocol":"workbench-rig","version":2,"setup":{"a":{"b":1}}}',
                    b'{"type":"hello","protocol":"workbench-rig","version":2,"limits":{"force_max_n":"x"}}'):
        reply = _send_raw(server, payload, hello_first=False)
        assert reply is not None and reply["reason"] == "bad_frame", (payload, reply)


_json_values = st.recursive(
    st.none() | st.booleans() | st.integers(-2**70, 2**70) | st.floats() | st.text(max_size=8),
    lambda inner: st.lists(inner, max_size=4) | st.dictionaries(st.text(max_size=6), inner, max_size=4),
    max_leaves=12)
_frames = st.one_of(
    st.binary(max_size=200),
    st.dictionaries(st.sampled_from(["type", "k", "duty", "preload_n", "protocol", "version", "setup", "x"]),
                    _json_values, max_size=5).map(lambda d: json.dumps(d, allow_nan=True).encode()),
    st.fixed_dictionaries({"type": st.sampled_from(["hello", "start", "command", "close", "auth", "??"])},
                          optional={"k": _json_values, "duty": _json_values, "preload_n": _json_values,
                                    "version": _json_values, "setup": _json_values})
    .map(lambda d: json.dumps(d, allow_nan=True).encode()),
)


@settings(max_examples=80, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
@given(payload=_frames, hello_first=st.booleans())
def test_fuzzed_frames_never_break_the_server(server, caplog, payload, hello_first):
    caplog.set_level(logging.DEBUG, logger="workbench.rig.net")
    reply = _send_raw(server, payload, hello_first=hello_first)
    if reply is not None and reply["type"] == "error":
        assert reply["reason"] in {"bad_frame", "bad_handshake", "version_mismatch", "setup_refused", "timeout",
                                   "bad_request", "bad_sequence", "oversized_frame", "rig_error"}
    assert not [r for r in caplog.records if r.exc_info], "a traceback was logged for client input"


def test_after_the_fuzz_a_correct_client_acquires(server):
    for payload in BAD_FRAMES.values():
        _send_raw(server, payload, hello_first=False)
    _serves_a_correct_client(server.url, setup={"seed": 3})


def test_server_config_is_validated():
    with pytest.raises(RigParamError):
        ServerConfig(watchdog_s=0.0)
    with pytest.raises(RigParamError):
        ServerConfig(pace="sometimes")
    with pytest.raises(RigParamError):
        serve(factory, "0.0.0.0", 0, max_connections=0)
