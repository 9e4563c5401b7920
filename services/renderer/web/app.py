"""``ez3d web``: the audience page ``/``, the operator console ``/operator``, the ``/ws`` stream,
the avatar as GLB, and three.js served from the npm package installed beside this module.

``/ws`` sends one JSON text message per solved frame (``?format=msgpack`` for binary):
``{"type": "blendshapes", "seq", "frame", "t_capture", "ok", "mono", "weights": {name: value},
"head": {"q": [x, y, z, w], "t": [x, y, z]}}``. The audience socket is read-only: whatever a
client sends is read and thrown away.
"""
from __future__ import annotations

import asyncio
import logging
import time
from contextlib import asynccontextmanager
from pathlib import Path

from fastapi import FastAPI, HTTPException, Request, WebSocket, WebSocketDisconnect
from fastapi.responses import FileResponse, Response
from fastapi.staticfiles import StaticFiles

from ez3d.shared.settings import WebSettings

from ..avatar.gltf import to_glb
from ..avatar.loader import load_avatar
from .hub import Hub
from .relay import Relay

log = logging.getLogger("ez3d.web")
HERE = Path(__file__).parent
STATIC = HERE / "static"
THREE = HERE / "node_modules" / "three"
MAX_INCOMING = 4096           # bytes an audience client may send in one message before it is closed


def create_app(settings: WebSettings, avatar_path: str | None = None) -> FastAPI:
    if not (THREE / "build" / "three.module.js").is_file():
        raise RuntimeError(f"three.js is not installed in {THREE.parent}: run scripts/bootstrap.sh "
                           f"(or `npm ci` in {HERE})")
    hub = Hub(settings.max_clients)
    state = {"glb": to_glb(load_avatar(avatar_path)), "avatar": avatar_path or "ez3d-default"}

    @asynccontextmanager
    async def lifespan(app: FastAPI):
        relay = Relay(settings, hub, asyncio.get_running_loop())
        app.state.relay = relay
        relay.start()
        try:
            yield
        finally:
            relay.stop()

    app = FastAPI(title="EZ3D web", version="1", lifespan=lifespan)
    app.state.hub = hub
    app.mount("/static", StaticFiles(directory=STATIC), name="static")
    app.mount("/vendor/three", StaticFiles(directory=THREE), name="three")

    @app.get("/", include_in_schema=False)
    def audience():
        return FileResponse(STATIC / "index.html", headers={"Cache-Control": "no-cache"})

    @app.get("/favicon.ico", include_in_schema=False)
    def favicon():
        return Response(status_code=204)

    @app.get("/api/avatar.glb")
    def avatar_glb():
        return Response(state["glb"], media_type="model/gltf-binary", headers={"Cache-Control": "no-cache"})

    @app.get("/api/status")
    def status(request: Request) -> dict:
        relay = request.app.state.relay
        return {"service": "web", "clients": len(hub.clients), "frames": hub.frames, "rejected": hub.rejected,
                "avatar": state["avatar"], "relay": relay.status(), "time": time.monotonic()}

    @app.websocket("/ws")
    async def ws(websocket: WebSocket):
        binary = websocket.query_params.get("format") == "msgpack"
        client = hub.add(binary)
        if client is None:
            await websocket.close(code=1013, reason="server full")
            return
        await websocket.accept()
        sender = asyncio.create_task(hub.sender(client, websocket.send_text, websocket.send_bytes))
        try:
            while True:                         # read and ignore: the audience is read-only
                msg = await websocket.receive()
                if msg["type"] == "websocket.disconnect":
                    break
                size = len(msg.get("text") or "") + len(msg.get("bytes") or b"")
                if size > MAX_INCOMING:
                    await websocket.close(code=1009, reason="audience sockets are read-only")
                    break
        except (WebSocketDisconnect, RuntimeError):
            pass
        finally:
            sender.cancel()
            hub.remove(client)

    return app


def main(settings: WebSettings, avatar: str | None = None) -> int:
    import uvicorn

    app = create_app(settings, avatar)
    log.info("web: http://%s:%d/ (audience), /ws; following %s", settings.bind, settings.web_port, settings.solver_connect)
    uvicorn.run(app, host=settings.bind, port=settings.web_port, log_level="warning", ws_max_size=1 << 16,
                ws_ping_interval=10, ws_ping_timeout=10)
    return 0
