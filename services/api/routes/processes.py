"""OGC API - Processes (Part 1: Core) discovery over the existing jobs: the landing page, conformance,
the process list and descriptions, and ``POST /v1/processes/{id}/execution``.

The four processes are the API's own job kinds: ``build-map`` (``POST /v1/maps``), ``plan-path``
(``POST /v1/paths``), ``plan-batch`` (``POST /v1/paths/batch``) and ``plan-fleet``
(``POST /v1/fleets``). An execute request's ``inputs`` are
exactly the body of that route and the answer is that route's: a job (201 + ``Location:
/v1/jobs/{id}``), or, for a path ready within the wait or a map already built, the result (200).
``Prefer: respond-async`` asks for the job at once. A ``subscriber`` beside ``inputs`` gets the job's
callbacks (:mod:`services.callbacks`).
"""

from __future__ import annotations

from typing import Annotated, Any

import pydantic
from fastapi import APIRouter, Body, Header, Path, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import Response

from covpath.errors import InvalidInput, NotFound
from services.api.deps import ServicesDep
from services.api.limits import ARRAY_LIMITS, check_array_length
from services.api.routes import fleets, maps, paths
from services.api.routes.fleets import FleetBody
from services.api.schemas import PROBLEMS, BatchRequest, FormatQuery, MapRequest, PathRequest
from services.api.tenancy import CallerDep
from services.jobs import PROCESS_TITLES

router = APIRouter()
landing = APIRouter()

OGC = "http://www.opengis.net/spec/ogcapi-processes-1/1.0/conf"
CONFORMANCE = [f"{OGC}/{c}" for c in ("core", "ogc-process-description", "json", "job-list", "dismiss",
                                      "callback")]
"""The conformance classes of OGC API - Processes - Part 1 that this API implements (not ``oas30``: the
API's document is OpenAPI 3.1, for which Part 1 has no class)."""

PROCESSES: dict[str, tuple[type[pydantic.BaseModel], list[str], str]] = {
    "build-map": (MapRequest, ["async-execute"], "POST /v1/maps"),
    "plan-path": (PathRequest, ["sync-execute", "async-execute"], "POST /v1/paths"),
    "plan-batch": (BatchRequest, ["async-execute"], "POST /v1/paths/batch"),
    "plan-fleet": (FleetBody, ["async-execute"], "POST /v1/fleets"),
}
OUTPUTS = {
    "build-map": {"map": {"title": "the map's metadata", "schema": {"type": "object"}}},
    "plan-path": {"path": {"title": "the path: a GeoJSON Feature (or ?format=)",
                           "schema": {"type": "object", "contentMediaType": "application/geo+json"}}},
    "plan-batch": {"paths": {"title": "a GeoJSON FeatureCollection, one Feature per request, in order",
                             "schema": {"type": "object", "contentMediaType": "application/geo+json"}}},
    "plan-fleet": {"fleet": {"title": "the fleet document: per mission its path, departure, F3548 intent and "
                                      "price; the cell load; a GeoJSON FeatureCollection with times",
                             "schema": {"type": "object", "contentMediaType": "application/json"}}},
}


def _summary(pid: str) -> dict[str, Any]:
    _model, control, route = PROCESSES[pid]
    return {"id": pid, "title": PROCESS_TITLES[pid], "description": f"The same as {route}.",
            "version": "1.0.0", "jobControlOptions": control, "outputTransmission": ["value"],
            "links": [{"href": f"/v1/processes/{pid}", "rel": "self", "type": "application/json"},
                      {"href": f"/v1/processes/{pid}/execution",
                       "rel": "http://www.opengis.net/def/rel/ogc/1.0/execute", "type": "application/json"}]}


@landing.get("/v1", summary="Landing page (OGC API): links to the API's description, conformance, "
                            "processes and jobs", tags=["processes"])
async def landing_page() -> dict[str, Any]:
    return {"title": "covpath", "description": "Cellular coverage volumes and coverage-aware UAV paths",
            "links": [
                {"href": "/v1", "rel": "self", "type": "application/json"},
                {"href": "/openapi.json", "rel": "service-desc",
                 "type": "application/vnd.oai.openapi+json;version=3.1"},
                {"href": "/docs", "rel": "service-doc", "type": "text/html"},
                {"href": "/v1/conformance", "rel": "http://www.opengis.net/def/rel/ogc/1.0/conformance",
                 "type": "application/json"},
                {"href": "/v1/processes", "rel": "http://www.opengis.net/def/rel/ogc/1.0/processes",
                 "type": "application/json"},
                {"href": "/v1/jobs", "rel": "http://www.opengis.net/def/rel/ogc/1.0/job-list",
                 "type": "application/json"},
            ]}


