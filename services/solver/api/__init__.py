"""The solver's REST API (FastAPI): one router per concern; ``create_app`` wires them to a
:class:`~ez3d.solver.service.SolverService` whose bus loop starts in the lifespan."""
from __future__ import annotations

import threading
from contextlib import asynccontextmanager

from fastapi import FastAPI

from ez3d.shared.settings import SolverSettings

from . import calibration, status


def create_app(svc, settings: SolverSettings) -> FastAPI:
    @asynccontextmanager
    async def lifespan(app: FastAPI):
        t = threading.Thread(target=svc.run, name="solver loop", daemon=True)
        t.start()
        try:
            yield
        finally:
            svc.stop_event.set()
            t.join(5)

    app = FastAPI(title="EZ3D solver", version="1", lifespan=lifespan,
                  description="Status, calibration, filters, solver modes, performer profiles and takes.")
    app.state.svc = svc
    app.state.settings = settings
    app.include_router(status.router)
    app.include_router(calibration.router_for(settings))
    calibration.restore(svc, settings)
    return app
