"""The operator console's server side: the page, its WebSocket and a proxy to the solver's REST.

- ``GET /operator``: the console (static; it asks for the operator token and keeps it in the
  tab's ``sessionStorage``). ``GET /api/operator/check`` answers 204 with the right token, 401
  without.
- ``/ws/operator?token=…``: raw and filtered weights per frame (``type: "weights"``), camera
  previews with 2D landmarks (``type: "preview"``), and once a second ``type: "status"``
  (the solver's ``status.solver``, the relay's and the audience hub's counters). Refused (close
  code 4401) without the token. What the page sends is ignored.
- ``/api/solver/{path}`` → ``http://{solver_host}:{rest_port}/api/{path}``: the console talks to
  the solver through this so the page has one origin. Every method needs the operator token
  here (the web server may face the audience's network); the ``Authorization`` header goes on
  to the solver, which checks it again for mutating routes. The solver unreachable → 502 with
  the reason; the solver's own status codes and bodies pass through unchanged. A path with a
  ``..`` segment is refused (400): the proxy reaches the solver's ``/api/`` and nothing else.
"""
from __future__ import annotations

import logging
from urllib.parse import quote

from fastapi import APIRouter, Depends, Request, WebSocket
from fastapi.responses import FileResponse, JSONResponse, Response

from ez3d.shared import auth

from .hub import Hub

log = logging.getLogger("ez3d.web")
PROXY_TIMEOUT_S = 120.0          # a live stereo calibration takes a while
MAX_PROXY_BODY = 64 * 1024 * 1024
PASS_HEADERS = ("content-type", "content-disposition", "cache-control", "etag", "location")


def router(static_dir, operators: Hub, token: str | None, rest_url: str) -> APIRouter:
    r = APIRouter()
    operator = auth.require_token(token)

    @r.get("/operator", include_in_schema=False)
    def page():
        return FileResponse(static_dir / "operator.html", headers={"Cache-Control": "no-cache"})

    @r.get("/api/operator/check", dependencies=[Depends(operator)], status_code=204)
    def check():
        return Response(status_code=204)

    @r.websocket("/ws/operator")
    async def ws_operator(websocket: WebSocket):
        if not auth.check(token, websocket.query_params.get("token")):
            await websocket.accept()                 # so that the page learns why (close code 4401)
            await websocket.close(code=4401, reason="operator token required")
            return
        await operators.serve(websocket, full_reason="too many operator consoles")

    @r.api_route("/api/solver/{path:path}", methods=["GET", "POST", "PUT", "DELETE", "PATCH"],
                 dependencies=[Depends(operator)], tags=["solver proxy"])
    async def proxy(path: str, request: Request):
        import httpx

        if ".." in path.replace("\\", "/").split("/"):
            return JSONResponse({"detail": "a solver path may not contain '..'"}, 400)
        body = await request.body()
        if len(body) > MAX_PROXY_BODY:
            return JSONResponse({"detail": f"request bodies are limited to {MAX_PROXY_BODY >> 20} MiB"}, 413)
        url = f"{rest_url}/api/{quote(path, safe='/')}"
        headers = {k: v for k, v in request.headers.items() if k.lower() in ("authorization", "content-type", "accept")}
        client: httpx.AsyncClient = request.app.state.http
        try:
            resp = await client.request(request.method, url, params=list(request.query_params.multi_items()),
                                        content=body, headers=headers, timeout=PROXY_TIMEOUT_S)
        except httpx.HTTPError as e:
            return JSONResponse({"detail": f"the solver is not reachable at {rest_url} ({type(e).__name__})"}, 502)
        out = {k: v for k, v in resp.headers.items() if k.lower() in PASS_HEADERS}
        return Response(resp.content, status_code=resp.status_code, headers=out)

    return r
