"""The covpath HTTP API (FastAPI): ``create_app`` and the module-level ``app`` for uvicorn.

Everything under ``/v1`` (cities, maps, paths, jobs) needs an API key when keys are configured;
``/healthz``, ``/readyz``, ``/metrics`` and the docs (``/docs``, ``/redoc``, ``/openapi.json``) do not.
"""

from __future__ import annotations

import functools
import gc
import logging
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager

from fastapi import Depends, FastAPI
from fastapi.middleware.cors import CORSMiddleware

from services.api import errors, openapi
from services.api.deps import Services
from services.api.limits import BodySizeLimit
from services.api.metrics import MetricsMiddleware
from services.api.routes import (
    catalog,
    cities,
    fleets,
    health,
    jobs,
    maps,
    paths,
    processes,
    routes,
    ui,
    zones,
)
from services.api.tenancy import require_api_key
from services.settings import Settings, get_settings

DESCRIPTION = """
3D cellular SINR coverage volumes over a city, and coverage-aware UAV paths through them.

* **Cities**: the built-in `demo`, or upload a DSM GeoTIFF (optional DTM) or building footprints plus
  base-station sites. Ids are content addresses.
* **Maps**: build (a job, fanned out per tile over the workers), metadata, point queries, slice images.
* **Paths**: plan one (answered at once when ready within a short wait, else a job), or a batch.
  GeoJSON by default, QGroundControl `.plan` or KML on request.
* **Jobs**: OGC API - Processes status (accepted, running, successful, failed, dismissed).

Errors are RFC 9457 `application/problem+json` with `field` and `reason`.
"""

TAGS = [
    {"name": "cities", "description": "Surface models and base-station sites"},
    {"name": "maps", "description": "3D SINR coverage volumes"},
    {"name": "paths", "description": "Coverage-aware UAV paths"},
    {"name": "airspace", "description": "Geozones (ED-269, GeoJSON, ASTM F3548) and checks of missions "
                                        "planned elsewhere"},
    {"name": "fleets", "description": "Many missions deconflicted in 4D, with their F3548 intents"},
    {"name": "jobs", "description": "Asynchronous jobs (OGC API - Processes)"},
    {"name": "processes", "description": "OGC API - Processes discovery and execution over the jobs"},
    {"name": "operations", "description": "Health, readiness and metrics"},
]


@functools.cache
def _freeze_startup() -> None:
    """Once per process, when the first app has started: every object so far leaves the garbage
    collector's reach (:func:`gc.freeze`), so a full collection walks only what requests made. Cached
    repeats at saturation: p99 37-55 ms against 112-128 ms without it (bench/http_load.py).
    Once, not per app, so a process that makes many apps (tests) keeps collecting their garbage; what is
    garbage already is collected first, not pinned."""
    gc.collect()
    gc.freeze()


def create_app(settings: Settings | None = None) -> FastAPI:
    """A configured app (``settings`` default: from the environment)."""
    settings = settings or get_settings()
    logging.getLogger("covpath").setLevel(settings.log_level)

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        services = Services(settings)
        app.state.services = services
        await services.start()
        _freeze_startup()
        try:
            yield
        finally:
            await services.stop()

    app = FastAPI(
        title="covpath",
        version="1.0.0",
        summary="Cellular coverage-aware UAV path planning",
        description=DESCRIPTION,
        openapi_tags=TAGS,
        lifespan=lifespan,
        docs_url=None,  # served by services.api.routes.ui from vendored assets, not from a CDN
        redoc_url=None,
        generate_unique_id_function=openapi.operation_id,
    )
    app.openapi = lambda: openapi.document(app)  # type: ignore[method-assign]
    errors.install(app)
    v1 = [Depends(require_api_key)]
    app.include_router(cities.router, prefix="/v1/cities", tags=["cities"], dependencies=v1)
    app.include_router(maps.router, prefix="/v1/maps", tags=["maps"], dependencies=v1)
    app.include_router(paths.router, prefix="/v1/paths", tags=["paths"], dependencies=v1)
    app.include_router(jobs.router, prefix="/v1/jobs", tags=["jobs"], dependencies=v1)
    app.include_router(zones.router, prefix="/v1/zones", tags=["airspace"], dependencies=v1)
    app.include_router(routes.router, prefix="/v1/routes", tags=["airspace"], dependencies=v1)
    app.include_router(fleets.router, prefix="/v1/fleets", tags=["fleets"], dependencies=v1)
    app.include_router(catalog.router, prefix="/v1", tags=["paths"], dependencies=v1)
    app.include_router(processes.router, prefix="/v1/processes", tags=["processes"], dependencies=v1)
    app.include_router(processes.landing, dependencies=v1)
    app.include_router(health.router, tags=["operations"])
    ui.install(app, v1)  # the web page at / (services/api/static)
    app.add_middleware(BodySizeLimit, max_body=settings.max_body_bytes, max_upload=settings.max_upload_bytes,
                       upload_paths=("/v1/cities", "/v1/zones", "/v1/routes/check"))
    app.add_middleware(MetricsMiddleware)
    if settings.cors_origins:  # outermost: a browser's preflight is answered before keys are asked for
        app.add_middleware(
            CORSMiddleware, allow_origins=settings.cors_origins, allow_methods=["GET", "POST", "DELETE"],
            allow_headers=["X-API-Key", "Content-Type", "Prefer", "Idempotency-Key"], max_age=600,
            expose_headers=["Location", "Retry-After", "Content-Disposition", "X-Covpath-Cache",
                            "X-Covpath-Path"])
    return app


def __getattr__(name: str) -> FastAPI:
    # `uvicorn services.api.main:app` builds the app on first access, so importing this module (tests,
    # the OpenAPI dump) does not read the environment.
    if name == "app":
        globals()["app"] = created = create_app()
        return created
    raise AttributeError(name)
