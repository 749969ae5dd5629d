"""Serving the studio: bind (loopback unless allowed otherwise), print the URL with its token, run uvicorn."""

from __future__ import annotations

import logging
import secrets
import socket
from collections.abc import Callable
from pathlib import Path

from workbench.pipelines.errors import PipelineError
from workbench.rig.net import is_loopback  # the rig server's rule: localhost, 127.0.0.0/8, ::1

log = logging.getLogger(__name__)


def studio_url(host: str, port: int, token: str) -> str:
    shown = f"[{host}]" if ":" in host else host
    return f"http://{shown}:{port}/?token={token}"


def bind(host: str, port: int, *, allow_remote: bool = False) -> socket.socket:
    """A listening socket on ``host:port`` (0: a free port); a non-loopback host needs ``allow_remote``."""
    if not is_loopback(host) and not allow_remote:
        raise PipelineError(f"--host {host} is not a loopback address: serving the studio to the network "
                            "needs --allow-remote (anyone who has the URL's token can then use the store)")
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    sock = socket.socket(family, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        sock.bind((host, port))
    except OSError as exc:
        sock.close()
        raise PipelineError(f"cannot listen on {host}:{port}: {exc.strerror or exc}") from None
    sock.listen(64)
    return sock


def serve(store_root: Path, *, host: str = "127.0.0.1", port: int = 0, allow_remote: bool = False,
          ready: Callable[[str], None] | None = None, token: str | None = None, family: str = "paper",
          spec: str = "paper", controller: str = "paper") -> None:
    """Run the studio until interrupted; ``ready(url)`` is called once the socket listens. The
    shaping view opens ``family``, ``spec`` and ``controller`` (see :func:`create_app`)."""
    import uvicorn

    from workbench.pipelines.studio.app import create_app

    token = token or secrets.token_urlsafe(24)
    app = create_app(store_root, token, family=family, spec=spec, controller=controller)  # bad files: before binding
    sock = bind(host, port, allow_remote=allow_remote)
    actual = sock.getsockname()[1]
    config = uvicorn.Config(app, log_level="warning", access_log=False, lifespan="off")
    server = uvicorn.Server(config)
    if ready is not None:
        ready(studio_url(host, actual, token))
    server.run(sockets=[sock])
