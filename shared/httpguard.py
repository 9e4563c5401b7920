"""What the HTTP services (the solver's REST API, the web server) put in front of every route:
request body limits and CORS.

- :class:`BodyLimit` refuses a body over its route's limit with 413 before any route or form
  parser holds it: at once when ``Content-Length`` declares too much, and while it streams in
  otherwise (chunked uploads), so an upload can never fill memory or the disk.
- :func:`add_cors`: cross-origin access only for the configured origins (the ``origins``
  setting); by default none, so a page on another site can neither read the APIs nor send them
  the operator token (the browser's preflight is refused with 400).
- :class:`CountAnswers`: every answer of 400 and above counted by status (``http.401``,
  ``http.413``, …) for the service's status, so bad input is visible, not only refused.
- :func:`add_validation_errors`: a body or parameter that fails validation is a 422 listing
  where and why, without echoing the input back (a NaN or an infinity in it would make the
  answer itself invalid JSON, a 500).
"""
from __future__ import annotations

import json
from typing import Sequence

from fastapi import FastAPI, HTTPException, Request

from .metrics import Counters
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse


class BodyTooLarge(HTTPException):
    """Raised from the request's ``receive`` when a streamed body passes its limit (a 413)."""

    def __init__(self, limit: int):
        super().__init__(413, f"request body over the {limit} byte limit")
        self.limit = limit


class BodyLimit:
    """ASGI middleware: at most ``default`` bytes of request body, or the limit of the first
    ``(path prefix, limit)`` in ``routes`` that matches."""

    def __init__(self, app, default: int, routes: Sequence[tuple[str, int]] = ()):
        self.app = app
        self.default = default
        self.routes = tuple(routes)

    def limit_for(self, path: str) -> int:
        return next((limit for prefix, limit in self.routes if path.startswith(prefix)), self.default)

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)
        limit = self.limit_for(scope.get("path", ""))
        declared = dict(scope.get("headers") or ()).get(b"content-length", b"")
        if declared.isdigit() and int(declared) > limit:
            return await _refuse(send, limit, int(declared))
        received = 0
        started = False

        async def guarded_receive():
            nonlocal received
            msg = await receive()
            if msg.get("type") == "http.request":
                received += len(msg.get("body", b""))
                if received > limit:
                    raise BodyTooLarge(limit)
            return msg

        async def tracked_send(msg):
            nonlocal started
            if msg.get("type") == "http.response.start":
                started = True
            await send(msg)

        try:
            await self.app(scope, guarded_receive, tracked_send)
        except BodyTooLarge:
            if not started:                     # normally the app already answered 413 itself
                await _refuse(send, limit, received)


async def _refuse(send, limit: int, size: int) -> None:
    body = json.dumps({"detail": f"request body of {size} bytes is over the {limit} byte limit"}).encode()
    await send({"type": "http.response.start", "status": 413,
                "headers": [(b"content-type", b"application/json"), (b"content-length", str(len(body)).encode()),
                            (b"connection", b"close")]})
    await send({"type": "http.response.body", "body": body})


class CountAnswers:
    """ASGI middleware: counts the answers of 400 and above by status into ``counters``."""

    def __init__(self, app, counters: Counters):
        self.app = app
        self.counters = counters

    async def __call__(self, scope, receive, send):
        if scope["type"] != "http":
            return await self.app(scope, receive, send)

        async def counted_send(msg):
            if msg.get("type") == "http.response.start" and msg.get("status", 200) >= 400:
                self.counters.inc(f"http.{msg['status']}")
            await send(msg)

        await self.app(scope, receive, counted_send)


def guard(app: FastAPI, origins: Sequence[str], default: int, routes: Sequence[tuple[str, int]] = ()) -> Counters:
    """Everything above on ``app``: answers counted (outermost), CORS, body limits, validation
    errors. Returns the counters of refused requests."""
    counters = Counters()
    app.add_middleware(BodyLimit, default=default, routes=routes)
    add_cors(app, origins)
    app.add_middleware(CountAnswers, counters=counters)
    add_validation_errors(app)
    return counters


def add_cors(app: FastAPI, origins: Sequence[str]) -> None:
    """Allow cross-origin requests from ``origins`` only (exact ``scheme://host[:port]``)."""
    from fastapi.middleware.cors import CORSMiddleware

    app.add_middleware(CORSMiddleware, allow_origins=list(origins), allow_credentials=False,
                       allow_methods=["GET", "POST", "PUT", "DELETE", "PATCH"],
                       allow_headers=["Authorization", "Content-Type"], max_age=600)


def add_validation_errors(app: FastAPI) -> None:
    """422 answers to invalid requests: ``{"detail": [{"loc", "msg"}, …]}`` (at most 10)."""

    @app.exception_handler(RequestValidationError)
    async def _invalid(request: Request, exc: RequestValidationError):
        return JSONResponse({"detail": [{"loc": [str(x) for x in e.get("loc", ())], "msg": str(e.get("msg", ""))[:200]}
                                        for e in exc.errors()[:10]]}, status_code=422)
