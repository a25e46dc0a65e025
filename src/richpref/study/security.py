"""The study server's protections, as small reusable pieces that :mod:`richpref.study.web` installs.

* :class:`SecurityMiddleware` (pure ASGI, outermost): a Host allowlist against DNS rebinding
  (400), a request body limit checked on ``Content-Length`` and on the streamed body (413),
  a JSON body nested deeper than :data:`MAX_NESTING` levels refused (422), and the security
  headers on every response (CSP, ``X-Frame-Options``,
  ``X-Content-Type-Options``, ``Referrer-Policy``; ``Cache-Control: no-store`` on the admin
  pages, the exports and the API).
* :class:`LoginThrottle`: admin login throttling per client address (429 with
  ``Retry-After`` and a growing back-off), consulted *before* the slow scrypt check.
* :class:`CsrfGuard` and :func:`same_origin`: CSRF protection of the state-changing admin
  routes (an HMAC token in the admin page's forms, and Origin/Referer against the Host).
* :func:`validation_error_handler`: 422 bodies that keep ``loc``/``msg``/``type`` and never
  echo the input; :func:`error_responses` declares the real error bodies in the OpenAPI
  schema.
* :func:`neutralise_formulas`: CSV cells that a spreadsheet would run as formulas, defused.

(One piece a little above 500 lines: each protection is small and stands alone, and the
middleware, the throttle and the CSRF guard share the request's view of host and origin.)
"""

from __future__ import annotations

import hashlib
import hmac
import itertools
import json
import re
import secrets
import threading
import time
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass
from urllib.parse import urlsplit

import pandas as pd
from fastapi import Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from pydantic import BaseModel, ConfigDict
from starlette.types import ASGIApp, Message, Receive, Scope, Send

from richpref.study.config import FREE_TEXT

DEFAULT_ALLOWED_HOSTS = ("127.0.0.1", "localhost", "::1")
"""The Host names served when ``create_app`` is given none: this machine's loopback names."""
MAX_BODY = 64 * 1024
"""The largest request body accepted, in bytes (the longest real one is a few hundred)."""
CONTENT_SECURITY_POLICY = (
    "default-src 'self'; script-src 'self'; style-src 'self'; img-src 'self' data:; "
    "object-src 'none'; frame-ancestors 'none'; form-action 'self'; base-uri 'none'"
)
SECURITY_HEADERS = {
    "content-security-policy": CONTENT_SECURITY_POLICY,
    "x-frame-options": "DENY",
    "x-content-type-options": "nosniff",
    # Not no-referrer: with it, browsers send `Origin: null` on same-origin form posts.
    "referrer-policy": "same-origin",
    "cross-origin-opener-policy": "same-origin",
}
NO_STORE_PREFIXES = ("/admin", "/api/")
"""Paths whose responses (participant state, admin pages, exports) no cache may keep."""
MAX_NESTING = 32
"""The deepest a JSON request body may nest arrays and objects (the real ones nest 2 deep).

Deeper documents are valid JSON, but Python's parser gives up on them somewhere past a
thousand levels, which FastAPI would answer with a 400 no schema can describe; they get a
422 naming the limit instead (:func:`json_depth`)."""
FORMULA_PREFIXES = ("=", "+", "-", "@", "\t", "\r")
"""How a CSV cell starts when a spreadsheet may run it as a formula (OWASP's list)."""
_MAX_ERRORS = 20
_MAX_TEXT = 200
_JSON_STRING = re.compile(rb'"(?:[^"\\]|\\.)*"')  # a JSON string, escapes included
_NOT_BRACKETS = bytes(range(256)).translate(None, b"[]{}")


