"""The operator token: ``Authorization: Bearer <token>`` on every mutating route.

Compared in constant time; never logged. With no token configured, mutating routes are refused
(a show always has one: ``ez3d up`` makes one when ``EZ3D_TOKEN`` is unset).
"""
from __future__ import annotations

import hmac
import secrets

from fastapi import Header, HTTPException, Query, status


def new_token() -> str:
    return secrets.token_urlsafe(24)


def check(expected: str | None, given: str | None) -> bool:
    if not expected or not given:
        return False
    return hmac.compare_digest(expected.encode(), given.encode())


def bearer(authorization: str | None) -> str | None:
    if authorization and authorization[:7].lower() == "bearer ":
        return authorization[7:].strip()
    return None


def require_token(expected: str | None):
    """A FastAPI dependency that refuses requests without the operator token (401)."""

    def dependency(authorization: str | None = Header(default=None, include_in_schema=False)) -> None:
        if not check(expected, bearer(authorization)):
            raise HTTPException(status.HTTP_401_UNAUTHORIZED, "operator token required (Authorization: Bearer …)",
                                headers={"WWW-Authenticate": "Bearer"})

    return dependency


def require_token_query(expected: str | None):
    """Like :func:`require_token`, also accepting ``?token=`` (for pages and WebSockets)."""

    def dependency(authorization: str | None = Header(default=None, include_in_schema=False),
                   token: str | None = Query(default=None, include_in_schema=False)) -> None:
        if not (check(expected, bearer(authorization)) or check(expected, token)):
            raise HTTPException(status.HTTP_401_UNAUTHORIZED, "operator token required")

    return dependency
