"""The web page (``/``, static files under ``/static``) and the one document it needs beyond ``/v1``.

The page is plain HTML, JavaScript and CSS in ``services/api/static/`` (no build step). It talks to the
public API only, plus ``GET /v1/ui/maps/{id}/sites``: the sites of a map's city with their sector
azimuths, which the city document summarises as a count.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from fastapi import APIRouter, FastAPI
from fastapi.params import Depends
from fastapi.responses import FileResponse
from fastapi.staticfiles import StaticFiles

from services.api.deps import ServicesDep
from services.api.schemas import PROBLEMS, MapId

STATIC = Path(__file__).resolve().parent.parent / "static"

page = APIRouter()
api = APIRouter()


@page.get("/", include_in_schema=False)
async def index() -> FileResponse:
    return FileResponse(STATIC / "index.html", media_type="text/html", headers={"Cache-Control": "no-cache"})


@api.get("/maps/{map_id}/sites", summary="The sites of a map's city, with their sector azimuths",
         responses=PROBLEMS)
async def map_sites(map_id: MapId, svc: ServicesDep) -> dict[str, Any]:
    info = await svc.map_info(map_id)
    meta = await svc.city_meta(info["city_id"])
    return {"map_id": map_id, "antenna": info["antenna"]["kind"], "sites": [
        {"id": s.id, "x": s.x, "y": s.y, "height_agl": s.height_agl,
         "azimuths_deg": [sec.azimuth_deg for sec in s.sectors]} for s in meta.sites]}


def install(app: FastAPI, dependencies: list[Depends]) -> None:
    """Serve the page at ``/`` and ``/static``, and the sites document under ``/v1/ui``."""
    app.include_router(page)
    app.include_router(api, prefix="/v1/ui", tags=["ui"], dependencies=dependencies)
    app.mount("/static", StaticFiles(directory=STATIC), name="static")