# --------------------------------------------------------------------------------- hosts
def split_host(value: str) -> tuple[str, int | None] | None:
    """Splits a ``Host`` header (``name``, ``name:port``, ``[v6]:port``) into name and port.

    Returns:
        ``(name, port)`` with the name lower-cased, without brackets or a trailing dot, and
        ``port`` None when absent; None when the value is not a host.
    """
    value = value.strip().lower()
    port: str | None = None
    if value.startswith("["):
        name, bracket, rest = value[1:].partition("]")
        if not bracket or (rest and not rest.startswith(":")):
            return None
        port = rest[1:] if rest else None
    elif value.count(":") == 1:
        name, _, port = value.partition(":")
    else:
        name = value  # a name, or a bare IPv6 address (not valid in Host, but harmless)
    name = name.rstrip(".")
    if not name or any(c in name for c in "/?#@ \\"):
        return None
    if port is None:
        return name, None
    if not port.isdigit() or not 0 < int(port) < 65536:
        return None
    return name, int(port)


def normalise_hosts(hosts: Iterable[str]) -> frozenset[str]:
    """Host names as :class:`SecurityMiddleware` compares them (``[::1]`` and ``::1`` alike).

    Raises:
        ValueError: for an entry that is not a host name (a port is allowed and ignored).
    """
    names = set()
    for host in hosts:
        host = host.strip()
        if host.count(":") > 1 and not host.startswith("["):
            host = f"[{host}]"  # a bare IPv6 address such as ::1
        parsed = split_host(host)
        if parsed is None:
            raise ValueError(f"not a host name: {host!r}")
        names.add(parsed[0])
    return frozenset(names)


# ---------------------------------------------------------------------------- middleware
class SecurityMiddleware:
    """Host allowlist, body size limit and security headers, as one pure ASGI middleware.

    Requests are checked in this order: a ``Host`` outside ``allowed_hosts`` (any port) gets
    400; a body over ``max_body`` bytes gets 413, from its ``Content-Length`` before any of it
    is read, or while the body streams in (chunked requests); both are answered here without
    reaching the app. The whole body (at most ``max_body`` bytes) is read before the app
    runs and handed on as one message. Every response, the app's and these, gets
    :data:`SECURITY_HEADERS`; responses under :data:`NO_STORE_PREFIXES` also get
    ``Cache-Control: no-store``. An exception in the app before its response started is
    answered with a JSON 500 carrying the same headers, then re-raised for the server's log.

    Args:
        app: the ASGI app to protect.
        allowed_hosts: the Host names served (see :func:`normalise_hosts`).
        max_body: the largest request body accepted, in bytes.
    """

    def __init__(
        self, app: ASGIApp, *, allowed_hosts: Iterable[str], max_body: int = MAX_BODY
    ) -> None:
        self.app = app
        self.allowed_hosts = normalise_hosts(allowed_hosts)
        self.max_body = max_body

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        """Checks one request and adds the headers to its response (see the class)."""
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        path = scope.get("path", "")
        no_store = path.startswith(NO_STORE_PREFIXES)
        started = False

        async def send_with_headers(message: Message) -> None:
            nonlocal started
            if message["type"] == "http.response.start":
                started = True
                message = dict(message)
                message["headers"] = _with_security_headers(message.get("headers", []), no_store)
            await send(message)

        headers = _headers(scope)
        parsed = split_host(headers.get("host", ""))
        if parsed is None or parsed[0] not in self.allowed_hosts:
            await _send_json(send_with_headers, 400, "this server does not serve that Host.")
            return
        length = headers.get("content-length")
        if length is not None and (not length.strip().isdigit()):
            await _send_json(send_with_headers, 400, "invalid Content-Length.")
            return
        if length is not None and int(length) > self.max_body:
            await _send_json(send_with_headers, 413, self._too_large())
            return
        messages: list[Message] = []
        size = 0
        while True:
            message = await receive()
            messages.append(message)
            if message["type"] != "http.request":
                break  # a disconnect: the app sees it
            size += len(message.get("body", b""))
            if size > self.max_body:
                await _send_json(send_with_headers, 413, self._too_large())
                return
            if not message.get("more_body", False):
                break
        body = b"".join(m.get("body", b"") for m in messages if m["type"] == "http.request")
        replay = [{"type": "http.request", "body": body, "more_body": False}]
        if messages[-1]["type"] != "http.request":
            replay = [messages[-1]]

        is_json = "json" in headers.get("content-type", "") and scope.get("method") == "POST"
        if is_json and json_depth(body) > MAX_NESTING:
            await _send_json(send_with_headers, 422, _too_deep())
            return

        async def receive_buffered() -> Message:
            return replay.pop() if replay else await receive()

        try:
            await self.app(scope, receive_buffered, send_with_headers)
        except Exception:
            if not started:
                await _send_json(send_with_headers, 500, "internal server error.")
            raise

    def _too_large(self) -> str:
        return f"request body too large (at most {self.max_body} bytes)."


