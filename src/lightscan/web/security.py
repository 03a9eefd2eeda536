"""The studio's guards: the access token, the request-size limit and paths confined to the scans folder."""

from __future__ import annotations

import hmac
import json
import re
from pathlib import Path
from typing import Any
from urllib.parse import parse_qs, urlsplit

from lightscan._core.errors import InputError

__all__ = ["LOOPBACK_HOSTS", "NAME_PATTERN", "TOKEN_HEADER", "GuardMiddleware", "check_name", "confined_path"]

#: Header that carries the access token (the query parameter ``token`` works too).
TOKEN_HEADER = "x-lightscan-token"
#: Names of scans, calibrations and uploads: letters, digits, ``_ - .``, not starting with a dot.
NAME_PATTERN = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.\-]{0,63}")

#: Host names of a server on a loopback address.
LOOPBACK_HOSTS = frozenset({"127.0.0.1", "localhost", "::1"})

Scope = dict[str, Any]


def check_name(name: Any, what: str) -> str:
    """``name`` if it is a valid scan / file name, else :class:`InputError` naming ``what``.

    Raises
    ------
    InputError
        Not a string matching :data:`NAME_PATTERN` (1-64 letters, digits, ``_``, ``-``, ``.``,
        not starting with a dot or containing ``..``).
    """
    if not isinstance(name, str) or not NAME_PATTERN.fullmatch(name) or ".." in name:
        raise InputError(
            f"{what}: expected 1-64 letters, digits, '_', '-' or '.' (not starting with '.', no '..'), got {name!r}"
        )
    return name


def confined_path(root: Path, relative: str, what: str) -> Path:
    """``root / relative`` resolved, refused unless it stays inside ``root``.

    Raises
    ------
    InputError
        An absolute path, or one that leaves ``root`` (``..``, symbolic links pointing out).
    """
    base = root.resolve()
    if not isinstance(relative, str) or relative.startswith(("/", "\\")) or "\x00" in relative:
        raise InputError(f"{what}: expected a path relative to the scans folder, got {relative!r}")
    target = (base / relative).resolve()
    if not target.is_relative_to(base):
        raise InputError(f"{what}: expected a path inside the scans folder, got {relative!r}, which leaves it")
    return target


def _host_name(netloc: str) -> str:
    """The host of ``host[:port]`` or ``[v6]:port``, lower case."""
    netloc = netloc.strip().lower()
    if netloc.startswith("["):
        return netloc[1 : netloc.find("]")] if "]" in netloc else netloc
    return netloc.rsplit(":", 1)[0] if netloc.count(":") == 1 else netloc


async def _send_json(send: Any, status: int, detail: str) -> None:
    body = json.dumps({"detail": detail}).encode()
    await send(
        {
            "type": "http.response.start",
            "status": status,
            "headers": [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode())],
        }
    )
    await send({"type": "http.response.body", "body": body})


class GuardMiddleware:
    """ASGI middleware: the token on every HTTP request and WebSocket, and the body-size limit.

    Parameters
    ----------
    app : ASGI app
    token : str or None
        When set, each request must carry it in the ``X-Lightscan-Token`` header or the
        ``token`` query parameter; others get 401 (a WebSocket is closed with code 4401).
    max_request_bytes : int
        Bodies above it get 413, whether announced by ``Content-Length`` or streamed.
    allowed_hosts : set of str, optional
        Host names the ``Host`` header may name (400 otherwise), and the only origins a
        browser may send a changing request (POST, ...) from (403 otherwise). A server on
        127.0.0.1 without a token allows the loopback names only, so that neither a web
        page elsewhere (cross-site requests) nor a name re-bound to 127.0.0.1 (DNS
        rebinding) reaches it. ``None``: any host.
    """

    def __init__(
        self, app: Any, *, token: str | None, max_request_bytes: int, allowed_hosts: frozenset[str] | None = None
    ) -> None:
        self.app = app
        self.token = token
        self.max_request_bytes = max_request_bytes
        self.allowed_hosts = allowed_hosts

    def _host_problem(self, scope: Scope) -> tuple[int, str] | None:
        if self.allowed_hosts is None:
            return None
        headers = {k.decode("latin-1").lower(): v.decode("latin-1") for k, v in scope.get("headers", [])}
        host = _host_name(headers.get("host", ""))
        if host not in self.allowed_hosts:
            return 400, f"Host: expected one of {sorted(self.allowed_hosts)}, got {headers.get('host', '')!r}"
        origin = headers.get("origin")
        if origin is not None and scope.get("method", "GET") not in ("GET", "HEAD", "OPTIONS"):
            origin_host = _host_name(urlsplit(origin).netloc) if "://" in origin else origin
            if origin_host not in self.allowed_hosts:
                return 403, f"Origin: expected a page of this studio, got a request from {origin!r}"
        return None

    def _token_ok(self, scope: Scope) -> bool:
        if self.token is None:
            return True
        given: str | None = None
        for key, value in scope.get("headers", []):
            if key.decode("latin-1").lower() == TOKEN_HEADER:
                given = value.decode("latin-1")
        if given is None:
            query = parse_qs(scope.get("query_string", b"").decode("latin-1"))
            values = query.get("token")
            given = values[0] if values else None
        return given is not None and hmac.compare_digest(given.encode(), self.token.encode())

    async def __call__(self, scope: Scope, receive: Any, send: Any) -> None:
        kind = scope["type"]
        if kind == "websocket":
            if not self._token_ok(scope):
                await receive()  # the websocket.connect message
                await send({"type": "websocket.close", "code": 4401, "reason": "missing or wrong token"})
                return
            await self.app(scope, receive, send)
            return
        if kind != "http":
            await self.app(scope, receive, send)
            return
        problem = self._host_problem(scope)
        if problem is not None:
            await _send_json(send, *problem)
            return
        if not self._token_ok(scope):
            await _send_json(
                send,
                401,
                f"token: expected the access token in the {TOKEN_HEADER!r} header or the 'token' query parameter, "
                "got none or a wrong one",
            )
            return
        limit = self.max_request_bytes
        for key, value in scope.get("headers", []):
            if key == b"content-length":
                try:
                    announced = int(value)
                except ValueError:
                    await _send_json(send, 400, f"Content-Length: expected an integer, got {value.decode()!r}")
                    return
                if announced > limit:
                    await _send_json(
                        send, 413, f"request body: expected at most {limit} bytes, got {announced} (Content-Length)"
                    )
                    return
        # read the body first (streamed bodies have no Content-Length), then hand it on
        chunks: list[bytes] = []
        seen = 0
        while True:
            message = await receive()
            if message["type"] != "http.request":
                return  # the client went away
            body = message.get("body", b"")
            seen += len(body)
            if seen > limit:
                await _send_json(send, 413, f"request body: expected at most {limit} bytes, got more (streamed)")
                return
            chunks.append(body)
            if not message.get("more_body", False):
                break
        replayed = False

        async def replay() -> Any:
            nonlocal replayed
            if not replayed:
                replayed = True
                return {"type": "http.request", "body": b"".join(chunks), "more_body": False}
            return await receive()

        await self.app(scope, replay, send)