@landing.get("/v1/conformance", summary="The OGC API - Processes conformance classes", tags=["processes"])
async def conformance() -> dict[str, Any]:
    return {"conformsTo": CONFORMANCE}


@router.get("", summary="The processes: build-map, plan-path, plan-batch, plan-fleet")
async def list_processes() -> dict[str, Any]:
    return {"processes": [_summary(p) for p in PROCESSES],
            "links": [{"href": "/v1/processes", "rel": "self", "type": "application/json"}]}


def _process(pid: str) -> str:
    if pid not in PROCESSES:
        raise NotFound(f"no process {pid!r}; the processes are {list(PROCESSES)}", "processID")
    return pid


@router.get("/{process_id}", summary="A process description: its inputs (JSON Schema) and outputs",
            responses=PROBLEMS)
async def describe_process(process_id: Annotated[str, Path(max_length=32)]) -> dict[str, Any]:
    pid = _process(process_id)
    model = PROCESSES[pid][0]
    schema = model.model_json_schema(ref_template="#/$defs/{model}")
    defs = schema.get("$defs", {})
    inputs = {name: {"title": name, "schema": {**prop, **({"$defs": defs} if defs else {})},
                     "minOccurs": 1 if name in schema.get("required", []) else 0, "maxOccurs": 1}
              for name, prop in schema["properties"].items() if name != "subscriber"}
    return {**_summary(pid), "inputs": inputs, "outputs": OUTPUTS[pid]}


def _check_response(pid: str, body: dict[str, Any]) -> None:
    """The execute request's ``response`` and ``outputs`` (OGC API - Processes Part 1, 7.11.2): the answer
    is the process's outputs as its route gives them (``raw``), all of them; asking for anything else is a
    422 naming the field rather than being silently ignored."""
    response = body.get("response", "raw")
    if response != "raw":
        raise InvalidInput(f"{response!r} is not supported: only 'raw' (the process's answer as its route "
                           "gives it)", "response")
    outputs = body.get("outputs")
    if outputs is None:
        return
    if not isinstance(outputs, dict):
        raise InvalidInput("must be an object of output ids", "outputs")
    unknown = sorted(set(outputs) - set(OUTPUTS[pid]))
    if unknown:
        raise InvalidInput(f"{unknown} are not outputs of {pid}; it has {sorted(OUTPUTS[pid])}", "outputs")


@router.post(
    "/{process_id}/execution",
    summary="Execute a process: the same as its route, with that route's body as `inputs`",
    status_code=201,
    response_class=Response,
    responses={**PROBLEMS, 200: {"description": "the result (a path ready within the wait, a built map)"},
               201: {"description": "a job (OGC statusInfo), at Location"}},
)
async def execute(
    process_id: Annotated[str, Path(max_length=32)],
    svc: ServicesDep,
    caller: CallerDep,
    request: Request,
    body: Annotated[dict[str, Any], Body(description='{"inputs": {...}}: the body of the process\'s route')],
    format: FormatQuery = "geojson",
    prefer: Annotated[str | None, Header()] = None,
) -> Response:
    pid = _process(process_id)
    model = PROCESSES[pid][0]
    inputs = body.get("inputs") if isinstance(body, dict) else None
    if not isinstance(inputs, dict):
        raise RequestValidationError([{"type": "missing", "loc": ("body", "inputs"), "msg": "an object of "
                                       "the process's inputs is required", "input": None}])
    _check_response(pid, body)
    if pid in ARRAY_LIMITS:
        check_array_length(inputs, pid, svc.settings)
    sub = body.get("subscriber")
    try:
        req = model.model_validate({**inputs, **({"subscriber": sub} if sub is not None else {})})
    except pydantic.ValidationError as e:
        raise RequestValidationError([{**err, "loc": ("body", *(() if err["loc"][:1] == ("subscriber",)
                                                                else ("inputs",)), *err["loc"])}
                                      for err in e.errors()]) from None
    if pid == "build-map":
        return await maps.build_map(req, svc, caller)
    if pid == "plan-path":
        return await paths.plan_path(req, svc, request, format, prefer)
    if pid == "plan-fleet":
        return await fleets.plan_fleet(req, svc, caller)
    return await paths.plan_batch(req, svc, caller)
