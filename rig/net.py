"""The network rig: a versioned TCP protocol, its server (the rig side) and the client :class:`NetworkRig`.

The wire protocol is specified in ``rig/PROTOCOL.md`` (version :data:`PROTOCOL_VERSION`). In
short: frames are a 4-byte big-endian payload length followed by a strict UTF-8 JSON object with a
``type``; frames above :data:`MAX_FRAME_BYTES` are refused. The client says ``hello`` (protocol,
version, role, optional ``setup`` and ``limits``), the server may answer ``challenge`` (HMAC
challenge-response with a shared token), then ``welcome`` (rig id, Ts, channels, pace, effective
limits) or ``error``; then ``start`` -> ``sample`` k = 0, ``command`` k -> ``sample`` k + 1 per
period, and ``close`` -> ``bye`` (with the server's counters).

The rig side is safe whatever the client does (see ``PROTOCOL.md`` "Safety on the rig side"):

* every sample goes through the server's own :class:`~workbench.rig.safety.SafetySupervisor`
  with the server's limits (a client may only tighten them); a breach puts the rig in the *safe
  state*: the duty is ramped to 0 at ``stop_ramp_per_s``, the stop is recorded and reported to the
  client in a ``safety_stop`` frame;
* silence is a stop too: in real-time pace no command for ``watchdog_s``, in lockstep for
  ``idle_timeout_s``, and a client that vanishes mid-experiment;
* one controlling client at a time; a second one gets ``busy`` at once; observers
  (``role: "observer"``) receive the sample stream; every connection runs in its own thread with
  its own handshake timeout, so idle connections never block a correct client;
* loopback by default; any other address needs ``allow_remote`` and a shared token;
* every malformed frame (bad JSON, duplicate keys, non-finite or huge numbers, deep nesting,
  wrong field types) is answered with ``error`` ``bad_frame`` and a closed connection.

Only the standard library is used (``socket``, ``threading``, ``hmac``).
"""

from __future__ import annotations

import errno
import hashlib
import hmac
import ipaddress
import json
import logging
import math
import os
import queue
import secrets
import select
import socket
import struct
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, fields, replace
from pathlib import Path
from typing import Any, NoReturn, TypeGuard
from urllib.parse import urlsplit

from workbench.rig.base import CHANNEL_UNITS, Rig, RigError, RigParamError, SafetyAbort, Sample
from workbench.rig.safety import SafetyLimits, SafetySupervisor

logger = logging.getLogger(__name__)

PROTOCOL_NAME = "workbench-rig"
PROTOCOL_VERSION = 2
#: Largest payload accepted in either direction, bytes.
MAX_FRAME_BYTES = 65536
#: Deepest nesting of objects/arrays accepted in a frame (a frame is at most an object of objects).
MAX_DEPTH = 3
#: Most digits accepted in a JSON integer (int64 needs 19).
MAX_INT_DIGITS = 19
DEFAULT_HANDSHAKE_TIMEOUT_S = 2.0
DEFAULT_WATCHDOG_S = 0.05
DEFAULT_IDLE_TIMEOUT_S = 30.0
#: Duty ramp rate of a safety stop, 1/s: from full duty to 0 in 0.1 s.
DEFAULT_STOP_RAMP_PER_S = 10.0
DEFAULT_MAX_CLIENTS = 256
#: Environment variable holding the shared token (client and ``workbench rig serve``).
TOKEN_ENV = "WORKBENCH_RIG_TOKEN"
_HMAC_CONTEXT = b"workbench-rig/2 challenge "
_HEADER = struct.Struct(">I")
_CHANNELS = tuple(CHANNEL_UNITS)
PACES = ("lockstep", "realtime")
ROLES = ("control", "observer")

RigFactory = Callable[[Mapping[str, Any]], Rig]
#: ``recorder(topic, t_ns, message)``: what the rig side saw and did (see :class:`RigServer`).
Recorder = Callable[[str, int, Mapping[str, Any]], None]


class SetupRefused(RigError):
    """A rig factory refuses the client's ``setup`` dict (a real rig may refuse any setup)."""

    def __init__(self, message: str) -> None:
        super().__init__(message, reason="setup_refused")


def _bad_frame(message: str) -> RigError:
    return RigError(message, reason="bad_frame")


# --- framing ----------------------------------------------------------------------------------

def _clean(value: Any) -> Any:
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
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


def _parse_int(text: str) -> int:
    if len(text.lstrip("-")) > MAX_INT_DIGITS:
        raise ValueError(f"integer of {len(text)} digits (at most {MAX_INT_DIGITS})")
    return int(text)


def _no_constant(text: str) -> NoReturn:
    raise ValueError(f"{text} is not JSON")


