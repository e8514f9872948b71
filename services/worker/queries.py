"""Point and slice queries, sections, web map tiles, and checks and repairs of missions planned elsewhere:
each answer (or its domain error) goes to the query cache under its key
(:func:`services.worker.base.store_query`)."""

from __future__ import annotations

import json
from collections.abc import Callable
from typing import Any

from celery import Task

from covpath.errors import CovpathError
from services import queue
from services.settings import get_settings
from services.worker.base import R, error_record, store_query, task, zone_sets


@task(queue.QUERY_POINT, reports="query", cpu_s=get_settings().plan_time_limit_s)
def query_point(self: Task, query_key: str, map_id: str, band: str, position: dict[str, float],
                agl: float) -> str:
    """SINR, serving cell and flight feasibility at one voxel (:func:`covpath.query.point`)."""
    from covpath.query import point
    from covpath.request import Position

    try:
        body = point(R.hot.get(map_id, band), band, Position.model_validate(position), agl)
        store_query(query_key, json.dumps(body).encode(), "application/json")
    except CovpathError as e:
        store_query(query_key, error=error_record(e))
    return "ok"


@task(queue.QUERY_PROFILE, reports="query", cpu_s=get_settings().plan_time_limit_s)
def query_profile(self: Task, query_key: str, map_id: str, band: str, start: dict[str, float],
                  goal: dict[str, float]) -> str:
    """The full-resolution vertical section along a line (:func:`covpath.query.section`)."""
    from covpath.query import section
    from covpath.request import Position

    try:
        body = section(R.hot.get(map_id, band), band, Position.model_validate(start),
                       Position.model_validate(goal))
        store_query(query_key, json.dumps(body).encode(), "application/json")
    except CovpathError as e:
        store_query(query_key, error=error_record(e))
    return "ok"


def _mission(body: dict[str, Any]) -> Any:  # noqa: ANN401 - covpath.loaders.missions.Mission
    from covpath.loaders.missions import Mission, MissionPoint

    return Mission(format=body["format"], points=tuple(MissionPoint(**p) for p in body["points"]), home=None,
                   speed_mps=body.get("speed_mps"), notes=tuple(body.get("notes", ())))


def _answer_json(query_key: str, compute: Callable[[], Any]) -> str:
    """Store ``compute()`` as the JSON answer of a query, or its domain error."""
    try:
        store_query(query_key, json.dumps(compute()).encode(), "application/json")
    except CovpathError as e:
        store_query(query_key, error=error_record(e))
    return "ok"


@task(queue.CHECK_ROUTE, reports="query", cpu_s=get_settings().plan_time_limit_s)
def check_route(self: Task, query_key: str, map_id: str, band: str, mission: dict[str, Any],
                options: dict[str, Any]) -> str:
    """A mission planned elsewhere flown through the map (:func:`covpath.airspace.check.check_route`):
    ``mission`` its waypoints as JSON, ``options`` zone sets, authorisations, departure, speed."""
    from datetime import datetime, timedelta

    from covpath.airspace.check import check_route as check
    from covpath.airspace.space import compile_airspace

    def compute() -> dict[str, Any]:
        cmap = R.hot.get(map_id, band)
        dep = datetime.fromisoformat(options["departure"]) if options.get("departure") else None
        airspace = None
        if options.get("zones"):
            later = None if dep is None else dep + timedelta(days=2)
            sets, auth = zone_sets(options["zones"]), options.get("authorisations", ())
            buffer = float(options.get("zone_buffer_m", 0.0))
            airspace = compile_airspace(cmap.city, sets, auth, dep, later, buffer)
        return check(cmap, band, _mission(mission), airspace=airspace, departure=dep,
                     speed_mps=float(options["speed_mps"]))

    return _answer_json(query_key, compute)


@task(queue.REPAIR_ROUTE, reports="query", cpu_s=get_settings().batch_time_limit_s)
def repair_route(self: Task, query_key: str, map_id: str, band: str, mission: dict[str, Any],
                 options: dict[str, Any]) -> str:
    """A mission planned elsewhere with its failing spans re-planned (:func:`covpath.airspace.repair`)."""
    from datetime import datetime

    from covpath.airspace.repair import repair_route as repair

    def compute() -> dict[str, Any]:
        dep = datetime.fromisoformat(options["departure"]) if options.get("departure") else None
        return repair(R.hot.get(map_id, band), band, _mission(mission), zone_sets(options.get("zones", ())),
                      options.get("authorisations", ()), dep, float(options["speed_mps"]),
                      options.get("planner", "caa3d"), float(options.get("corridor_m", 120.0)),
                      float(options.get("margin_m", 30.0)), float(options.get("zone_buffer_m", 10.0)))

    return _answer_json(query_key, compute)


@task(queue.RENDER_SLICE, reports="query", cpu_s=get_settings().plan_time_limit_s)
def render_slice(self: Task, query_key: str, map_id: str, band: str, agl: float | None, fmt: str = "png",
                 amsl: float | None = None) -> str:
    """``band``'s SINR at ``agl`` m above ground: a PNG with a colour bar, or (``fmt="tif"``) a
    Cloud-Optimized GeoTIFF of SINR, serving cell and outage, at ``agl`` or the altitude ``amsl``."""
    from covpath.exports import slice_geotiff
    from covpath.plots import slice_png

    try:
        cmap = R.hot.get(map_id, band)
        if fmt == "tif":
            body = slice_geotiff(cmap, band, agl=None if agl is None else float(agl),
                                 amsl=None if amsl is None else float(amsl))
            store_query(query_key, body, "image/tiff; application=geotiff; profile=cloud-optimized")
        else:
            store_query(query_key, slice_png(cmap, band, float(agl)), "image/png")
    except CovpathError as e:
        store_query(query_key, error=error_record(e))
    return "ok"


@task(queue.RENDER_TILE, reports="query", cpu_s=get_settings().plan_time_limit_s)
def render_tile(self: Task, query_key: str, map_id: str, layer: str, z: int, x: int, y: int,
                band: str | None, agl: float) -> str:
    """A web map tile (PNG, Web Mercator) of a map's layer (:func:`covpath.tiles.render_tile`)."""
    from covpath.tiles import render_tile as render

    try:
        cmap = R.hot.get(map_id, band)
        store_query(query_key, render(cmap, layer, int(z), int(x), int(y), band, float(agl)), "image/png")
    except CovpathError as e:
        store_query(query_key, error=error_record(e))
    return "ok"
