"""The OpenAPI document: FastAPI's, with every answer typed by :mod:`services.api.models` (one table,
:data:`RESPONSES`), every error under ``application/problem+json`` with the :class:`Problem` schema, and
operation ids that are the route functions' names (``plan_path``, ``get_job``, ``point``...).

Every rule the server checks across the fields of a request is in the document, so a schema-valid request
is not refused for one of them (schemathesis). The JSON bodies carry theirs in their models
(``json_schema_extra``: :data:`covpath.request.POSITION_RULES`, :func:`covpath.request.params_rules`,
:data:`services.api.schemas.MAP_RULES`); the multipart forms, whose schemas FastAPI builds from the route's
parameters, get theirs here (:data:`FORM_RULES`, :data:`FORM_FIELDS`), as do the models of other modules
(:data:`COMPONENT_NOTES`) and the query parameters (:data:`PARAM_NOTES`: OpenAPI has no cross-parameter
constraint, so these are stated in words). Every operation behind the API key (its ``security``) documents
401 (no key) and 403 (a key that is not configured).
"""

from __future__ import annotations

from typing import Any

from fastapi import FastAPI
from fastapi.openapi.utils import get_openapi
from fastapi.routing import APIRoute
from pydantic import BaseModel
from pydantic.json_schema import models_json_schema

from covpath.city import CONTENT_ID
from covpath.planners import PLANNERS
from covpath.request import YEAR_2000_2200
from services.api import models as m
from services.api.errors import PROBLEM_JSON
from services.api.schemas import PROBLEMS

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


KEY_PROBLEMS: dict[str, str] = {
    "401": f"{PROBLEMS[401]['description']}: the server is configured with keys (COVPATH_API_KEYS) and the "
           "request has no X-API-Key",
    "403": f"{PROBLEMS[403]['description']}: the X-API-Key is not one of the configured keys",
}
"""What every operation with the API-key ``security`` can answer
(:func:`services.api.tenancy.require_api_key`)."""

_NULL: dict[str, Any] = {"type": "null"}
_FILE: dict[str, Any] = {"type": "string"}


def _given(name: str) -> dict[str, Any]:
    """JSON Schema: the field ``name`` is given (present, not null)."""
    return {"required": [name], "properties": {name: _FILE}}


FORM_RULES: dict[str, dict[str, Any]] = {
    "create_city": {"allOf": [
        {"description": "exactly one of dsm (GeoTIFF), footprints (GeoJSON) or osm",
         "oneOf": [_given("dsm"), _given("footprints"), _given("osm")]},
        {"description": "a dtm goes with a dsm or an osm extract",
         "anyOf": [{"properties": {"dtm": _NULL}}, _given("dsm"), _given("osm")]},
        {"description": "bbox applies to an osm extract only",
         "anyOf": [{"properties": {"bbox": _NULL}}, _given("osm")]},
    ]},
}
"""Operation id -> the cross-field rules of its multipart form (checked by the route), as JSON Schema."""
FORM_FIELDS: dict[str, dict[str, dict[str, Any]]] = {
    "create_city": {
        "dsm": {"description": "exactly one of dsm, footprints and osm"},
        "footprints": {"description": "exactly one of dsm, footprints and osm"},
        "osm": {"description": "exactly one of dsm, footprints and osm"},
        "dtm": {"description": "only with dsm or osm"},
        "bbox": {"description": "only with osm"},
        "sites_merge_m": {"minimum": 0, "maximum": 500},
    },
    "check_route": {"map": {"pattern": f"^{CONTENT_ID}$"}},
    "repair_route": {"map": {"pattern": f"^{CONTENT_ID}$"}, "planner": {"enum": list(PLANNERS)}},
}
"""Operation id -> multipart field -> what its schema lacked (a ``description`` is appended to)."""
COMPONENT_NOTES: dict[str, dict[str, dict[str, Any]]] = {
    "FleetMission": {
        "earliest": {"description": "RFC 3339 with a time zone, in the years 2000-2200",
                     "pattern": YEAR_2000_2200},
        "latest": {"description": "not before earliest, at most 24 h after it (default: earliest)"},
    },
    "FleetBody": {"missions": {"description": "every mission's id differs from the others'"}},
}
"""Component -> property -> what its schema lacked, for models this module cannot annotate at the source
(:class:`covpath.fleet.model.FleetMission`'s window, compared across fields, cannot be JSON Schema)."""
PARAM_NOTES: dict[str, dict[str, dict[str, Any]]] = {
    "point": {
        "x": {"description": "map CRS, with y; not with lon, lat"},
        "y": {"description": "map CRS, with x; not with lon, lat"},
        "lon": {"description": "WGS 84, with lat; not with x, y",
                "schema": {"minimum": -180, "maximum": 180}},
        "lat": {"description": "WGS 84, with lon; not with x, y",
                "schema": {"minimum": -90, "maximum": 90}},
    },
    "slice_tif": {"agl": {"description": "not with amsl (neither: 30 m above ground)"},
                  "amsl": {"description": "not with agl"}},
    "tile": {"band": {"description": "required by every layer but hillshade"}},
    "profile": {"lonlat": {"description": "from and to are LON,LAT (WGS 84, -180..180, -90..90), not X,Y"}},
}
"""Operation id -> query parameter -> the rules it takes part in (in words: OpenAPI parameters have no
cross-parameter constraint) and what its schema lacked."""
EXECUTE_BODY: dict[str, Any] = {
    "required": ["inputs"],
    "properties": {
        "inputs": {"type": "object", "description": "the body of the process's route (POST /v1/maps, "
                                                    "/v1/paths, /v1/paths/batch or /v1/fleets)"},
        "subscriber": {"anyOf": [{"$ref": "#/components/schemas/Subscriber"}, _NULL]},
    },
}
"""The body of ``POST /v1/processes/{id}/execution`` (a ``dict`` to FastAPI)."""


