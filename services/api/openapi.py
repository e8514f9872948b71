"""The OpenAPI document: FastAPI's, with every answer typed by :mod:`services.api.models` (one table,
:data:`RESPONSES`), every error under ``application/problem+json`` with the :class:`Problem` schema, and
operation ids that are the route functions' names (``plan_path``, ``get_job``, ``point``...)."""

from __future__ import annotations

from typing import Any

from fastapi import FastAPI
from fastapi.openapi.utils import get_openapi
from fastapi.routing import APIRoute
from pydantic import BaseModel
from pydantic.json_schema import models_json_schema

from services.api import models as m
from services.api.errors import PROBLEM_JSON

RESPONSES: dict[str, dict[int, type[BaseModel]]] = {
    "list_cities": {200: m.CityList},
    "get_city": {200: m.CityInfo},
    "create_city": {200: m.CityInfo, 201: m.CityInfo},
    "build_map": {200: m.MapInfo, 201: m.StatusInfo},
    "list_maps": {200: m.MapList},
    "get_map": {200: m.MapInfo},
    "point": {200: m.PointAnswer},
    "profile": {200: m.Section},
    "plan_path": {200: m.PathFeature, 201: m.StatusInfo},
    "plan_batch": {201: m.StatusInfo},
    "list_jobs": {200: m.JobList},
    "get_job": {200: m.StatusInfo},
    "dismiss_job": {200: m.StatusInfo},
    "list_planners": {200: m.PlannerList},
    "list_formats": {200: m.FormatList},
    "landing_page": {200: m.LandingPage},
    "conformance": {200: m.Conformance},
    "list_processes": {200: m.ProcessList},
    "describe_process": {200: m.ProcessDescription},
    "execute": {201: m.StatusInfo},
    "healthz": {200: m.Health},
    "readyz": {200: m.Ready},
    "map_sites": {200: m.Sites},
    "list_zone_sets": {200: m.ZoneSetList},
    "get_zone_set": {200: m.ZoneSetInfo},
    "create_zone_set": {200: m.ZoneSetInfo, 201: m.ZoneSetInfo},
    "check_route": {200: m.RouteCheck},
    "repair_route": {200: m.RouteRepair},
    "plan_fleet": {201: m.StatusInfo},
}
"""Operation id -> status -> the model of its answer."""
MEDIA = {("plan_path", 200): "application/geo+json"}
"""Answers whose media type is not ``application/json``."""


def operation_id(route: APIRoute) -> str:
    """The operation id of a route: its function's name."""
    return route.name


def document(app: FastAPI) -> dict[str, Any]:
    """The OpenAPI document of ``app`` (built once, then cached on it)."""
    if app.openapi_schema:
        return app.openapi_schema
    spec = get_openapi(title=app.title, version=app.version, summary=app.summary, description=app.description,
                       routes=app.routes, tags=app.openapi_tags)
    comps = spec.setdefault("components", {}).setdefault("schemas", {})
    used = sorted({model for table in RESPONSES.values() for model in table.values()},
                  key=lambda c: c.__name__)
    _, defs = models_json_schema([(model, "serialization") for model in used],
                                 ref_template="#/components/schemas/{model}")
    comps.update(defs.get("$defs", {}))
    problem = {"schema": {"$ref": "#/components/schemas/Problem"}}
    for ops in spec.get("paths", {}).values():
        for op in ops.values():
            name = op.get("operationId", "")
            responses = op.setdefault("responses", {})
            for status, model in RESPONSES.get(name, {}).items():
                resp = responses.setdefault(str(status), {"description": model.__doc__ or model.__name__})
                content = resp.setdefault("content", {})
                mt = MEDIA.get((name, status), "application/json")
                others = {k: v for k, v in content.items() if k != mt}  # other formats: after the typed one
                content.clear()
                content[mt] = {"schema": {"$ref": f"#/components/schemas/{model.__name__}"}}
                content.update(others)
            for status, resp in responses.items():
                if status[:1] in ("4", "5"):
                    resp["content"] = {PROBLEM_JSON: problem}
    for unused in ("HTTPValidationError", "ValidationError"):
        if unused in comps and f"/{unused}\"" not in str(spec.get("paths")):
            comps.pop(unused)
    app.openapi_schema = spec
    return spec