def _too_deep() -> str:
    return (
        f"the JSON body nests deeper than {MAX_NESTING} levels; the study's requests nest "
        "at most 2 deep."
    )


def _headers(scope: Scope) -> dict[str, str]:
    return {k.decode("latin-1").lower(): v.decode("latin-1") for k, v in scope["headers"]}


def _with_security_headers(headers, no_store: bool) -> list[tuple[bytes, bytes]]:
    extra = dict(SECURITY_HEADERS) | ({"cache-control": "no-store"} if no_store else {})
    kept = [(k, v) for k, v in headers if k.decode("latin-1").lower() not in extra]
    return kept + [(k.encode(), v.encode()) for k, v in extra.items()]


async def _send_json(send: Send, status: int, detail: str) -> None:
    body = json.dumps({"detail": detail}).encode()
    headers = [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode())]
    if status == 413:
        headers.append((b"connection", b"close"))
    await send({"type": "http.response.start", "status": status, "headers": headers})
    await send({"type": "http.response.body", "body": body})


def json_depth(body: bytes) -> int:
    """How deep ``body``, a JSON document, nests arrays and objects (``0`` for a scalar).

    Brackets inside strings are not counted. A malformed document gets some number: the
    parser that reads it afterwards says what is wrong with it.
    """
    brackets = _JSON_STRING.sub(b"", body).translate(None, _NOT_BRACKETS)
    steps = (1 if b in b"[{" else -1 for b in brackets)
    return max(itertools.accumulate(steps, initial=0))


# ------------------------------------------------------------------------------ throttle
@dataclass
class _Failures:
    count: int
    first: float
    locked_until: float


class LoginThrottle:
    """Failed admin logins per client address, in memory (per server process).

    After ``free_failures`` failures within ``window`` seconds the address is locked out
    for ``lockout`` seconds; each further failure doubles that, up to ``max_lockout``.
    While locked out, every attempt, even with the right password, is refused without
    checking it (so the slow scrypt never runs). A success resets the address; a quiet
    ``window`` after the last lockout forgets it.
    Thread-safe (FastAPI runs the admin check in a thread pool); at most ``max_clients``
    addresses are tracked (the oldest forgotten first).

    Args:
        free_failures: the failures that lead to the first lockout.
        window: seconds within which failures add up.
        lockout: the first lockout, in seconds.
        max_lockout: the longest lockout, in seconds.
        clock: monotonic seconds (replaceable in tests).
        max_clients: the most addresses remembered.
    """

    def __init__(
        self,
        *,
        free_failures: int = 5,
        window: float = 600.0,
        lockout: float = 5.0,
        max_lockout: float = 900.0,
        clock: Callable[[], float] = time.monotonic,
        max_clients: int = 10_000,
    ) -> None:
        self.free_failures, self.window = free_failures, window
        self.lockout, self.max_lockout = lockout, max_lockout
        self.clock, self.max_clients = clock, max_clients
        self._failures: dict[str, _Failures] = {}
        self._lock = threading.Lock()

    def retry_after(self, client: str) -> float:
        """Seconds until ``client`` may try again (0 when it may try now)."""
        with self._lock:
            entry = self._failures.get(client)
            return 0.0 if entry is None else max(0.0, entry.locked_until - self.clock())

    def failure(self, client: str) -> float:
        """Records a failed login of ``client``; returns the lockout it now has, in seconds."""
        now = self.clock()
        with self._lock:
            entry = self._failures.get(client)
            if entry is None or now - max(entry.first, entry.locked_until) > self.window:
                entry = _Failures(0, now, 0.0)
            entry.count += 1
            excess = entry.count - self.free_failures
            if excess >= 0:
                entry.locked_until = now + min(self.max_lockout, self.lockout * 2.0**excess)
            self._failures.pop(client, None)
            self._failures[client] = entry  # most recent last
            while len(self._failures) > self.max_clients:
                del self._failures[next(iter(self._failures))]
            return max(0.0, entry.locked_until - now)

    def success(self, client: str) -> None:
        """Forgets ``client``'s failures (a correct password)."""
        with self._lock:
            self._failures.pop(client, None)