def _amend(schema: dict[str, Any], extra: dict[str, Any]) -> None:
    """Add ``extra``'s keywords to ``schema``; its ``description`` is appended to the one there."""
    for key, value in extra.items():
        if key == "description" and schema.get("description"):
            schema["description"] = f"{schema['description']}; {value}"
        elif isinstance(value, dict) and isinstance(schema.get(key), dict):
            _amend(schema[key], value)
        else:
            schema[key] = value


def _body_schema(op: dict[str, Any], media: str, comps: dict[str, Any]) -> dict[str, Any] | None:
    """The schema of an operation's request body in ``media`` (a component it refers to, resolved)."""
    schema = op.get("requestBody", {}).get("content", {}).get(media, {}).get("schema")
    if schema is not None and "$ref" in schema:
        return comps[schema["$ref"].rsplit("/", 1)[-1]]
    return schema


def _state_rules(spec: dict[str, Any], comps: dict[str, Any]) -> None:
    """Put :data:`FORM_RULES`, :data:`FORM_FIELDS`, :data:`COMPONENT_NOTES`, :data:`PARAM_NOTES` and
    :data:`EXECUTE_BODY` into the document ``spec``."""
    for name, props in COMPONENT_NOTES.items():
        for prop, extra in props.items():
            _amend(comps[name]["properties"][prop], extra)
    for ops in spec.get("paths", {}).values():
        for op in ops.values():
            name = op.get("operationId", "")
            form = _body_schema(op, "multipart/form-data", comps)
            if form is not None:
                _amend(form, FORM_RULES.get(name, {}))
                for prop, extra in FORM_FIELDS.get(name, {}).items():
                    _amend(form["properties"][prop], extra)
            for param in op.get("parameters", []):
                extra = PARAM_NOTES.get(name, {}).get(param["name"])
                if extra is not None:
                    _amend(param, extra)
            if name == "execute":
                _amend(_body_schema(op, "application/json", comps), EXECUTE_BODY)


DEMO_MAP = "3601a8d48f5aba5a"
"""The map ``make run`` builds (the built-in demo city with the default settings): the examples' map."""
_PATH_EXAMPLE: dict[str, Any] = {"map": DEMO_MAP, "band": "nr3500", "planner": "caastar",
                                 "start": {"x": 104300, "y": 196200, "agl": 30},
                                 "goal": {"x": 105200, "y": 195300}}
EXAMPLES: dict[str, dict[str, Any]] = {
    "plan_path": _PATH_EXAMPLE,
    "plan_batch": {"requests": [_PATH_EXAMPLE, {**_PATH_EXAMPLE, "planner": "och"}]},
    "build_map": {"city": "demo", "bands": ["lte1800", "nr3500", "mmw28"]},
    "plan_fleet": {"map": DEMO_MAP, "band": "nr3500", "missions": [
        {"id": "m1", "start": {"x": 104300, "y": 196200}, "goal": {"x": 105200, "y": 195300},
         "earliest": "2026-06-01T10:00:00Z", "latest": "2026-06-01T10:30:00Z"},
        {"id": "m2", "start": {"x": 105200, "y": 196200}, "goal": {"x": 104300, "y": 195300},
         "earliest": "2026-06-01T10:00:00Z", "latest": "2026-06-01T10:30:00Z"}]},
    "execute": {"inputs": _PATH_EXAMPLE},
}
"""Operation id -> an example body that works against ``make run`` (Swagger's "Try it out" fills it in)."""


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
    _state_rules(spec, comps)
    for ops in spec.get("paths", {}).values():
        for op in ops.values():
            name = op.get("operationId", "")
            if name in EXAMPLES:
                op["requestBody"]["content"]["application/json"]["example"] = EXAMPLES[name]
            responses = op.setdefault("responses", {})
            if op.get("security") and not KEY_PROBLEMS.keys() <= responses.keys():
                for status, description in KEY_PROBLEMS.items():
                    responses.setdefault(status, {"description": description})
                op["responses"] = responses = dict(sorted(responses.items()))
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