def _object(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    out = dict(pairs)
    if len(out) != len(pairs):
        seen: set[str] = set()
        for key, _ in pairs:
            if key in seen:
                raise ValueError(f"duplicate key {key[:40]!r}")
            seen.add(key)
    return out


def _check_values(value: Any, limit: int) -> str | None:
    """Why ``value`` is refused (nesting deeper than ``limit``, a non-finite number), or None."""
    if isinstance(value, float):
        return None if math.isfinite(value) else "a number that overflows a float64"
    if isinstance(value, dict | list):
        if limit <= 0:
            return f"nesting deeper than {MAX_DEPTH} levels"
        for v in value.values() if isinstance(value, dict) else value:
            if isinstance(v, float | dict | list):
                why = _check_values(v, limit - 1)
                if why is not None:
                    return why
    return None


#: One decoder, built once (``json.loads`` with hooks builds a new one per call).
_DECODER = json.JSONDecoder(parse_int=_parse_int, parse_constant=_no_constant, object_pairs_hook=_object)


def decode_payload(payload: bytes) -> dict[str, Any]:
    """Parse one payload strictly; ``RigError(reason="bad_frame")`` unless it is a JSON object with a type.

    Refused: invalid UTF-8 or JSON, ``NaN``/``Infinity``, numbers that overflow a float64,
    integers of more than :data:`MAX_INT_DIGITS` digits, duplicate keys, nesting deeper than
    :data:`MAX_DEPTH`, anything but an object with a string ``type``.
    """
    try:
        message = _DECODER.decode(payload.decode("utf-8"))
    except (UnicodeDecodeError, ValueError) as exc:  # JSONDecodeError is a ValueError
        raise _bad_frame(f"garbage frame ({len(payload)} bytes, not strict JSON: {str(exc)[:200]})") from None
    except RecursionError:
        raise _bad_frame(f"garbage frame ({len(payload)} bytes, nested too deeply)") from None
    if not isinstance(message, dict) or not isinstance(message.get("type"), str):
        raise _bad_frame("frame is not a JSON object with a string 'type'")
    why = _check_values(message, MAX_DEPTH)
    if why is not None:
        raise _bad_frame(f"frame with {why}")
    return message


class FrameStream:
    """Length-prefixed JSON frames over a connected socket, with a receive buffer and timeouts."""

    def __init__(self, sock: socket.socket, *, max_frame_bytes: int = MAX_FRAME_BYTES, peer: str = "peer") -> None:
        self.sock = sock
        self.max_frame_bytes = max_frame_bytes
        self.peer = peer
        self._buf = bytearray()
        self._send_lock = threading.Lock()

    def send(self, message: Mapping[str, Any]) -> None:
        frame = encode_frame(message, max_frame_bytes=self.max_frame_bytes)
        try:
            with self._send_lock:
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
            try:
                self.sock.settimeout(remaining)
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


def _is_int(value: object) -> TypeGuard[int]:
    return isinstance(value, int) and not isinstance(value, bool)


def _is_number(value: object) -> TypeGuard[float]:
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def sample_from_message(message: Mapping[str, Any]) -> Sample:
    """Rebuild a :class:`Sample`; ``RigError(reason="bad_frame")`` if a channel is missing or bad."""
    k = message.get("k")
    if not isinstance(k, int) or isinstance(k, bool):
        raise _bad_frame(f"sample frame with a missing or non-integer field 'k' ({k!r})")
    values: dict[str, float] = {}
    for name in _CHANNELS:
        v = message.get(name, "missing")
        if v is None:
            values[name] = math.nan
        elif _is_number(v):
            values[name] = float(v)
        else:
            raise _bad_frame(f"sample frame with a missing or non-numeric field '{name}'")
    return Sample(k, **values)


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


def format_url(host: str, port: int) -> str:
    """``tcp://HOST:PORT``, with an IPv6 address in brackets (``tcp://[::1]:7600``)."""
    return f"tcp://[{host}]:{port}" if ":" in host else f"tcp://{host}:{port}"


def is_loopback(host: str) -> bool:
    """True for ``localhost`` and loopback addresses (127.0.0.0/8, ::1)."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


def load_token(token_file: str | Path | None = None, *, env: Mapping[str, str] | None = None) -> bytes | None:
    """The shared token from ``token_file`` (stripped) or else the environment's ``WORKBENCH_RIG_TOKEN``."""
    if token_file is not None:
        try:
            token = Path(token_file).read_bytes().strip()
        except OSError as exc:
            raise RigParamError("token_file", str(token_file), f"a readable file ({exc.strerror})") from None
        if not token:
            raise RigParamError("token_file", str(token_file), "a file holding a non-empty token")
        return token
    value = (os.environ if env is None else env).get(TOKEN_ENV, "").strip()
    return value.encode() if value else None


def auth_mac(token: bytes, nonce: str) -> str:
    """HMAC-SHA256 of the server's nonce under the shared token, hex (the ``auth`` frame's ``mac``)."""
    return hmac.new(token, _HMAC_CONTEXT + nonce.encode("ascii"), hashlib.sha256).hexdigest()


def tighten(limits: SafetyLimits, requested: Mapping[str, Any]) -> SafetyLimits:
    """``limits`` made stricter by ``requested`` (a client's ``limits``); looser values are ignored.

    Raises ``RigParamError`` for an unknown key or a non-numeric value.
    """
    known = {f.name for f in fields(SafetyLimits)}
    changes: dict[str, float] = {}
    for key, value in requested.items():
        if key not in known:
            raise RigParamError(key, value, f"one of the safety limits {sorted(known)}")
        if not _is_number(value) or not math.isfinite(value):
            raise RigParamError(key, value, "a finite number")
        current = getattr(limits, key)
        v = float(value)
        if key in ("force_min_n", "stroke_min_m"):
            changes[key] = max(current, v)
        elif key == "watchdog_s":
            changes[key] = v if current is None else min(current, v)
        else:
            changes[key] = min(current, v)
    return replace(limits, **changes)


def limits_message(limits: SafetyLimits) -> dict[str, float | None]:
    """The limits as a JSON object (an infinite limit, i.e. a check switched off, as ``null``)."""
    out: dict[str, float | None] = {}
    for f in fields(SafetyLimits):
        v = getattr(limits, f.name)
        out[f.name] = None if v is None or not math.isfinite(v) else float(v)
    return out


def rig_side_limits(params: Any, *, stroke_margin_m: float = 0.01) -> SafetyLimits:
    """Server limits from a :class:`~workbench.rig.params.RigParams`: inside the hardware's ratings.

    Force and pressure as the acquire stage's (105 % of the relief force, 115 % of the relief
    pressure); the stroke ``stroke_margin_m`` inside both end stops, so that a stop (watchdog +
    ramp) ends before the piston reaches an end stop.
    """
    relief_force = float(params.relief_pressure_pa) * float(params.piston_area_m2)
    return SafetyLimits(force_max_n=1.05 * relief_force, pressure_max_pa=1.15 * float(params.relief_pressure_pa),
                        stroke_min_m=stroke_margin_m, stroke_max_m=float(params.stroke_m) - stroke_margin_m)


# --- message schemas ----------------------------------------------------------------------------

_SCALAR = (str, int, float, bool, type(None))


_KIND_CHECKS: dict[str, Callable[[Any], bool]] = {
    "int": _is_int,
    "number": _is_number,
    "str": lambda v: isinstance(v, str),
    "flat_object": lambda v: isinstance(v, dict) and all(isinstance(x, _SCALAR) for x in v.values()),
    "number_object": lambda v: isinstance(v, dict) and all(_is_number(x) for x in v.values()),
}


def _check_fields(msg: Mapping[str, Any], spec: Mapping[str, tuple[str, bool]]) -> None:
    """Check the field types of a received frame; ``bad_frame`` on a missing or mistyped field."""
    for name, (kind, required) in spec.items():
        if name not in msg:
            if required:
                raise _bad_frame(f"{msg['type']} frame lacks the field {name!r}")
            continue
        v = msg[name]
        if not _KIND_CHECKS[kind](v):
            raise _bad_frame(f"{msg['type']} frame: field {name!r} must be a {kind.replace('_', ' ')}, "
                             f"got {type(v).__name__}")


_CLIENT_FRAMES: dict[str, dict[str, tuple[str, bool]]] = {
    "hello": {"protocol": ("str", True), "version": ("int", True), "role": ("str", False),
              "setup": ("flat_object", False), "limits": ("number_object", False)},
    "auth": {"mac": ("str", True)},
    "start": {"preload_n": ("number", True)},
    "command": {"k": ("int", True), "duty": ("number", True)},
    "close": {},
}


def check_client_frame(msg: Mapping[str, Any]) -> None:
    """``bad_frame`` unless ``msg`` is a client frame of a known type with well-typed fields."""
    spec = _CLIENT_FRAMES.get(msg["type"])
    if spec is None:
        raise _bad_frame(f"unknown frame type {str(msg['type'])[:40]!r}")
    _check_fields(msg, spec)


# --- rig side -----------------------------------------------------------------------------------

@dataclass(frozen=True)
class ServerConfig:
    """How the rig side behaves (see the module doc and ``PROTOCOL.md``).

    ``limits`` are the server's safety limits (its ``watchdog_s`` is ignored: ``watchdog_s`` here
    is the real-time silence watchdog); ``token`` switches the HMAC challenge on.
    """

    pace: str = "lockstep"
    limits: SafetyLimits = SafetyLimits()
    watchdog_s: float = DEFAULT_WATCHDOG_S
    idle_timeout_s: float = DEFAULT_IDLE_TIMEOUT_S
    handshake_timeout_s: float = DEFAULT_HANDSHAKE_TIMEOUT_S
    stop_ramp_per_s: float = DEFAULT_STOP_RAMP_PER_S
    max_frame_bytes: int = MAX_FRAME_BYTES
    max_clients: int = DEFAULT_MAX_CLIENTS
    token: bytes | None = None

    def __post_init__(self) -> None:
        if self.pace not in PACES:
            raise RigParamError("pace", self.pace, f"one of {PACES}")
        for name in ("watchdog_s", "idle_timeout_s", "handshake_timeout_s"):
            v = getattr(self, name)
            if not (_is_number(v) and math.isfinite(v) and v > 0):
                raise RigParamError(name, v, "a finite time > 0", "s")
        if not (_is_number(self.stop_ramp_per_s) and self.stop_ramp_per_s > 0):
            raise RigParamError("stop_ramp_per_s", self.stop_ramp_per_s, "a rate > 0 (inf: at once)", "1/s")
        if self.token is not None and not self.token:
            raise RigParamError("token", "empty", "None or a non-empty shared secret")


class _Actuator:
    """The rig as the server drives it: duty clipped to [-1, 1], ramped toward 0 in the safe state."""

    def __init__(self, rig: Rig, ramp_per_step: float) -> None:
        self.rig = rig
        self.ramp_per_step = ramp_per_step
        self.applied = 0.0
        self.ramping = False
        self.supervisor: SafetySupervisor | None = None
        self.last: Sample | None = None

    @property
    def ts_s(self) -> float:
        return self.rig.ts_s

    @property
    def rig_id(self) -> str:
        return self.rig.rig_id

    def start(self, preload_n: float) -> Sample:
        sample = self.rig.start(preload_n)
        self.applied = float(sample.duty) if math.isfinite(sample.duty) else 0.0
        self.ramping = False
        self.last = sample
        return sample

    def step(self, duty: float) -> Sample:
        if self.ramping or (self.supervisor is not None and self.supervisor.tripped is not None):
            self.ramping = True
            a = self.applied
            duty = 0.0 if abs(a) <= self.ramp_per_step * (1 + 1e-9) else a - math.copysign(self.ramp_per_step, a)
        duty = min(max(duty, -1.0), 1.0)
        sample = self.rig.step(duty)
        self.applied = duty
        self.last = sample
        return sample

    def close(self) -> None:
        self.rig.close()


class _ClientGone(Exception):
    """The connection ended (normally or not)."""


class RigServer:
    """The rig side of the protocol: listens, authenticates, serves one controller and observers.

    Parameters
    ----------
    rig_factory : callable (setup dict) -> Rig
        Builds a fresh rig per controlling connection from the client's ``setup`` ({} if none). It
        refuses a setup by raising :class:`SetupRefused`, ``RigParamError`` or ``ValueError``.
    host, port : str, int
        Where to listen (127.0.0.1 unless told otherwise; port 0 picks a free port). A non-loopback
        address needs ``allow_remote=True`` and a ``token``.
    config : ServerConfig, optional
    allow_remote : bool
        Opt in to a non-loopback address.
    recorder : callable (topic, t_ns, message), optional
        Called (serialised, from the connection threads) with what the rig side saw and did:
        ``/rig_server/connections``, ``/rig_server/command`` (as received), ``/rig_server/sample``
        (every sample, also those of a safety ramp), ``/rig_server/events`` (safety stops).

    Raises
    ------
    RigError
        ``port_in_use`` / ``bind_failed``.
    RigParamError
        A non-loopback ``host`` without ``allow_remote`` and a token.
    """

    def __init__(self, rig_factory: RigFactory, host: str = "127.0.0.1", port: int = 0, *,
                 config: ServerConfig | None = None, allow_remote: bool = False,
                 recorder: Recorder | None = None) -> None:
        self.factory = rig_factory
        self.config = config if config is not None else ServerConfig()
        if not is_loopback(host):
            if not allow_remote:
                raise RigParamError("host", host, "a loopback address (127.0.0.1, ::1); serving on another "
                                    "address needs allow_remote (--allow-remote) and a shared token")
            if self.config.token is None:
                raise RigParamError("token", None, f"a shared token (--token-file or {TOKEN_ENV}) to serve on {host}")
        self._recorder = recorder
        self._record_lock = threading.Lock()
        self._control = threading.Lock()
        self._controller: _Connection | None = None
        self._observers: list[_Observer] = []
        self._observers_lock = threading.Lock()
        self._threads: list[threading.Thread] = []
        self.n_refused = 0
        self.listener = _bind(host, port)
        bound = self.listener.getsockname()
        self.host: str = bound[0]
        self.port: int = bound[1]

    @property
    def url(self) -> str:
        return format_url(self.host, self.port)

    def record(self, topic: str, message: Mapping[str, Any]) -> None:
        if self._recorder is None:
            return
        with self._record_lock:
            try:
                self._recorder(topic, time.time_ns(), message)
            except Exception:  # a full disk must not leave the rig uncontrolled
                logger.exception("recording %s failed", topic)

    def broadcast(self, message: Mapping[str, Any]) -> None:
        with self._observers_lock:
            observers = list(self._observers)
        for obs in observers:
            obs.offer(message)

    def serve_forever(self, stop_event: threading.Event | None = None, max_connections: int | None = None,
                      ready_callback: Callable[[str, int], None] | None = None) -> None:
        """Accept connections until ``stop_event`` is set or ``max_connections`` were accepted
        (then wait for them to end); each connection runs in its own thread."""
        stop = stop_event if stop_event is not None else threading.Event()
        try:
            logger.info("serving rigs on %s (%s)", self.url, self.config.pace)
            if ready_callback is not None:
                ready_callback(self.host, self.port)
            self.listener.settimeout(0.1)
            accepted = 0
            while not stop.is_set() and (max_connections is None or accepted < max_connections):
                try:
                    conn, addr = self.listener.accept()
                except TimeoutError:
                    continue
                except OSError as exc:
                    logger.warning("accept failed: %s", exc)
                    continue
                self._threads = [t for t in self._threads if t.is_alive()]
                peer = format_url(addr[0], addr[1]).removeprefix("tcp://")
                if len(self._threads) >= self.config.max_clients:
                    logger.warning("client %s refused: %d connections open", peer, len(self._threads))
                    self.n_refused += 1
                    conn.close()
                    continue
                accepted += 1
                conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                t = threading.Thread(target=self._handle, args=(conn, peer, stop), name=f"rig-client-{peer}",
                                     daemon=True)
                self._threads.append(t)
                t.start()
            for t in self._threads:
                while t.is_alive() and (max_connections is not None or not stop.is_set()):
                    t.join(0.1)
        finally:
            stop.set()
            self.listener.close()
            for t in self._threads:
                t.join(5.0)

    def _handle(self, sock: socket.socket, peer: str, stop: threading.Event) -> None:
        with sock:
            try:
                _Connection(self, sock, peer, stop).run()
            except Exception:  # a bug in a rig must not take the server down
                logger.exception("client %s: unexpected error; dropping it", peer)

    # --- the control slot ---------------------------------------------------------------------
    def take_control(self, conn: _Connection) -> bool:
        """True if ``conn`` is now the controller; False if another live client holds control."""
        if self._control.acquire(blocking=False):
            self._controller = conn
            return True
        holder = self._controller
        if holder is not None and not holder.alive():
            # the holder hung up and its thread is about to release: wait for that, briefly
            if self._control.acquire(timeout=1.0):
                self._controller = conn
                return True
        return False

    def release_control(self, conn: _Connection) -> None:
        if self._controller is conn:
            self._controller = None
            self._control.release()

    def add_observer(self, obs: _Observer) -> None:
        with self._observers_lock:
            self._observers.append(obs)

    def remove_observer(self, obs: _Observer) -> None:
        with self._observers_lock:
            if obs in self._observers:
                self._observers.remove(obs)


class _Observer:
    """A read-only connection: a bounded queue of frames, sent by the connection's own thread."""

    def __init__(self, maxsize: int = 4096) -> None:
        self.queue: queue.Queue[Mapping[str, Any]] = queue.Queue(maxsize)
        self.n_dropped = 0

    def offer(self, message: Mapping[str, Any]) -> None:
        try:
            self.queue.put_nowait(message)
        except queue.Full:
            self.n_dropped += 1


class _Connection:
    """One client connection on the rig side (runs in its own thread)."""

    def __init__(self, server: RigServer, sock: socket.socket, peer: str, stop: threading.Event) -> None:
        cfg = server.config
        self.server = server
        self.cfg = cfg
        self.sock = sock
        self.stream = FrameStream(sock, max_frame_bytes=cfg.max_frame_bytes, peer=f"client {peer}")
        self.peer = peer
        self.stop = stop
        self.role = "control"
        self.rig: Rig | None = None
        self.act: _Actuator | None = None
        self.sup: SafetySupervisor | None = None
        self.limits = cfg.limits
        self.watchdog_s = cfg.watchdog_s
        self.safe: SafetyAbort | None = None
        self.k = -1
        self.stats = {"n_commands": 0, "n_commands_missing": 0, "n_commands_late": 0}
        self.controlling = False
        self.lost = ""

    # --- plumbing -------------------------------------------------------------------------------
    def alive(self) -> bool:
        """False once the peer has hung up (peeks at the socket without consuming data or waiting)."""
        try:
            readable, _, _ = select.select([self.sock], [], [], 0)
            if not readable:
                return True
            return bool(self.sock.recv(1, socket.MSG_PEEK | socket.MSG_DONTWAIT))
        except (BlockingIOError, TimeoutError):
            return True
        except (OSError, ValueError):
            return False

    def _recv(self, timeout_s: float) -> dict[str, Any] | None:
        """Wait up to ``timeout_s`` in short slices (honouring the server's stop); type-checked."""
        deadline = time.monotonic() + timeout_s
        while True:
            if self.stop.is_set():
                self.lost = "the server is stopping"
                raise _ClientGone("server stopping")
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return None
            msg = self.stream.recv(min(remaining, 0.2))
            if msg is not None:
                check_client_frame(msg)
                return msg

    def _refuse(self, reason: str, message: str) -> NoReturn:
        logger.warning("client %s: %s: %s", self.peer, reason, message)
        self.lost = f"{reason}: {message}"
        self.server.record("/rig_server/connections", {"peer": self.peer, "role": self.role, "event": "refused",
                                                       "reason": reason, "detail": message})
        try:
            self.stream.send({"type": "error", "reason": reason, "message": message})
        except RigError:
            pass
        raise _ClientGone(reason)

    def _send(self, message: Mapping[str, Any]) -> None:
        """Send to the client; a client gone mid-session is not an error of the rig side."""
        try:
            self.stream.send(message)
        except RigError as exc:
            self.lost = str(exc)
            raise _ClientGone("connection_lost") from None

    def run(self) -> None:
        try:
            self._handshake()
            if self.role == "observer":
                self._observe()
            else:
                self._session()
        except _ClientGone:
            pass
        except RigError as exc:
            if exc.reason in ("bad_frame", "oversized_frame"):
                logger.warning("client %s misbehaved (%s): %s; dropping it", self.peer, exc.reason, exc)
                self.server.record("/rig_server/connections", {"peer": self.peer, "role": self.role,
                                                               "event": "refused", "reason": exc.reason,
                                                               "detail": str(exc)})
                try:
                    self.stream.send({"type": "error", "reason": exc.reason, "message": str(exc)})
                except RigError:
                    pass
            else:
                logger.warning("client %s: %s: %s", self.peer, exc.reason, exc)
            self.lost = str(exc)
        finally:
            self._release()

    def _release(self) -> None:
        try:
            if self.controlling and self.k >= 0 and self.safe is None:
                # the session ended mid-experiment (lost client, refused frame, server stop): safe state
                self._go_safe("connection_lost", f"the session ended without close: {self.lost or 'unknown'}")
        except Exception:
            logger.exception("safe stop of client %s's rig failed", self.peer)
        finally:
            if self.rig is not None:
                try:
                    self.rig.close()
                except Exception:
                    logger.exception("closing the rig of client %s failed", self.peer)
                self.rig = None
            if self.controlling:
                self.controlling = False
                self.server.release_control(self)
        self.server.record("/rig_server/connections", {"peer": self.peer, "role": self.role, "event": "closed",
                                                       "reason": "", "detail": ""})

    # --- handshake ------------------------------------------------------------------------------
    def _handshake(self) -> None:
        cfg = self.cfg
        deadline = time.monotonic() + cfg.handshake_timeout_s
        hello = self._recv(cfg.handshake_timeout_s)
        if hello is None:
            self._refuse("timeout", f"no hello within {cfg.handshake_timeout_s} s")
        if hello["type"] != "hello" or hello.get("protocol") != PROTOCOL_NAME:
            self._refuse("bad_handshake", f"expected a {PROTOCOL_NAME} hello, got type {hello['type']!r}")
        if hello.get("version") != PROTOCOL_VERSION:
            self._refuse("version_mismatch",
                         f"client speaks version {hello.get('version')!r}, server {PROTOCOL_VERSION}")
        role = hello.get("role", "control")
        if role not in ROLES:
            self._refuse("bad_handshake", f"role must be one of {ROLES}, got {str(role)[:40]!r}")
        self.role = str(role)
        if cfg.token is not None:
            self._authenticate(cfg.token, deadline)
        if "limits" in hello:
            try:
                self.limits = tighten(cfg.limits, hello["limits"])
            except RigParamError as exc:
                self._refuse("bad_request", f"limits: {exc}")
            if self.limits.watchdog_s is not None:
                self.watchdog_s = min(self.watchdog_s, self.limits.watchdog_s)
        self.server.record("/rig_server/connections", {"peer": self.peer, "role": self.role, "event": "connected",
                                                       "reason": "", "detail": json.dumps(hello.get("setup", {}))})
        welcome = {"type": "welcome", "protocol": PROTOCOL_NAME, "version": PROTOCOL_VERSION, "role": self.role,
                   "pace": cfg.pace, "max_frame_bytes": cfg.max_frame_bytes, "channels": CHANNEL_UNITS,
                   "limits": limits_message(replace(self.limits, watchdog_s=None)), "watchdog_s": self.watchdog_s,
                   "idle_timeout_s": cfg.idle_timeout_s, "stop_ramp_per_s": _finite_or_none(cfg.stop_ramp_per_s)}
        if self.role == "observer":
            self.stream.send(welcome)
            logger.info("observer %s connected", self.peer)
            return
        if not self.server.take_control(self):
            self._refuse("busy", "another client controls the rig; connect with role 'observer' to watch")
        self.controlling = True
        setup = hello.get("setup", {})
        try:
            rig = self.server.factory(setup)
        except (RigError, ValueError, TypeError) as exc:
            self._refuse("setup_refused", f"the rig refused setup {setup!r}: {exc}")
        self.rig = rig
        ts = float(rig.ts_s)
        self.act = _Actuator(rig, self.cfg.stop_ramp_per_s * ts)
        lim = self.limits
        self.sup = SafetySupervisor(self.act, force_max_n=lim.force_max_n, pressure_max_pa=lim.pressure_max_pa,
                                    stroke_min_m=lim.stroke_min_m, stroke_max_m=lim.stroke_max_m,
                                    force_min_n=lim.force_min_n, watchdog_s=None, monitor=False)
        self.act.supervisor = self.sup
        self.stream.send(welcome | {"rig_id": rig.rig_id, "ts_s": ts})
        logger.info("client %s controls rig %s (setup %s, %s)", self.peer, rig.rig_id, setup, cfg.pace)

    def _authenticate(self, token: bytes, deadline: float) -> None:
        nonce = secrets.token_hex(32)
        self.stream.send({"type": "challenge", "nonce": nonce, "algorithm": "hmac-sha256"})
        reply = self._recv(max(deadline - time.monotonic(), 0.001))
        if reply is None:
            self._refuse("unauthorized", f"no auth within {self.cfg.handshake_timeout_s} s")
        if reply["type"] != "auth":
            self._refuse("unauthorized", f"expected auth, got {reply['type']!r}")
        if not hmac.compare_digest(str(reply["mac"]).encode(), auth_mac(token, nonce).encode()):
            self._refuse("unauthorized", "wrong token")

    # --- observers ------------------------------------------------------------------------------
    def _observe(self) -> None:
        obs = _Observer()
        self.server.add_observer(obs)
        try:
            while not self.stop.is_set():
                try:
                    message = obs.queue.get(timeout=0.05)
                except queue.Empty:
                    message = None
                if message is not None:
                    self._send(message)
                if not self.alive():
                    raise _ClientGone("observer left")
                msg = self.stream.recv(0.01) if self._readable() else None
                if msg is not None:
                    check_client_frame(msg)
                    if msg["type"] == "close":
                        self._send({"type": "bye", "stats": {"n_dropped": obs.n_dropped}})
                        raise _ClientGone("closed")
                    self._refuse("bad_request", f"an observer may only close, not {msg['type']!r}")
        finally:
            self.server.remove_observer(obs)

    def _readable(self) -> bool:
        try:
            return bool(select.select([self.sock], [], [], 0)[0])
        except (OSError, ValueError):
            return False

    # --- the controlling session ---------------------------------------------------------------
    def _emit(self, sample: Sample, *, held: bool = False, safe: bool = False, to_client: bool = True,
              **extra: Any) -> None:
        msg = sample_message(sample, held=held, **extra)
        if safe:
            msg["safe"] = True
        self.server.record("/rig_server/sample", {"k": int(sample.k), "held": held, "safe": safe,
                                                  "breach": bool(extra.get("breach", False)), "peer": self.peer}
                           | {name: float(getattr(sample, name)) for name in _CHANNELS})
        self.server.broadcast(msg)
        if to_client:
            self._send(msg)

    def _event(self, kind: str, detail: str, k: int) -> None:
        self.server.record("/rig_server/events", {"kind": kind, "detail": detail, "k": int(k), "peer": self.peer})

    def _start(self, msg: dict[str, Any]) -> None:
        assert self.sup is not None and self.act is not None and self.rig is not None
        if self.safe is not None:
            self._refuse("safe_state", f"the rig is in the safe state after {self.safe.reason}; reconnect")
        preload = float(msg["preload_n"])
        try:
            sample = self.sup.start(preload)
        except SafetyAbort as abort:
            self._stopped(abort)
            return
        except Exception as exc:
            self._refuse("rig_error", f"start({preload}) failed: {exc}")
        self.k = 0
        extra: dict[str, Any] = {}
        eq = getattr(self.rig, "equilibrium_duty", None)
        if _is_number(eq) and math.isfinite(eq):
            extra["equilibrium_duty"] = float(eq)
        self._emit(sample, **extra)

    def _close(self) -> NoReturn:
        if self.rig is not None:
            self.rig.close()
            self.rig = None
        if self.controlling:
            self.controlling = False
            self.server.release_control(self)  # before bye: the next client may connect at once
        self._send({"type": "bye", "stats": dict(self.stats)})
        logger.info("client %s closed the session (%s)", self.peer, self.stats)
        raise _ClientGone("closed")

    def _apply(self, duty: float, held: bool) -> None:
        assert self.sup is not None
        try:
            sample = self.sup.step(duty)
        except SafetyAbort as abort:
            self._stopped(abort)
            return
        except Exception as exc:  # RigError, or a rig's own failure (OSError, a bug): the safe state
            self._go_safe("rig_error", f"step({duty}) failed: {exc}")
            self._refuse("rig_error", f"step({duty}) failed: {exc}")
        self.k = sample.k
        self._emit(sample, held=held)

    def _stopped(self, abort: SafetyAbort) -> None:
        """The supervisor tripped (it has stepped once, ramping): report, record, and ramp on."""
        assert self.sup is not None
        if self.sup.breach_sample is not None:
            self._emit(self.sup.breach_sample, to_client=False, breach=True)
        self._enter_safe(abort)
        if self.sup.stop_sample is not None:
            self.k = self.sup.stop_sample.k
            self._emit(self.sup.stop_sample, safe=True)
        if self.cfg.pace == "lockstep":
            self._ramp_to_zero()

    def _enter_safe(self, abort: SafetyAbort) -> None:
        self.safe = abort
        self._event(abort.reason, abort.detail, abort.k)
        frame = {"type": "safety_stop", "reason": abort.reason, "detail": abort.detail, "k": int(abort.k)}
        self.server.broadcast(frame)
        self._send(frame)

    def _go_safe(self, reason: str, detail: str) -> None:
        """A stop the rig side decides itself (watchdog, lost client): ramp to 0 now, sample by sample."""
        assert self.act is not None
        if self.safe is not None or self.k < 0:
            return
        logger.warning("client %s: safety stop at sample %d: %s: %s", self.peer, self.k + 1, reason, detail)
        self.act.ramping = True
        self.safe = SafetyAbort(reason, detail, self.k + 1)
        self._event(reason, detail, self.k + 1)
        frame = {"type": "safety_stop", "reason": reason, "detail": detail, "k": self.k + 1}
        self.server.broadcast(frame)
        try:
            self.stream.send(frame)
        except RigError:
            pass
        self._ramp_to_zero(to_client=False)

    def _ramp_step(self, *, to_client: bool = True) -> None:
        assert self.act is not None
        try:
            sample = self.act.step(0.0)
        except Exception as exc:  # the rig may be broken; the stop still stands
            logger.error("safe stop: the rig refused a ramp step: %s", exc)
            self._event("safe_stop_failed", str(exc), self.k + 1)
            self.act.applied = 0.0
            return
        self.k = sample.k
        self._emit(sample, safe=True, to_client=to_client)
        if self.act.applied == 0.0:
            self._event("safe_state", "duty ramped to 0", sample.k)

    def _ramp_to_zero(self, *, to_client: bool = True) -> None:
        assert self.act is not None
        clocked = self.cfg.pace == "realtime"
        while self.act.applied != 0.0:
            if clocked:
                time.sleep(float(self.act.ts_s))
            try:
                self._ramp_step(to_client=to_client)
            except _ClientGone:
                to_client = False

    def _session(self) -> None:
        cfg = self.cfg
        while True:
            if cfg.pace == "realtime" and self.k >= 0 and self.safe is None:
                self._realtime_loop()
            msg = self._recv(cfg.idle_timeout_s)
            if msg is None:
                self._go_safe("watchdog", f"no command for {cfg.idle_timeout_s} s (idle timeout)")
                self._refuse("timeout", f"no request within {cfg.idle_timeout_s} s")
            kind = msg["type"]
            if kind == "start":
                self._start(msg)
            elif kind == "close":
                self._close()
            elif kind == "command" and self.safe is not None:
                if cfg.pace == "realtime":
                    self._record_command(msg, ignored=True)
                    continue
                self._refuse("safe_state", f"the rig is in the safe state after {self.safe.reason}")
            elif kind == "command" and self.k >= 0:
                self._record_command(msg)
                if msg["k"] != self.k:
                    self._refuse("bad_sequence", f"command for period {msg['k']!r}, expected {self.k}")
                self.stats["n_commands"] += 1
                self._apply(float(msg["duty"]), held=False)
            elif kind == "command":
                self._refuse("bad_request", "command before start")
            else:
                self._refuse("bad_request", f"unexpected message type {kind!r}")

    def _record_command(self, msg: Mapping[str, Any], *, late: bool = False, ignored: bool = False) -> None:
        self.server.record("/rig_server/command", {"k": int(msg["k"]), "duty": float(msg["duty"]),
                                                   "late": late, "ignored": ignored, "peer": self.peer})

    def _realtime_loop(self) -> None:
        """Clocked at 1/Ts: wait for command k until the period ends, else hold; silence trips the watchdog."""
        assert self.act is not None
        ts = float(self.act.ts_s)
        n_watchdog = max(1, math.ceil(self.watchdog_s / ts - 1e-9))
        next_tick = time.monotonic() + ts
        n_silent = 0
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
                    n_silent = 0
                elif kind == "command":
                    seq = msg["k"]
                    if self.safe is not None:
                        self._record_command(msg, ignored=True)
                        continue
                    if seq < self.k:
                        self._record_command(msg, late=True)
                        self.stats["n_commands_late"] += 1
                        continue
                    self._record_command(msg)
                    if seq != self.k:
                        self._refuse("bad_sequence", f"command for period {seq!r}, expected {self.k}")
                    duty = float(msg["duty"])
                    self.stats["n_commands"] += 1
                else:
                    self._refuse("bad_request", f"unexpected message type {kind!r}")
            wait = next_tick - time.monotonic()
            if wait > 0:
                time.sleep(wait)
            if self.safe is not None:
                if self.act.applied == 0.0:
                    return  # safe state reached: wait for close (or the idle timeout) in _session
                self._ramp_step()
            elif duty is None:
                self.stats["n_commands_missing"] += 1
                n_silent += 1
                if n_silent >= n_watchdog:
                    self._watchdog_trip(n_silent * ts)
                else:
                    self._apply(self.act.applied, held=True)
            else:
                n_silent = 0
                self._apply(duty, held=False)
            next_tick += ts
            if next_tick < time.monotonic():  # fell behind by more than a period: re-anchor
                next_tick = time.monotonic() + ts

    def _watchdog_trip(self, silent_s: float) -> None:
        assert self.act is not None
        detail = f"no command for {silent_s:.3f} s (watchdog {self.watchdog_s} s)"
        logger.warning("client %s: safety stop at sample %d: watchdog: %s", self.peer, self.k + 1, detail)
        self.act.ramping = True
        self._enter_safe(SafetyAbort("watchdog", detail, self.k + 1))
        self._ramp_step()


def _finite_or_none(v: float) -> float | None:
    return float(v) if math.isfinite(v) else None


def _bind(host: str, port: int) -> socket.socket:
    sock = socket.socket(socket.AF_INET6 if ":" in host else socket.AF_INET, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        sock.bind((host, port))
    except OSError as exc:
        sock.close()
        if exc.errno == errno.EADDRINUSE:
            raise RigError(f"cannot serve on {format_url(host, port)}: the port is already in use "
                           "(another server running? choose another port or 0)", reason="port_in_use") from None
        raise RigError(f"cannot serve on {format_url(host, port)}: {exc}", reason="bind_failed") from None
    sock.listen(socket.SOMAXCONN)
    return sock


def serve(rig_factory: RigFactory, host: str = "127.0.0.1", port: int = 0, *, pace: str = "lockstep",
          stop_event: threading.Event | None = None, max_connections: int | None = None,
          ready_callback: Callable[[str, int], None] | None = None, idle_timeout_s: float = DEFAULT_IDLE_TIMEOUT_S,
          max_frame_bytes: int = MAX_FRAME_BYTES, limits: SafetyLimits | Mapping[str, Any] | None = None,
          watchdog_s: float = DEFAULT_WATCHDOG_S, handshake_timeout_s: float = DEFAULT_HANDSHAKE_TIMEOUT_S,
          stop_ramp_per_s: float = DEFAULT_STOP_RAMP_PER_S, max_clients: int = DEFAULT_MAX_CLIENTS,
          token: bytes | None = None, allow_remote: bool = False, recorder: Recorder | None = None) -> None:
    """Serve rigs over TCP until ``stop_event`` is set or ``max_connections`` connections were accepted.

    See :class:`RigServer` and :class:`ServerConfig` for the parameters; ``limits`` is a
    :class:`~workbench.rig.safety.SafetyLimits` or a mapping of its fields (default: only the
    non-finite check).
    """
    lim = SafetyLimits() if limits is None else (limits if isinstance(limits, SafetyLimits)
                                                 else SafetyLimits.from_mapping(limits))
    config = ServerConfig(pace=pace, limits=lim, watchdog_s=watchdog_s, idle_timeout_s=idle_timeout_s,
                          handshake_timeout_s=handshake_timeout_s, stop_ramp_per_s=stop_ramp_per_s,
                          max_frame_bytes=max_frame_bytes, max_clients=max_clients, token=token)
    server = RigServer(rig_factory, host, port, config=config, allow_remote=allow_remote, recorder=recorder)
    server.serve_forever(stop_event, max_connections, ready_callback)


class ServerThread:
    """Run :func:`serve` in a daemon thread (tests, benchmarks, ``workbench rig serve``).

    ``start()`` returns once the server listens (or raises its bind error); ``url`` is then
    ``tcp://host:port``. Use as a context manager to stop it on exit. Keyword arguments go to
    :func:`serve`.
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
        return format_url(self.host, self.port)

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
    token : bytes or str, optional
        Shared secret for a server that challenges (default: ``WORKBENCH_RIG_TOKEN`` if set).
    limits : mapping, optional
        Safety limits to ask of the rig side (it only ever tightens its own with them).

    Attributes
    ----------
    n_late : int
        Samples for which the server held the last duty because our command came too late, plus
        stale samples received out of order (real-time pace).
    n_missing : int
        Samples never received (gaps in the sequence numbers).
    server_stats : dict or None
        The server's counters from its ``bye`` frame, after ``close``.
    server_limits : dict
        The rig side's effective limits (from ``welcome``; ``None`` = check off).

    Every failure (connection refused or lost, garbage, oversized frame, error frame, timeout)
    raises ``RigError`` with a ``reason``; the rig is unusable afterwards. A ``safety_stop`` from
    the rig side raises :class:`~workbench.rig.base.SafetyAbort` (again on every later ``step``).
    """

    def __init__(self, url_or_host: str, port: int | None = None, *, timeout_s: float = 5.0,
                 setup: Mapping[str, Any] | None = None, max_frame_bytes: int = MAX_FRAME_BYTES,
                 token: bytes | str | None = None, limits: Mapping[str, float] | None = None) -> None:
        self.host, self.port = parse_url(url_or_host, port)
        if not (math.isfinite(timeout_s) and timeout_s > 0):
            raise RigParamError("timeout_s", timeout_s, "a finite time > 0 s")
        self.timeout_s = float(timeout_s)
        self.setup = dict(setup or {})
        self.n_late = 0
        self.n_missing = 0
        self.server_stats: dict[str, Any] | None = None
        self.server_limits: dict[str, Any] = {}
        self.url = format_url(self.host, self.port)
        self._token = token.encode() if isinstance(token, str) else token
        if self._token is None:
            self._token = load_token()
        self._k = -1
        self._closed = False
        self._broken: RigError | None = None
        self._tripped: SafetyAbort | None = None
        self._equilibrium_duty: float | None = None
        try:
            sock = socket.create_connection((self.host, self.port), timeout=self.timeout_s)
        except OSError as exc:
            raise RigError(f"cannot connect to rig server {self.url}: {exc}", reason="connection_refused") from None
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        self._stream = FrameStream(sock, max_frame_bytes=max_frame_bytes, peer=f"rig server {self.url}")
        hello: dict[str, Any] = {"type": "hello", "protocol": PROTOCOL_NAME, "version": PROTOCOL_VERSION,
                                 "role": "control", "setup": self.setup}
        if limits:
            hello["limits"] = {k: float(v) for k, v in limits.items()}
        self._send(hello)
        welcome = self._expect("welcome", "challenge")
        if welcome["type"] == "challenge":
            welcome = self._answer(welcome)
        try:
            self._ts_s = float(welcome["ts_s"])
            self._rig_id = str(welcome["rig_id"])
            self.channels = dict(welcome["channels"])
            self.pace = str(welcome.get("pace", "lockstep"))
            self.server_limits = dict(welcome.get("limits") or {})
            version = welcome["version"]
        except (KeyError, TypeError, ValueError) as exc:
            self._fail(RigError(f"welcome frame lacks {exc}", reason="bad_frame"))
        if version != PROTOCOL_VERSION:
            self._fail(RigError(f"server speaks protocol version {version}, client {PROTOCOL_VERSION}",
                                reason="version_mismatch"))
        missing = [c for c in _CHANNELS if c not in self.channels]
        if missing:
            self._fail(RigError(f"server rig lacks channels {missing}", reason="bad_frame"))

    def _answer(self, challenge: dict[str, Any]) -> dict[str, Any]:
        nonce = challenge.get("nonce")
        if not isinstance(nonce, str) or not nonce.isascii():
            self._fail(RigError("challenge frame without a nonce", reason="bad_frame"))
        if self._token is None:
            self._fail(RigError(f"rig server {self.url} asks for a token: pass token= or set {TOKEN_ENV}",
                                reason="unauthorized"))
        self._send({"type": "auth", "mac": auth_mac(self._token, nonce)})
        return self._expect("welcome")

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
        self._equilibrium_duty = float(eq) if _is_number(eq) else None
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
                    if msg is None or msg["type"] in ("bye", "error"):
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
        if self._tripped is not None:
            raise self._tripped
        if self._broken is not None:
            raise RigError(f"NetworkRig is unusable after an earlier failure: {self._broken}",
                           reason=self._broken.reason)

    def _fail(self, exc: RigError) -> NoReturn:
        self._broken = exc
        try:
            self._stream.sock.close()
        except (OSError, AttributeError):
            pass
        raise exc

    def _send(self, message: dict[str, Any]) -> None:
        try:
            self._stream.send(message)
        except RigError as exc:
            self._fail(exc)

    def _expect(self, *kinds: str) -> dict[str, Any]:
        try:
            msg = self._stream.recv(self.timeout_s)
        except RigError as exc:
            self._fail(exc)
        if msg is None:
            self._fail(RigError(f"no {kinds[0]} from {self.url} within {self.timeout_s} s", reason="timeout"))
        if msg["type"] == "error":
            self._fail(RigError(f"rig server error: {msg.get('reason')}: {msg.get('message')}",
                                reason=str(msg.get("reason", "server_error"))))
        if msg["type"] == "safety_stop":
            k = msg.get("k")
            self._tripped = SafetyAbort(str(msg.get("reason", "safety_stop")),
                                        f"rig side: {msg.get('detail', '')}", k if _is_int(k) else self._k + 1)
            raise self._tripped
        if msg["type"] not in kinds:
            self._fail(RigError(f"expected a {' or '.join(kinds)} frame, got {msg['type']!r}", reason="bad_frame"))
        return msg

    def _sample(self, msg: dict[str, Any]) -> Sample:
        try:
            return sample_from_message(msg)
        except RigError as exc:
            self._fail(exc)

    def __enter__(self) -> NetworkRig:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class RigObserver:
    """A read-only connection: the rig side's sample stream (``role: "observer"``).

    ``recv(timeout_s)`` returns the next ``sample`` / ``safety_stop`` frame as a dict, or None.
    """

    def __init__(self, url_or_host: str, port: int | None = None, *, timeout_s: float = 5.0,
                 token: bytes | str | None = None) -> None:
        host, port_ = parse_url(url_or_host, port)
        self.url = format_url(host, port_)
        tok = token.encode() if isinstance(token, str) else token
        tok = tok if tok is not None else load_token()
        try:
            sock = socket.create_connection((host, port_), timeout=timeout_s)
        except OSError as exc:
            raise RigError(f"cannot connect to rig server {self.url}: {exc}", reason="connection_refused") from None
        self._stream = FrameStream(sock, peer=f"rig server {self.url}")
        self._stream.send({"type": "hello", "protocol": PROTOCOL_NAME, "version": PROTOCOL_VERSION,
                           "role": "observer"})
        reply = self._stream.recv(timeout_s)
        if reply is not None and reply["type"] == "challenge" and tok is not None:
            self._stream.send({"type": "auth", "mac": auth_mac(tok, str(reply.get("nonce", "")))})
            reply = self._stream.recv(timeout_s)
        if reply is None or reply["type"] != "welcome":
            sock.close()
            reason = str(reply.get("reason", "bad_handshake")) if reply is not None else "timeout"
            raise RigError(f"observer handshake with {self.url} failed: {reply}", reason=reason)
        self.welcome = reply

    def recv(self, timeout_s: float | None = 1.0) -> dict[str, Any] | None:
        return self._stream.recv(timeout_s)

    def close(self) -> None:
        try:
            self._stream.sock.close()
        except OSError:
            pass

    def __enter__(self) -> RigObserver:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
