"""What keeps the service up when left running: a body size limit, a deadline for the body to
arrive, and an optional bearer token on the API routes (ASGI middlewares, outside the routes)."""

from __future__ import annotations

import asyncio
import hmac
import time
from collections.abc import Awaitable, Callable

from starlette.exceptions import HTTPException
from starlette.responses import JSONResponse

DRAIN_FACTOR = 4
"""A refused body is read (and dropped) up to this many times the size limit before the answer."""
API_ROUTES = ("/grasps", "/experts")
"""The routes a ``--token`` guards; the page, its files, ``/health`` and the docs stay open."""

CLOSE = {"Connection": "close"}
"""Sent with a refusal that may leave part of the body unread: the connection ends with it."""

App = Callable[..., Awaitable[None]]


async def drain(receive: Callable, seen: int, limit: int, timeout_s: float) -> None:
    """Read and drop the rest of a request body: up to ``limit`` bytes in all (``seen`` so far)
    and ``timeout_s`` seconds (or the :class:`BodyDeadline`), so a client still sending gets the
    answer, not a reset."""
    try:
        async with asyncio.timeout(timeout_s):
            while seen <= limit:
                message = await receive()
                seen += len(message.get("body", b""))
                if message["type"] != "http.request" or not message.get("more_body", False):
                    return
    except (TimeoutError, HTTPException):  # HTTPException: the body's deadline passed
        return


class BodyLimit:
    """A request body over ``max_bytes`` is answered 413.

    The rest of the body is read and dropped first (up to :data:`DRAIN_FACTOR` times the limit),
    so that a client still sending gets the answer instead of a broken connection.
    """

    def __init__(self, app: App, max_bytes: int, timeout_s: float):
        self.app, self.max_bytes, self.timeout_s = app, max_bytes, timeout_s

    async def __call__(self, scope: dict, receive: Callable, send: Callable) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        declared = dict(scope["headers"]).get(b"content-length", b"0")
        if declared.isdigit() and int(declared) > self.max_bytes:
            await drain(receive, 0, DRAIN_FACTOR * self.max_bytes, self.timeout_s)
            await JSONResponse({"error": self._message()}, 413, CLOSE)(scope, receive, send)
            return
        seen = 0

        async def limited() -> dict:
            nonlocal seen
            message = await receive()
            seen += len(message.get("body", b""))
            if seen > self.max_bytes:
                if message.get("more_body", False):
                    await drain(receive, seen, DRAIN_FACTOR * self.max_bytes, self.timeout_s)
                raise HTTPException(413, self._message(), CLOSE)
            return message

        await self.app(scope, limited, send)

    def _message(self) -> str:
        return f"request larger than the limit of {self.max_bytes} bytes (--max-request-mb)"


class BodyDeadline:
    """The whole request body must arrive within ``timeout_s`` of the request's start, else 408.

    A client that sends slowly or stops halfway so holds no worker thread (the body is read on
    the event loop before any is taken) and never a scoring thread, and its connection is
    closed at the deadline. The arrival time is kept as ``request.state.arrived``
    (``time.perf_counter``).
    """

    def __init__(self, app: App, timeout_s: float):
        self.app, self.timeout_s = app, timeout_s

    async def __call__(self, scope: dict, receive: Callable, send: Callable) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        scope.setdefault("state", {})["arrived"] = time.perf_counter()
        deadline = asyncio.get_running_loop().time() + self.timeout_s
        complete = False

        async def timed() -> dict:
            nonlocal complete
            if complete:  # after the body: waiting for a disconnect is not the client's delay
                return await receive()
            try:
                async with asyncio.timeout_at(deadline):
                    message = await receive()
            except TimeoutError:
                raise HTTPException(408, self._message(), CLOSE) from None
            complete = message["type"] != "http.request" or not message.get("more_body", False)
            return message

        await self.app(scope, timed, send)

    def _message(self) -> str:
        return f"request body not received within {self.timeout_s:g} s (--body-timeout)"


class BearerToken:
    """The :data:`API_ROUTES` need ``Authorization: Bearer TOKEN``; missing or wrong is 401."""

    def __init__(self, app: App, token: str, max_bytes: int, timeout_s: float):
        self.app, self.expected = app, f"Bearer {token}".encode()
        self.max_bytes, self.timeout_s = max_bytes, timeout_s

    async def __call__(self, scope: dict, receive: Callable, send: Callable) -> None:
        if scope["type"] != "http" or scope["path"].rstrip("/") not in API_ROUTES:
            await self.app(scope, receive, send)
            return
        given = dict(scope["headers"]).get(b"authorization")
        if given is not None and hmac.compare_digest(given, self.expected):
            await self.app(scope, receive, send)
            return
        await drain(receive, 0, self.max_bytes, self.timeout_s)
        why = "missing" if given is None else "wrong"
        message = f"{why} API token: send 'Authorization: Bearer TOKEN' (the service's --token)"
        headers = {"WWW-Authenticate": 'Bearer realm="ecnn"', **CLOSE}
        await JSONResponse({"error": message}, 401, headers=headers)(scope, receive, send)
