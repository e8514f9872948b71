"""The web page (``/``, static files under ``/static``), the API docs pages, and the one document the page
needs beyond ``/v1``.

The page is plain HTML, JavaScript and CSS in ``services/api/static/`` (no build step) on Leaflet; it
talks to the public API only, plus ``GET /v1/ui/maps/{id}/sites``: the sites of a map's city with their
sector azimuths and lon/lat, which the city document summarises as a count. Swagger UI (``/docs``) and
ReDoc (``/redoc``) load their scripts from ``/static/vendor`` (static/vendor/README.md), never a CDN.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from fastapi import APIRouter, FastAPI
from fastapi.openapi.docs import get_redoc_html, get_swagger_ui_html
from fastapi.params import Depends
from fastapi.responses import FileResponse, HTMLResponse
from fastapi.staticfiles import StaticFiles

from covpath.crs import to_lonlat
from services.api.deps import ServicesDep
from services.api.schemas import PROBLEMS, MapId

STATIC = Path(__file__).resolve().parent.parent / "static"

page = APIRouter()
api = APIRouter()


@page.get("/", include_in_schema=False)
async def index() -> FileResponse:
    return FileResponse(STATIC / "index.html", media_type="text/html", headers={"Cache-Control": "no-cache"})


@page.get("/docs", include_in_schema=False)
async def swagger_ui() -> HTMLResponse:
    return get_swagger_ui_html(openapi_url="/openapi.json", title="covpath API",
                               swagger_js_url="/static/vendor/swagger-ui/swagger-ui-bundle.js",
                               swagger_css_url="/static/vendor/swagger-ui/swagger-ui.css",
                               swagger_favicon_url="/static/vendor/swagger-ui/favicon-32x32.png")


@page.get("/redoc", include_in_schema=False)
async def redoc() -> HTMLResponse:
    return get_redoc_html(openapi_url="/openapi.json", title="covpath API",
                          redoc_js_url="/static/vendor/redoc/redoc.standalone.js",
                          redoc_favicon_url="/static/vendor/swagger-ui/favicon-32x32.png",
                          with_google_fonts=False)


@api.get("/maps/{map_id}/sites", summary="The sites of a map's city, with their sector azimuths",
         responses=PROBLEMS)
async def map_sites(map_id: MapId, svc: ServicesDep) -> dict[str, Any]:
    info = await svc.map_info(map_id)
    meta = await svc.city_meta(info["city_id"])
    ll = to_lonlat(meta.crs_epsg, [s.x for s in meta.sites], [s.y for s in meta.sites])
    return {"map_id": map_id, "antenna": info["antenna"]["kind"], "sites": [
        {"id": s.id, "x": s.x, "y": s.y, "height_agl": s.height_agl,
         "lon": None if ll is None else round(float(ll[0][k]), 7),
         "lat": None if ll is None else round(float(ll[1][k]), 7),
         "azimuths_deg": [sec.azimuth_deg for sec in s.sectors]} for k, s in enumerate(meta.sites)]}


def install(app: FastAPI, dependencies: list[Depends]) -> None:
    """Serve the page at ``/`` and ``/static``, and the sites document under ``/v1/ui``."""
    app.include_router(page)
    app.include_router(api, prefix="/v1/ui", tags=["ui"], dependencies=dependencies)
    app.mount("/static", StaticFiles(directory=STATIC), name="static")
