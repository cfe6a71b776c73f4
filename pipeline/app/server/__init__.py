"""``mastaim serve WS``: the local picking and review page on a workspace (SPEC §14).

``session`` answers everything (pick, judge, aim, preview, save, build the
sheet) on the workspace; ``api`` is its HTTP API (FastAPI, OpenAPI at
``/openapi.json``); ``static/`` is the page (plain JavaScript, no third-party
code, nothing fetched from the network); ``day_targets`` is the targets file
the page writes inside the workspace; ``traverse_view`` the traverse the station
belongs to (station switcher, path, earlier targets, the hand-over).

May import: anything below ``pipeline.app`` (stages, tools, the core); the rest of the app only through
:mod:`pipeline.app.day` and, for the traverse, :mod:`pipeline.app.traverse_handoff` (the verb's hand-off).
"""

from __future__ import annotations

import ipaddress
import socket
from pathlib import Path

from pipeline.errors import BadInput


def is_loopback(host: str) -> bool:
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return host == "localhost"


def serve(ws: str | Path, host: str = "127.0.0.1", port: int = 8765, announce=print, log_level: str = "warning",
          traverse: str | Path | None = None) -> None:
    """Validate the workspace (and the traverse: ``traverse``, else the one its day was run with), bind
    ``host:port`` (0: a free port), announce the URL, serve until interrupted."""
    import uvicorn

    from .api import create_app
    from .session import Session
    from .traverse_view import TraverseView

    session = Session(ws)
    tv = TraverseView.of(session.root, traverse)
    family = socket.AF_INET6 if ":" in host else socket.AF_INET
    sock = socket.socket(family, socket.SOCK_STREAM)
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    try:
        sock.bind((host, port))
    except OSError as exc:
        sock.close()
        raise BadInput(f"cannot listen on {host}:{port}: {exc.strerror or exc}", field="--host/--port") from None
    sock.listen(64)
    bound = sock.getsockname()[1]
    shown = f"[{host}]" if family == socket.AF_INET6 else host
    if not is_loopback(host):
        announce(f"warning: listening on {host}, not loopback: whoever reaches it can write this workspace")
    announce(f"mastaim serve: station {session.station_id}, workspace {session.root}")
    if tv is not None:
        announce(f"traverse {tv.folder}: stations {', '.join(s.id for s in tv.traverse().stations)}")
    announce(f"serving on http://{shown}:{bound}/  (API: http://{shown}:{bound}/openapi.json; Ctrl-C stops)")
    config = uvicorn.Config(create_app(session, tv), log_level=log_level, access_log=False)
    server = uvicorn.Server(config)
    try:
        server.run(sockets=[sock])
    except KeyboardInterrupt:  # Ctrl-C is how the page stops (uvicorn re-raises it after its shutdown): exit 0
        pass
    finally:
        sock.close()
