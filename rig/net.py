"""The network rig: a versioned TCP protocol, its server and the client :class:`NetworkRig`.

The wire protocol is specified in ``rig/PROTOCOL.md`` (version :data:`PROTOCOL_VERSION`). In
short: frames are a 4-byte big-endian payload length followed by a UTF-8 JSON object with a
``type``; frames above :data:`MAX_FRAME_BYTES` are refused. The client says ``hello`` (protocol,
version, optional ``setup`` dict), the server answers ``welcome`` (rig id, Ts, channels, pace) or
``error``; then ``start`` -> ``sample`` k = 0, ``command`` k -> ``sample`` k + 1 per period, and
``close`` -> ``bye`` (with the server's counters).

Two pacings: ``lockstep`` (the server waits for each command: a simulation runs as fast as the
loop allows) and ``realtime`` (the server is clocked at 1/Ts: a command that has not arrived by
the end of its period is *missing* — the last duty is held, the sample is flagged ``held`` — and a
command arriving after its period is *late* and discarded). The client counts held samples in
``n_late`` and gaps in the sample sequence numbers in ``n_missing``; samples are never
interpolated.

Only stdlib ``socket`` is used. The server binds 127.0.0.1 unless told otherwise and serves one
client at a time; a misbehaving client is logged and dropped, and the server keeps serving.
"""

from __future__ import annotations

import errno
import json
import logging
import math
import socket
import struct
import threading
import time
from collections.abc import Callable, Mapping
from typing import Any
from urllib.parse import urlsplit

from workbench.rig.base import CHANNEL_UNITS, Rig, RigError, RigParamError, Sample

logger = logging.getLogger(__name__)

PROTOCOL_NAME = "workbench-rig"
PROTOCOL_VERSION = 1
#: Largest payload accepted in either direction, bytes.
MAX_FRAME_BYTES = 65536
_HEADER = struct.Struct(">I")
_CHANNELS = tuple(CHANNEL_UNITS)
PACES = ("lockstep", "realtime")

RigFactory = Callable[[Mapping[str, Any]], Rig]


class SetupRefused(RigError):
    """A rig factory refuses the client's ``setup`` dict (a real rig may refuse any setup)."""

    def __init__(self, message: str) -> None:
        super().__init__(message, reason="setup_refused")


# --- framing ----------------------------------------------------------------------------------

