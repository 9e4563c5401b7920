"""Which solver drives each shape: ``GET /api/solver/modes`` (every shape: mode, default,
allowed) and ``PUT /api/solver/modes/{shape}`` ``{"mode": "ratio" | "learned" | "detector" | "off"}``."""
from __future__ import annotations

from typing import Literal

from fastapi import APIRouter, Depends, HTTPException, Request

from ._common import Strict, body, doc, operator, state

router = APIRouter(prefix="/api/solver/modes", tags=["solver modes"])


class Mode(Strict):
    mode: Literal["ratio", "learned", "detector", "off"]


@router.get("")
def get_modes(request: Request) -> dict:
    """Every shape: its mode, its default and the modes it can take."""
    return state(request).modes_state()


@router.put("/{shape}", dependencies=[Depends(operator)], openapi_extra=doc(Mode))
async def set_mode(shape: str, request: Request) -> dict:
    """One shape's solver: `{"mode": "ratio" | "learned" | "detector" | "off"}`."""
    m = await body(request, Mode)
    try:
        name = state(request).set_mode(shape, m.mode)
    except KeyError:
        raise HTTPException(404, f"{shape[:40]!r} is not an ARKit shape (or an alias of one)") from None
    except ValueError as e:
        raise HTTPException(422, str(e)) from None
    return {"shape": name, "mode": m.mode}
