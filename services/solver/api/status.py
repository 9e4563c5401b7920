"""``GET /api/status``: health, rates, latencies, per-stage timings and counters."""
from __future__ import annotations

from fastapi import APIRouter, Request

router = APIRouter(prefix="/api", tags=["status"])


@router.get("/status")
def get_status(request: Request) -> dict:
    return request.app.state.svc.status()


@router.get("/snapshot")
def get_snapshot(request: Request) -> dict:
    """The current state (as the bus snapshot gives it to late-joining renderers)."""
    return request.app.state.svc.snapshot()