def client_address(request: Request) -> str:
    """The address that :class:`LoginThrottle` counts for ``request`` (its TCP peer)."""
    return request.client.host if request.client else "unknown"


# ---------------------------------------------------------------------------------- CSRF
class CsrfGuard:
    """CSRF tokens for the admin forms: ``issued.hmac`` under a per-server secret.

    A token is valid for ``max_age`` seconds and only for the server process (or the
    ``secret``) that issued it; a restart means reloading the admin page.

    Args:
        secret: the HMAC key (default: 32 random bytes).
        max_age: how long a token stays valid, in seconds.
        clock: wall-clock seconds (replaceable in tests).
    """

    FIELD = "csrf_token"
    """The form field that carries the token."""

    def __init__(
        self,
        secret: bytes | None = None,
        *,
        max_age: float = 12 * 3600,
        clock: Callable[[], float] = time.time,
    ) -> None:
        self._secret = secret or secrets.token_bytes(32)
        self.max_age, self.clock = max_age, clock

    def _mac(self, issued: str) -> str:
        message = f"richpref-study-admin-csrf:{issued}".encode()
        return hmac.new(self._secret, message, hashlib.sha256).hexdigest()

    def token(self) -> str:
        """A fresh token, to embed in a form as the hidden field :attr:`FIELD`."""
        issued = str(int(self.clock()))
        return f"{issued}.{self._mac(issued)}"

    def valid(self, token: str | None) -> bool:
        """Whether ``token`` was issued by this guard and has not expired (constant time)."""
        if not token or len(token) > 100:
            return False
        issued, _, mac = token.partition(".")
        if not issued.isdigit():
            return False
        if not hmac.compare_digest(mac.encode(), self._mac(issued).encode()):
            return False
        return 0 <= self.clock() - int(issued) <= self.max_age


def same_origin(headers: Mapping[str, str]) -> bool:
    """Whether a request's ``Origin`` (or, absent or ``null``, its ``Referer``) is its Host.

    Ports are compared too, a scheme's default port (80, 443) standing for none. A request
    with neither header is not same-origin (browsers send ``Origin`` on every POST).
    """
    source = headers.get("origin")
    if not source or source.strip() == "null":
        source = headers.get("referer")
    host = split_host(headers.get("host", ""))
    if not source or host is None:
        return False
    try:
        url = urlsplit(source.strip())
        port = url.port
    except ValueError:
        return False
    if url.scheme not in ("http", "https") or not url.hostname:
        return False
    default = 443 if url.scheme == "https" else 80
    return (url.hostname.rstrip("."), port or default) == (host[0], host[1] or default)


# ------------------------------------------------------------------------- error bodies
class ErrorBody(BaseModel):
    """Every error the server answers itself: ``{"detail": message}``."""

    model_config = ConfigDict(extra="forbid")

    detail: str


class ValidationIssue(BaseModel):
    """One reason a request was invalid (pydantic's error, without the input)."""

    model_config = ConfigDict(extra="forbid")

    loc: list[str | int]
    msg: str
    type: str