def _clean(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def encode_frame(message: Mapping[str, Any], *, max_frame_bytes: int = MAX_FRAME_BYTES) -> bytes:
    """One frame: 4-byte big-endian length + compact JSON. Non-finite floats become ``null``.

    Raises ``RigError(reason="oversized_frame")`` if the payload exceeds ``max_frame_bytes``.
    """
    payload = json.dumps({k: _clean(v) for k, v in message.items()}, separators=(",", ":"),
                         allow_nan=False).encode()
    if len(payload) > max_frame_bytes:
        raise RigError(f"frame of {len(payload)} bytes exceeds the maximum of {max_frame_bytes}",
                       reason="oversized_frame")
    return _HEADER.pack(len(payload)) + payload


def decode_payload(payload: bytes) -> dict[str, Any]:
    """Parse one payload; ``RigError(reason="bad_frame")`` unless it is a JSON object with a type."""
    try:
        message = json.loads(payload.decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise RigError(f"garbage frame ({len(payload)} bytes, not JSON: {exc})", reason="bad_frame") from None
    if not isinstance(message, dict) or not isinstance(message.get("type"), str):
        raise RigError("frame is not a JSON object with a string 'type'", reason="bad_frame")
    return message


class FrameStream:
    """Length-prefixed JSON frames over a connected socket, with a receive buffer and timeouts."""

    def __init__(self, sock: socket.socket, *, max_frame_bytes: int = MAX_FRAME_BYTES, peer: str = "peer") -> None:
        self.sock = sock
        self.max_frame_bytes = max_frame_bytes
        self.peer = peer
        self._buf = bytearray()

    def send(self, message: Mapping[str, Any]) -> None:
        frame = encode_frame(message, max_frame_bytes=self.max_frame_bytes)
        try:
            self.sock.sendall(frame)
        except OSError as exc:
            raise RigError(f"connection to {self.peer} lost while sending: {exc}", reason="connection_lost") from None

    def _frame_in_buffer(self) -> dict[str, Any] | None:
        if len(self._buf) < _HEADER.size:
            return None
        (length,) = _HEADER.unpack_from(self._buf)
        if length > self.max_frame_bytes:
            raise RigError(f"{self.peer} sent a frame of {length} bytes, above the maximum of "
                           f"{self.max_frame_bytes} (garbage or a different protocol?)", reason="oversized_frame")
        if len(self._buf) < _HEADER.size + length:
            return None
        payload = bytes(self._buf[_HEADER.size:_HEADER.size + length])
        del self._buf[:_HEADER.size + length]
        return decode_payload(payload)

    def recv(self, timeout_s: float | None) -> dict[str, Any] | None:
        """The next message, or None if none is complete within ``timeout_s`` (None: wait forever).

        Raises ``RigError`` with reason ``connection_lost`` (peer closed or reset),
        ``oversized_frame`` or ``bad_frame``.
        """
        deadline = None if timeout_s is None else time.monotonic() + timeout_s
        while True:
            message = self._frame_in_buffer()
            if message is not None:
                return message
            remaining = None if deadline is None else deadline - time.monotonic()
            if remaining is not None and remaining <= 0:
                return None
            self.sock.settimeout(remaining)
            try:
                chunk = self.sock.recv(65536)
            except TimeoutError:
                return None
            except OSError as exc:
                raise RigError(f"connection to {self.peer} lost: {exc}", reason="connection_lost") from None
            if not chunk:
                where = f" with {len(self._buf)} bytes of an incomplete frame" if self._buf else ""
                raise RigError(f"{self.peer} closed the connection{where}", reason="connection_lost")
            self._buf.extend(chunk)


def sample_message(sample: Sample, *, held: bool = False, **extra: Any) -> dict[str, Any]:
    """The ``sample`` frame for ``sample``."""
    msg: dict[str, Any] = {"type": "sample", "k": int(sample.k), "held": bool(held)}
    for name in _CHANNELS:
        msg[name] = float(getattr(sample, name))
    msg.update(extra)
    return msg


def sample_from_message(message: Mapping[str, Any]) -> Sample:
    """Rebuild a :class:`Sample`; ``RigError(reason="bad_frame")`` if a channel is missing or bad."""
    try:
        k = message["k"]
        if not isinstance(k, int) or isinstance(k, bool):
            raise TypeError("k")
        values = {}
        for name in _CHANNELS:
            v = message[name]
            if v is None:
                v = math.nan
            elif not isinstance(v, int | float) or isinstance(v, bool):
                raise TypeError(name)
            values[name] = float(v)
    except (KeyError, TypeError) as exc:
        raise RigError(f"sample frame with a missing or non-numeric field {exc}", reason="bad_frame") from None
    return Sample(k=k, **values)


def parse_url(url_or_host: str, port: int | None = None) -> tuple[str, int]:
    """``tcp://HOST:PORT`` or (``HOST``, ``port``) to (host, port); ``RigParamError`` otherwise."""
    if "://" in url_or_host:
        parts = urlsplit(url_or_host)
        if parts.scheme != "tcp" or not parts.hostname:
            raise RigParamError("url", url_or_host, "tcp://HOST:PORT")
        try:
            url_port = parts.port
        except ValueError:
            raise RigParamError("url", url_or_host, "tcp://HOST:PORT with a port in 1..65535") from None
        if url_port is None:
            raise RigParamError("url", url_or_host, "tcp://HOST:PORT (the port is missing)")
        if port is not None and port != url_port:
            raise RigParamError("port", port, f"None or the URL's port {url_port}")
        return parts.hostname, url_port
    if port is None:
        raise RigParamError("port", port, "a TCP port in 1..65535 (or pass tcp://HOST:PORT)")
    if not isinstance(port, int) or not 0 < port < 65536:
        raise RigParamError("port", port, "a TCP port in 1..65535")
    return url_or_host, port


# --- server -------------------------------------------------------------------------------------

class _ClientGone(Exception):
    """The connection ended (normally or not); the server moves on to the next client."""


class _Connection:
    """One client connection on the server side."""

    def __init__(self, sock: socket.socket, peer: str, factory: RigFactory, pace: str,
                 stop_event: threading.Event, idle_timeout_s: float, max_frame_bytes: int) -> None:
        self.stream = FrameStream(sock, max_frame_bytes=max_frame_bytes, peer=f"client {peer}")
        self.peer = peer
        self.factory = factory
        self.pace = pace
        self.stop_event = stop_event
        self.idle_timeout_s = idle_timeout_s
        self.rig: Rig | None = None
        self.k = -1
        self.last_duty = 0.0
        self.stats = {"n_commands": 0, "n_commands_missing": 0, "n_commands_late": 0}

    def _recv(self, timeout_s: float) -> dict[str, Any] | None:
        """Wait up to ``timeout_s`` in short slices so that ``stop_event`` is honoured."""
        deadline = time.monotonic() + timeout_s
        while True:
            if self.stop_event.is_set():
                raise _ClientGone("server stopping")
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return None
            msg = self.stream.recv(min(remaining, 0.2))
            if msg is not None:
                return msg

    def _refuse(self, reason: str, message: str) -> None:
        logger.warning("client %s: %s: %s", self.peer, reason, message)
        try:
            self.stream.send({"type": "error", "reason": reason, "message": message})
        except RigError:
            pass
        raise _ClientGone(reason)

    def run(self) -> None:
        try:
            self._handshake()
            self._session()
        except _ClientGone:
            pass
        except RigError as exc:
            if exc.reason in ("bad_frame", "oversized_frame"):
                logger.warning("client %s misbehaved (%s): %s; dropping it", self.peer, exc.reason, exc)
                try:
                    self.stream.send({"type": "error", "reason": exc.reason, "message": str(exc)})
                except RigError:
                    pass
            else:
                logger.warning("client %s: %s: %s", self.peer, exc.reason, exc)
        finally:
            if self.rig is not None:
                try:
                    self.rig.close()
                except Exception:
                    logger.exception("closing the rig of client %s failed", self.peer)

    def _handshake(self) -> None:
        hello = self._recv(self.idle_timeout_s)
        if hello is None:
            self._refuse("timeout", f"no hello within {self.idle_timeout_s} s")
        if hello.get("type") != "hello" or hello.get("protocol") != PROTOCOL_NAME:
            self._refuse("bad_handshake", f"expected a {PROTOCOL_NAME} hello, got type {hello.get('type')!r}")
        if hello.get("version") != PROTOCOL_VERSION:
            self._refuse("version_mismatch",
                         f"client speaks version {hello.get('version')!r}, server {PROTOCOL_VERSION}")
        setup = hello.get("setup") or {}
        if not isinstance(setup, dict):
            self._refuse("setup_refused", "setup must be a JSON object")
        try:
            self.rig = self.factory(setup)
        except (RigError, ValueError, TypeError) as exc:
            self._refuse("setup_refused", f"the rig refused setup {setup!r}: {exc}")
        self.stream.send({"type": "welcome", "protocol": PROTOCOL_NAME, "version": PROTOCOL_VERSION,
                          "rig_id": self.rig.rig_id, "ts_s": float(self.rig.ts_s), "channels": CHANNEL_UNITS,
                          "pace": self.pace, "max_frame_bytes": self.stream.max_frame_bytes})
        logger.info("client %s connected to rig %s (setup %s, %s)", self.peer, self.rig.rig_id, setup, self.pace)

    def _start(self, msg: dict[str, Any]) -> None:
        preload = msg.get("preload_n")
        if not isinstance(preload, int | float) or isinstance(preload, bool) or not math.isfinite(preload):
            self._refuse("bad_request", f"start needs a finite preload_n, got {preload!r}")
        try:
            sample = self.rig.start(float(preload))
        except (RigError, ValueError) as exc:
            self._refuse("rig_error", f"start({preload}) failed: {exc}")
        self.k = 0
        self.last_duty = float(sample.duty) if math.isfinite(sample.duty) else 0.0  # what holds it at rest
        extra = {}
        try:
            extra["equilibrium_duty"] = float(self.rig.equilibrium_duty)  # type: ignore[attr-defined]
        except (AttributeError, RigError, TypeError, ValueError):
            pass
        self.stream.send(sample_message(sample, **extra))

    def _close(self) -> None:
        self.rig.close()
        self.stream.send({"type": "bye", "stats": dict(self.stats)})
        logger.info("client %s closed the session (%s)", self.peer, self.stats)
        raise _ClientGone("closed")

    def _apply(self, duty: float, held: bool) -> None:
        try:
            sample = self.rig.step(duty)
        except (RigError, ValueError) as exc:
            self._refuse("rig_error", f"step({duty}) failed: {exc}")
        self.k += 1
        self.last_duty = duty
        self.stream.send(sample_message(sample, held=held))

    def _duty_of(self, msg: dict[str, Any]) -> float:
        duty = msg.get("duty")
        if not isinstance(duty, int | float) or isinstance(duty, bool) or not math.isfinite(duty):
            self._refuse("bad_request", f"command needs a finite duty, got {duty!r}")
        return float(duty)

    def _session(self) -> None:
        while True:
            if self.pace == "realtime" and self.k >= 0:
                self._realtime_loop()
            msg = self._recv(self.idle_timeout_s)
            if msg is None:
                self._refuse("timeout", f"no request within {self.idle_timeout_s} s")
            kind = msg["type"]
            if kind == "start":
                self._start(msg)
            elif kind == "close":
                self._close()
            elif kind == "command" and self.k >= 0:
                if msg.get("k") != self.k:
                    self._refuse("bad_sequence", f"command for period {msg.get('k')!r}, expected {self.k}")
                self.stats["n_commands"] += 1
                self._apply(self._duty_of(msg), held=False)
            elif kind == "command":
                self._refuse("bad_request", "command before start")
            else:
                self._refuse("bad_request", f"unexpected message type {kind!r}")

    def _realtime_loop(self) -> None:
        """Clocked at 1/Ts: wait for command k until the period ends, else hold the last duty."""
        ts = float(self.rig.ts_s)
        next_tick = time.monotonic() + ts
        n_idle = 0
        max_idle = max(1, int(self.idle_timeout_s / ts))
        while True:
            duty: float | None = None
            while duty is None:
                remaining = next_tick - time.monotonic()
                if remaining <= 0:
                    break
                msg = self._recv(remaining)
                if msg is None:
                    break
                kind = msg["type"]
                if kind == "close":
                    self._close()
                elif kind == "start":
                    self._start(msg)
                    next_tick = time.monotonic() + ts
                elif kind == "command":
                    seq = msg.get("k")
                    if isinstance(seq, int) and seq < self.k:
                        self.stats["n_commands_late"] += 1
                        continue
                    if seq != self.k:
                        self._refuse("bad_sequence", f"command for period {seq!r}, expected {self.k}")
                    duty = self._duty_of(msg)
                    self.stats["n_commands"] += 1
                else:
                    self._refuse("bad_request", f"unexpected message type {kind!r}")
            held = duty is None
            if held:
                self.stats["n_commands_missing"] += 1
                n_idle += 1
                if n_idle > max_idle:
                    self._refuse("timeout", f"no command for {self.idle_timeout_s} s")
                duty = self.last_duty
            else:
                n_idle = 0
            wait = next_tick - time.monotonic()
            if wait > 0:
                time.sleep(wait)
            self._apply(duty, held=held)
            next_tick += ts
            if next_tick < time.monotonic():  # fell behind by more than a period: re-anchor
                next_tick = time.monotonic() + ts


def _bind(host: str, port: int) -> socket.socket:
    sock = socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        sock.bind((host, port))
    except OSError as exc:
        sock.close()
        if exc.errno == errno.EADDRINUSE:
            raise RigError(f"cannot serve on {host}:{port}: the port is already in use "
                           "(another server running? choose another port or 0)", reason="port_in_use") from None
        raise RigError(f"cannot serve on {host}:{port}: {exc}", reason="bind_failed") from None
    sock.listen(1)
    return sock


def serve(rig_factory: RigFactory, host: str = "127.0.0.1", port: int = 0, *, pace: str = "lockstep",
          stop_event: threading.Event | None = None, max_connections: int | None = None,
          ready_callback: Callable[[str, int], None] | None = None, idle_timeout_s: float = 30.0,
          max_frame_bytes: int = MAX_FRAME_BYTES) -> None:
    """Serve rigs over TCP until ``stop_event`` is set or ``max_connections`` clients were served.

    Parameters
    ----------
    rig_factory : callable (setup dict) -> Rig
        Builds a fresh rig per connection from the client's ``setup`` ({} if none). It refuses
        a setup by raising :class:`SetupRefused`, ``RigParamError`` or ``ValueError``.
    host, port : str, int
        Where to listen (127.0.0.1 unless told otherwise; port 0 picks a free port).
    pace : "lockstep" or "realtime"
    stop_event : threading.Event, optional
        Set it to stop (checked at least every 0.2 s, also during a session).
    max_connections : int, optional
        Return after this many connections (served one at a time).
    ready_callback : callable (host, port), optional
        Called once listening, with the actual port.
    idle_timeout_s : float
        A client silent this long (or missing every command this long in real time) is dropped.

    Raises
    ------
    RigError
        ``reason="port_in_use"`` if the port is taken, ``"bind_failed"`` for other bind errors.
    """
    if pace not in PACES:
        raise RigParamError("pace", pace, f"one of {PACES}")
    stop = stop_event if stop_event is not None else threading.Event()
    listener = _bind(host, port)
    try:
        bound_host, bound_port = listener.getsockname()[:2]
        logger.info("serving rigs on tcp://%s:%d (%s)", bound_host, bound_port, pace)
        if ready_callback is not None:
            ready_callback(bound_host, bound_port)
        listener.settimeout(0.1)
        served = 0
        while not stop.is_set() and (max_connections is None or served < max_connections):
            try:
                conn, addr = listener.accept()
            except TimeoutError:
                continue
            served += 1
            peer = f"{addr[0]}:{addr[1]}"
            with conn:
                conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                try:
                    _Connection(conn, peer, rig_factory, pace, stop, idle_timeout_s, max_frame_bytes).run()
                except Exception:  # a bug in a rig must not take the server down
                    logger.exception("client %s: unexpected error; dropping it", peer)
    finally:
        listener.close()


class ServerThread:
    """Run :func:`serve` in a daemon thread (tests, benchmarks, ``workbench rig serve``).

    ``start()`` returns once the server listens (or raises its bind error); ``url`` is then
    ``tcp://host:port``. Use as a context manager to stop it on exit.
    """

    def __init__(self, rig_factory: RigFactory, host: str = "127.0.0.1", port: int = 0, **serve_kwargs: Any) -> None:
        self._factory = rig_factory
        self._host = host
        self._port = port
        self._kwargs = serve_kwargs
        self.stop_event = threading.Event()
        self._ready = threading.Event()
        self._error: BaseException | None = None
        self.host = host
        self.port = 0
        self._thread = threading.Thread(target=self._run, name="rig-server", daemon=True)

    def _on_ready(self, host: str, port: int) -> None:
        self.host, self.port = host, port
        self._ready.set()

    def _run(self) -> None:
        try:
            serve(self._factory, self._host, self._port, stop_event=self.stop_event,
                  ready_callback=self._on_ready, **self._kwargs)
        except BaseException as exc:
            self._error = exc
            self._ready.set()

    @property
    def url(self) -> str:
        return f"tcp://{self.host}:{self.port}"

    def start(self, timeout_s: float = 10.0) -> ServerThread:
        self._thread.start()
        if not self._ready.wait(timeout_s):
            raise RigError("rig server did not start listening in time", reason="timeout")
        if self._error is not None:
            raise self._error
        return self

    def stop(self, timeout_s: float = 5.0) -> None:
        self.stop_event.set()
        self._thread.join(timeout_s)

    def __enter__(self) -> ServerThread:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()


# --- client -------------------------------------------------------------------------------------

class NetworkRig:
    """A rig behind a TCP server speaking the workbench protocol (see ``rig/PROTOCOL.md``).

    Parameters
    ----------
    url_or_host : str
        ``tcp://HOST:PORT`` or a host name (then ``port`` is required).
    port : int, optional
    timeout_s : float
        Longest wait for any reply, s.
    setup : dict, optional
        Sent in the hello; a simulated rig's factory uses it (e.g. ``{"stiffness_n_per_m": 30000,
        "seed": 3}``), a real rig may refuse it (``RigError(reason="setup_refused")``).

    Attributes
    ----------
    n_late : int
        Samples for which the server held the last duty because our command came too late, plus
        stale samples received out of order (real-time pace).
    n_missing : int
        Samples never received (gaps in the sequence numbers).
    server_stats : dict or None
        The server's counters from its ``bye`` frame, after ``close``.

    Every failure (connection refused or lost, garbage, oversized frame, error frame, timeout)
    raises ``RigError`` with a ``reason``; the rig is unusable afterwards.
    """

    def __init__(self, url_or_host: str, port: int | None = None, *, timeout_s: float = 5.0,
                 setup: Mapping[str, Any] | None = None, max_frame_bytes: int = MAX_FRAME_BYTES) -> None:
        self.host, self.port = parse_url(url_or_host, port)
        if not (math.isfinite(timeout_s) and timeout_s > 0):
            raise RigParamError("timeout_s", timeout_s, "a finite time > 0 s")
        self.timeout_s = float(timeout_s)
        self.setup = dict(setup or {})
        self.n_late = 0
        self.n_missing = 0
        self.server_stats: dict | None = None
        self._k = -1
        self._closed = False
        self._broken: RigError | None = None
        self._equilibrium_duty: float | None = None
        try:
            sock = socket.create_connection((self.host, self.port), timeout=self.timeout_s)
        except OSError as exc:
            raise RigError(f"cannot connect to rig server tcp://{self.host}:{self.port}: {exc}",
                           reason="connection_refused") from None
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self._stream = FrameStream(sock, max_frame_bytes=max_frame_bytes, peer=f"rig server {self.host}:{self.port}")
        self._send({"type": "hello", "protocol": PROTOCOL_NAME, "version": PROTOCOL_VERSION, "setup": self.setup})
        welcome = self._expect("welcome")
        try:
            self._ts_s = float(welcome["ts_s"])
            self._rig_id = str(welcome["rig_id"])
            self.channels = dict(welcome["channels"])
            self.pace = str(welcome.get("pace", "lockstep"))
            version = welcome["version"]
        except (KeyError, TypeError, ValueError) as exc:
            self._fail(RigError(f"welcome frame lacks {exc}", reason="bad_frame"))
        if version != PROTOCOL_VERSION:
            self._fail(RigError(f"server speaks protocol version {version}, client {PROTOCOL_VERSION}",
                                reason="version_mismatch"))
        missing = [c for c in _CHANNELS if c not in self.channels]
        if missing:
            self._fail(RigError(f"server rig lacks channels {missing}", reason="bad_frame"))

    # --- Rig protocol -----------------------------------------------------------------------
    @property
    def ts_s(self) -> float:
        return self._ts_s

    @property
    def rig_id(self) -> str:
        return self._rig_id

    @property
    def paced(self) -> bool:
        """True when the server clocks the loop (real-time pace)."""
        return self.pace == "realtime"

    @property
    def equilibrium_duty(self) -> float:
        if self._equilibrium_duty is None:
            raise AttributeError("the server reported no equilibrium duty")
        return self._equilibrium_duty

    def start(self, preload_n: float) -> Sample:
        self._check_usable()
        self._send({"type": "start", "preload_n": float(preload_n)})
        msg = self._expect("sample")
        sample = self._sample(msg)
        if sample.k != 0:
            self._fail(RigError(f"start answered with sample {sample.k}, expected 0", reason="bad_sequence"))
        eq = msg.get("equilibrium_duty")
        self._equilibrium_duty = float(eq) if isinstance(eq, int | float) else None
        self._k = 0
        return sample

    def step(self, duty: float) -> Sample:
        self._check_usable()
        if self._k < 0:
            raise RigError("NetworkRig.step called before start()", reason="not_started")
        self._send({"type": "command", "k": self._k, "duty": float(duty)})
        expected = self._k + 1
        while True:
            msg = self._expect("sample")
            sample = self._sample(msg)
            if sample.k < expected:
                self.n_late += 1  # stale: arrived after a newer one was expected
                continue
            if sample.k > expected:
                self.n_missing += sample.k - expected
                logger.warning("samples %d..%d never arrived", expected, sample.k - 1)
            if msg.get("held"):
                self.n_late += 1
            self._k = sample.k
            return sample

    def close(self) -> None:
        """Say ``close`` and wait briefly for ``bye`` (server counters); idempotent, never raises."""
        if self._closed:
            return
        self._closed = True
        if self._broken is None:
            try:
                self._stream.send({"type": "close"})
                deadline = time.monotonic() + min(self.timeout_s, 2.0)
                while (remaining := deadline - time.monotonic()) > 0:
                    msg = self._stream.recv(remaining)
                    if msg is None or msg["type"] == "bye":
                        if msg is not None and isinstance(msg.get("stats"), dict):
                            self.server_stats = msg["stats"]
                        break
            except RigError as exc:
                logger.info("rig server did not acknowledge close: %s", exc)
        try:
            self._stream.sock.close()
        except OSError:
            pass

    # --- internals --------------------------------------------------------------------------
    def _check_usable(self) -> None:
        if self._closed:
            raise RigError("NetworkRig is closed", reason="closed")
        if self._broken is not None:
            raise RigError(f"NetworkRig is unusable after an earlier failure: {self._broken}",
                           reason=self._broken.reason)

    def _fail(self, exc: RigError) -> None:
        self._broken = exc
        try:
            self._stream.sock.close()
        except OSError:
            pass
        raise exc

    def _send(self, message: dict[str, Any]) -> None:
        try:
            self._stream.send(message)
        except RigError as exc:
            self._fail(exc)

    def _expect(self, kind: str) -> dict[str, Any]:
        try:
            msg = self._stream.recv(self.timeout_s)
        except RigError as exc:
            self._fail(exc)
        if msg is None:
            self._fail(RigError(f"no {kind} from tcp://{self.host}:{self.port} within {self.timeout_s} s",
                                reason="timeout"))
        if msg["type"] == "error":
            self._fail(RigError(f"rig server error: {msg.get('reason')}: {msg.get('message')}",
                                reason=str(msg.get("reason", "server_error"))))
        if msg["type"] != kind:
            self._fail(RigError(f"expected a {kind} frame, got {msg['type']!r}", reason="bad_frame"))
        return msg

    def _sample(self, msg: dict[str, Any]) -> Sample:
        try:
            return sample_from_message(msg)
        except RigError as exc:
            self._fail(exc)
            raise

    def __enter__(self) -> NetworkRig:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
