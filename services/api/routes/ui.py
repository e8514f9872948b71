"""The web page (``/``, static files under ``/static``), the API docs pages, and the one document the page
needs beyond ``/v1``.

The page is plain HTML, JavaScript and CSS in ``services/api/static/`` (no build step) on Leaflet; it
talks to the public API only, plus ``GET /v1/ui/maps/{id}/sites``: the sites of a map's city with their
sector azimuths and lon/lat, which the city document summarises as a count. Swagger UI (``/docs``) and
ReDoc (``/redoc``) load their scripts from ``/static/vendor`` (static/vendor/README.md), never a CDN.

Nothing these pages load comes from another host: each is served with a Content-Security-Policy that
allows this server only (:data:`PAGE_CSP`, :data:`DOCS_CSP`). ReDoc's bundle draws the Redocly logo from
``cdn.redoc.ly`` in its sidebar whatever its options say: ``static/offline.js``, loaded before it, keeps
any ``<img>`` from pointing at another host (ReDoc then leaves the logo out), so the browser does not even
try. Swagger UI gets no validator (its badge would load from ``validator.swagger.io``). The site icon is
``/favicon.ico`` (and ``static/favicon.svg``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from fastapi import APIRouter, FastAPI
from fastapi.openapi.docs import get_swagger_ui_html
from fastapi.params import Depends
from fastapi.responses import FileResponse, HTMLResponse
from fastapi.staticfiles import StaticFiles

from covpath.crs import to_lonlat
from services.api.deps import ServicesDep
from services.api.schemas import PROBLEMS, MapId

STATIC = Path(__file__).resolve().parent.parent / "static"

PAGE_CSP = ("default-src 'self'; script-src 'self'; style-src 'self' 'unsafe-inline'; "
            "img-src 'self' data: blob:; font-src 'self' data:; connect-src 'self'; worker-src 'self' blob:; "
            "object-src 'none'; base-uri 'self'; form-action 'self'; frame-ancestors 'self'")
"""The page's policy: its own scripts, styles (Leaflet sets inline ones) and images (tiles are blobs)."""
DOCS_CSP = ("default-src 'self'; script-src 'self' 'unsafe-inline' 'unsafe-eval' blob:; "
            "style-src 'self' 'unsafe-inline'; img-src 'self' data: blob:; font-src 'self' data:; "
            "connect-src 'self'; worker-src 'self' blob:; object-src 'none'; base-uri 'self'; "
            "frame-ancestors 'self'")
"""Swagger UI and ReDoc: inline bootstrap scripts and generated styles, but only from this server."""
FAVICON = "/favicon.ico"

page = APIRouter()
api = APIRouter()


@page.get("/", include_in_schema=False)
async def index() -> FileResponse:
    return FileResponse(STATIC / "index.html", media_type="text/html",
                        headers={"Cache-Control": "no-cache", "Content-Security-Policy": PAGE_CSP})


@page.get("/favicon.ico", include_in_schema=False)
async def favicon() -> FileResponse:
    return FileResponse(STATIC / "favicon.ico", media_type="image/x-icon",
                        headers={"Cache-Control": "max-age=86400"})


@page.get("/docs", include_in_schema=False)
async def swagger_ui() -> HTMLResponse:
    r = get_swagger_ui_html(openapi_url="/openapi.json", title="covpath API",
                            swagger_js_url="/static/vendor/swagger-ui/swagger-ui-bundle.js",
                            swagger_css_url="/static/vendor/swagger-ui/swagger-ui.css",
                            swagger_favicon_url=FAVICON, swagger_ui_parameters={"validatorUrl": None})
    r.headers["Content-Security-Policy"] = DOCS_CSP
    return r


REDOC_HTML = f"""<!doctype html>
<html lang="en">
<head>
<meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>covpath API</title>
<link rel="icon" href="{FAVICON}">
<style>body {{ margin: 0; padding: 0; }}</style>
</head>
<body>
<noscript>ReDoc needs JavaScript to show the API documentation (the document: /openapi.json).</noscript>
<redoc spec-url="/openapi.json"></redoc>
<script src="/static/offline.js"></script>
<script src="/static/vendor/redoc/redoc.standalone.js"></script>
</body>
</html>
"""
"""ReDoc as :func:`fastapi.openapi.docs.get_redoc_html` writes it without Google Fonts, plus
``static/offline.js`` first: ReDoc's sidebar logo is an ``<img>`` on ``cdn.redoc.ly`` that no option
removes."""


@page.get("/redoc", include_in_schema=False)
async def redoc() -> HTMLResponse:
    return HTMLResponse(REDOC_HTML, headers={"Content-Security-Policy": DOCS_CSP})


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