class ValidationErrorBody(BaseModel):
    """A 422: the validation issues (at most 20), or the study's message for a bad value."""

    model_config = ConfigDict(extra="forbid")

    detail: list[ValidationIssue] | str


_DESCRIPTIONS = {
    303: "Done: back to the admin page.",
    400: "The Host header is not one this server serves, or the request is malformed.",
    401: "Admin credentials missing or wrong.",
    403: "Cross-site request or missing CSRF token refused.",
    404: "Unknown participant, token or export.",
    409: "Not the participant's current item, or a changed answer.",
    413: f"Request body over {MAX_BODY} bytes.",
    422: "Invalid request: the validation issues, or the study's message (a JSON body "
    f"nested deeper than {MAX_NESTING} levels included).",
    429: "Too many failed admin logins from this address: wait Retry-After seconds.",
    503: "No admin password is set.",
}


def error_responses(*codes: int) -> dict[int | str, dict]:
    """OpenAPI ``responses`` for these error statuses, with the bodies really sent."""
    responses: dict[int | str, dict] = {}
    for code in codes:
        if code == 303:
            responses[code] = {"description": _DESCRIPTIONS[code], "content": {}}
        elif code == 422:
            responses[code] = {"description": _DESCRIPTIONS[code], "model": ValidationErrorBody}
        else:
            responses[code] = {"description": _DESCRIPTIONS[code], "model": ErrorBody}
        if code == 429:
            responses[code]["headers"] = {
                "Retry-After": {"description": "seconds to wait", "schema": {"type": "integer"}}
            }
    return responses


def _short(value: object) -> str | int:
    if isinstance(value, int) and not isinstance(value, bool):
        return value
    text = str(value)
    return text if len(text) <= _MAX_TEXT else text[: _MAX_TEXT - 1] + "…"


PATTERN_MESSAGES = {
    FREE_TEXT: "must not hold control characters such as U+0000 (tab and line breaks are "
    "fine): remove them and send it again."
}
"""What a pattern of the request schema means, for the 422 of a value that misses it."""


def _message(issue: dict) -> str:
    """An issue's message: pydantic's, or what a pattern means where it is one of ours."""
    pattern = (issue.get("ctx") or {}).get("pattern")
    if issue.get("type") == "string_pattern_mismatch" and pattern in PATTERN_MESSAGES:
        return PATTERN_MESSAGES[pattern]
    return str(issue.get("msg", ""))


def validation_error_handler(_request: Request, error: Exception) -> JSONResponse:
    """A 422 with each issue's ``loc``, ``msg`` and ``type``: never the input, never huge.

    Field names in ``loc`` (an unknown field can be any key) and messages are cut to 200
    characters, and at most 20 issues are listed.
    """
    issues = error.errors() if isinstance(error, RequestValidationError) else []
    detail = [
        {
            "loc": [_short(part) for part in issue.get("loc", ())],
            "msg": str(_short(_message(issue))),
            "type": str(_short(issue.get("type", ""))),
        }
        for issue in issues[:_MAX_ERRORS]
    ]
    return JSONResponse({"detail": detail}, status_code=422)


# ---------------------------------------------------------------------------------- CSV
def neutralise_formulas(frame: pd.DataFrame) -> pd.DataFrame:
    """A copy of ``frame`` whose text cells cannot run as spreadsheet formulas.

    A string cell starting with ``=``, ``+``, ``-``, ``@``, a tab or a carriage return gets
    a leading ``'`` (which spreadsheets show as text). Numbers, timestamps and missing
    values are kept as they are. For CSV only: Parquet exports stay exact.
    """

    def defuse(value: object) -> object:
        if isinstance(value, str) and value.startswith(FORMULA_PREFIXES):
            return "'" + value
        return value

    out = frame.copy()
    for column in out.columns:
        if pd.api.types.is_object_dtype(out[column]) or pd.api.types.is_string_dtype(out[column]):
            out[column] = out[column].map(defuse, na_action="ignore")
    return out
