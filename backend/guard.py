"""The station's front door (an ASGI middleware): Host, Origin, body size and JSON depth, before any route runs.

- Host: only names of this station are served.  A page on another site that
  rebinds its own DNS name to 127.0.0.1 reaches the port, but its requests carry
  its name in Host, so they are refused (400).  Accepted: localhost and the
  loopback addresses, the configured host, this machine's names, the address
  the connection actually arrived on (the lab IP with --host 0.0.0.0), and
  `allowed_hosts` from the settings.
- Origin: a browser names the page that sent a request.  A state-changing
  request or a WebSocket from a page of another origin is refused (403), so a
  web page the operator happens to have open cannot use the station, token or no.
- Size: a declared Content-Length over the route's limit is refused (413)
  before one byte is read; an undeclared (chunked) body is counted as it
  arrives and cut off at the limit.  Small bodies are buffered here, and a JSON
  body nested deeper than MAX_JSON_DEPTH is refused (422) before any parser
  recursion; the diagnosis upload is passed through unbuffered and streamed to
  disk by its route, which enforces the same limit while reading.
"""
from __future__ import annotations

import json
import re
import socket
from urllib.parse import urlsplit

import numpy as np

MAX_BODY_BYTES = 256_000            # every JSON/YAML request body (a 1000-waypoint mission is ~90 kB)
STREAMED_BODY_BYTES = {("POST", "/api/diagnose"): 200_000_000}   # routes that stream their body themselves
MAX_JSON_DEPTH = 32
SAFE_METHODS = ("GET", "HEAD", "OPTIONS")
LOOPBACK_NAMES = {"localhost", "127.0.0.1", "::1", "[::1]"}
WILDCARDS = {"0.0.0.0", "::", ""}

_JSON_STRING = re.compile(rb'"(?:[^"\\]|\\.)*"', re.S)
_NOT_BRACKETS = bytes(sorted(set(range(256)) - set(b"[]{}")))


def json_depth(body: bytes) -> int:
    """Deepest nesting of [ and { outside strings, in linear time and without recursion."""
    br = _JSON_STRING.sub(b'""', body).translate(None, _NOT_BRACKETS)
    if not br:
        return 0
    a = np.frombuffer(br, np.uint8)
    return int(np.cumsum(np.where((a == ord("[")) | (a == ord("{")), 1, -1)).max())


def too_deep(body: bytes) -> str | None:
    d = json_depth(body)
    return f"JSON nested {d} levels deep; at most {MAX_JSON_DEPTH}" if d > MAX_JSON_DEPTH else None


def _host_name(hostport: str) -> str:
    hostport = hostport.strip().lower()
    if hostport.startswith("["):
        return hostport[: hostport.find("]") + 1]
    return hostport.rsplit(":", 1)[0] if hostport.count(":") == 1 else hostport


def station_names(settings) -> set[str]:
    names = set(LOOPBACK_NAMES)
    if settings.host not in WILDCARDS:
        names.add(settings.host.lower())
    for n in (socket.gethostname(), socket.getfqdn()):
        if n:
            names.add(n.lower())
    names.update(h.lower() for h in getattr(settings, "allowed_hosts", []) or [])
    return names


def refusal(names: set[str], origins: set[str], host: str, origin: str | None, arrived_on: str,
            websocket: bool, method: str = "GET") -> tuple[int, str] | None:
    """(status, why) when a request must be refused for its Host or Origin (see the module doc), else None.

    The console's front door and the 3D view's port (backend/view3d.py) judge alike."""
    name = _host_name(host)
    if not host or (name not in names and name.strip("[]") != arrived_on):
        return 400, (f"Host '{host[:100]}' is not this station: use its address, or add the name to "
                     "allowed_hosts in the server settings")
    if origin is not None and (websocket or method not in SAFE_METHODS):
        o = origin.strip().lower().rstrip("/")
        if o not in origins and urlsplit(o).netloc != host.strip().lower():
            return 403, (f"cross-origin request from '{origin[:100]}' refused: the console's own page may "
                         "send commands, other pages may not")
    return None


class Guard:
    def __init__(self, app, settings):
        self.app = app
        self.settings = settings
        self.names = station_names(settings)
        self.origins = {o.lower().rstrip("/") for o in getattr(settings, "allowed_origins", []) or []}

    async def __call__(self, scope, receive, send):
        if scope["type"] not in ("http", "websocket"):
            return await self.app(scope, receive, send)
        headers = {k.decode("latin-1").lower(): v.decode("latin-1") for k, v in scope.get("headers", [])}
        host = headers.get("host", "")
        server = scope.get("server") or ("", None)
        arrived_on = str(server[0] or "").lower()
        method = scope.get("method", "GET")
        no = refusal(self.names, self.origins, host, headers.get("origin"), arrived_on,
                     scope["type"] == "websocket", method)
        if no is not None:
            return await self._refuse(scope, receive, send, *no)
        if scope["type"] == "websocket" or method in SAFE_METHODS:
            return await self.app(scope, receive, send)
        limit = STREAMED_BODY_BYTES.get((method, scope.get("path", "").rstrip("/")))
        streamed = limit is not None
        limit = limit or MAX_BODY_BYTES
        declared = headers.get("content-length")
        if declared is not None:
            if not declared.strip().isdigit():
                return await self._refuse(scope, receive, send, 400, "Content-Length is not a number")
            if int(declared) > limit:
                return await self._refuse(scope, receive, send, 413, f"request body of {declared} bytes; at most {limit}")
        if streamed:
            return await self.app(scope, receive, send)
        body, more = bytearray(), True
        while more:
            msg = await receive()
            if msg["type"] == "http.disconnect":
                return
            body += msg.get("body", b"")
            more = msg.get("more_body", False)
            if len(body) > limit:
                return await self._refuse(scope, receive, send, 413, f"request body larger than {limit} bytes")
        ctype = headers.get("content-type", "").split(";")[0].strip().lower()
        if ctype in ("", "application/json") or ctype.endswith("+json"):
            why = too_deep(bytes(body))
            if why:
                return await self._refuse(scope, receive, send, 422, [{"loc": ["body"], "msg": why, "type": "value_error"}])
        sent = False

        async def replay():
            nonlocal sent
            if sent:
                return await receive()
            sent = True
            return {"type": "http.request", "body": bytes(body), "more_body": False}

        return await self.app(scope, replay, send)

    @staticmethod
    async def _refuse(scope, receive, send, status: int, detail) -> None:
        if scope["type"] == "websocket":
            # a close before accept answers the handshake with 403 (ASGI)
            await receive()
            await send({"type": "websocket.close", "code": 1008, "reason": str(detail)[:120]})
            return
        body = json.dumps({"detail": detail}).encode()
        await send({"type": "http.response.start", "status": status,
                    "headers": [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode())]})
        await send({"type": "http.response.body", "body": body})
