"""``/v1/paths``: plan one path (answered at once when ready within a short wait) or a batch (a job).

A repeat request is answered from the Redis cache (one ``HMGET``, no worker round trip); so is a repeat
of a request that failed for a reason of its own (start inside a building, ...), since that answer
cannot change either.
"""

from __future__ import annotations

import json
from typing import Annotated, Any

from fastapi import APIRouter, Header, Request
from fastapi.responses import JSONResponse, Response

from covpath.errors import MapNotReady, NotFound
from covpath.formats import FORMATS
from covpath.planners import PLANNERS
from services import keys, queue
from services.api.deps import Services, ServicesDep
from services.api.errors import ServiceUnavailable, problem_from_record
from services.api.limits import array_limit, check_array_length
from services.api.metrics import PATH_CACHE
from services.api.routes.zones import check_zone_sets
from services.api.schemas import PROBLEMS, BatchRequest, FormatQuery, PathRequest
from services.api.tenancy import IDEMPOTENCY_PARAM, CallerDep, caller_of
from services.api.views import path_response
from services.cache import error_expired
from services.jobs import FINAL, status_info

router = APIRouter()

PATH_RESPONSES = {
    **PROBLEMS,
    200: {"description": "the path", "content": {f.media_type: {} for f in FORMATS.values()}},
    201: {"description": "not ready within the wait: a job (OGC statusInfo); poll its Location"},
}


def wait_seconds(prefer: str | None, limit: float) -> float:
    """How long to wait for a new path: the server's limit, less when ``Prefer`` asks for it."""
    if not prefer:
        return limit
    for pref in prefer.lower().replace(";", ",").split(","):
        pref = pref.strip()
        if pref == "respond-async":
            return 0.0
        if pref.startswith("wait="):
            try:
                return max(0.0, min(limit, float(pref[5:])))
            except ValueError:
                continue
    return limit


async def _check_map(svc: Services, map_id: str, band: str, where: str = "") -> None:
    try:
        info = await svc.map_info(map_id)
    except (NotFound, MapNotReady) as e:
        raise type(e)(e.reason, f"{where}map") from None
    bands = [b["id"] for b in info["bands"]]
    if band not in bands:
        raise NotFound(f"map {map_id} has no band {band!r}; it has {bands}", f"{where}band")


def _fresh(h: list[bytes | None]) -> list[bytes | None]:
    """``[format, format_error, error]`` of the cached ``[format, format_error, error, error_until]``: a
    format's error is dropped once the format is rendered, or once it outlived its time (the server's
    own error, :func:`services.cache.error_expired`)."""
    body, fmt_err, err, until = h
    if fmt_err is not None and (body is not None or error_expired(until)):
        fmt_err = None
    return [body, fmt_err, err]


async def cached_path(svc: Services, ck: str, format: str) -> list[bytes | None] | Response | None:
    """The cached ``[format, format_error, error]`` of path ``ck``; a cached path that lacks ``format``
    gets it rendered by a worker (:data:`services.queue.RENDER_PATH`, within ``query_wait_s``). ``None``:
    the path is not in the cache; a :class:`Response`: the problem of a render that failed."""
    pkey = keys.path(ck)
    fields = [format, f"{format}_error", "error"]
    h = _fresh(await svc.cache.hmget(pkey, [*fields, f"{format}_error_until"]))
    if any(v is not None for v in h):
        return h
    if not await svc.cache.hexists(pkey, "request"):
        return None
    done = keys.digest("render", ck, format)

    async def ready() -> bool:
        got = await svc.cache.hmget(pkey, [*fields[:2], f"{format}_error_until"])
        fresh = got[0] is not None or (got[1] is not None and not error_expired(got[2]))
        return fresh or bool(await svc.cache.exists(keys.query(done)))

    if not await ready():
        await svc.send(queue.RENDER_PATH, [done, ck, format])
        if not await svc.waiter.wait(done, svc.settings.query_wait_s, ready):
            raise ServiceUnavailable(f"no worker rendered the path within {svc.settings.query_wait_s:g} s")
    h = _fresh(await svc.cache.hmget(pkey, [*fields, f"{format}_error_until"]))
    if all(v is None for v in h):
        err = await svc.cache.hget(keys.query(done), "error")
        if err is not None:
            return problem_from_record(json.loads(err), instance="/v1/paths")
        return None  # expired meanwhile
    return h


@router.post(
    "",
    summary="Plan a path (200 when ready within the wait, else 201 + job)",
    description=(
        "`start` and `goal` are `x`, `y` (the map's CRS) or `lon`, `lat` (WGS 84), with an optional "
        "altitude `agl` (above ground) or `z` (AMSL); without one, the lowest feasible altitude. "
        f"`planner`: {', '.join(PLANNERS)} (`GET /v1/planners` lists them with their parameters); `params` "
        "are the planner's (e.g. caastar `sinr_threshold_db`, `c_norm`, `allow_backward`). The answer is a "
        "GeoJSON Feature (LineString [lon, lat, height]: above the WGS 84 ellipsoid where the server has the "
        "EGM96 grid, else AMSL, as `vertical_reference` says; properties: per-node `agl`, `amsl`, `sinr_db`, "
        "`serving_cell`, `metrics`), or another format with `?format=` "
        f"({', '.join(f'{f.name}: {f.label}' for f in FORMATS.values())}; `GET /v1/formats`)."
    ),
    response_class=Response,
    responses=PATH_RESPONSES,
    openapi_extra={"parameters": [IDEMPOTENCY_PARAM]},
)
async def plan_path(
    body: PathRequest,
    svc: ServicesDep,
    request: Request,
    format: FormatQuery = "geojson",
    prefer: Annotated[str | None, Header(description="RFC 7240: 'respond-async' (a job at once) or "
                                         "'wait=N' (seconds, at most the server's path wait)")] = None,
) -> Response:
    ck = body.key()
    if svc.scoped():  # tenants: a cached path of another tenant's map is not served
        await _check_map(svc, body.map, body.band)
    await check_zone_sets(svc, body.zones)
    h = await cached_path(svc, ck, format)
    if h is not None:
        PATH_CACHE.labels("hit").inc()
        return h if isinstance(h, Response) else path_response(h, format, ck, "hit", body.download_name)
    PATH_CACHE.labels("miss").inc()
    await _check_map(svc, body.map, body.band)
    req = body.plan_request()
    job_id, _ = await svc.submit("plan-path", queue.PLAN_PATH, lambda jid: [jid, body.map, req, ck, [format]],
                                 claim=keys.path_job(ck), dedupe_ttl_s=600, map_id=body.map,
                                 subscriber=body.subscriber, caller=caller_of(request), fingerprint=ck)
    jkey = keys.job(job_id)

    async def finished() -> bool:
        st = await svc.redis.hget(jkey, "status")
        return st is not None and st.decode() in FINAL

    if await svc.waiter.wait(job_id, wait_seconds(prefer, svc.settings.path_wait_s), finished):
        h = await cached_path(svc, ck, format)  # a concurrent request's job may have rendered another format
        if h is not None:
            return h if isinstance(h, Response) else path_response(h, format, ck, "miss", body.download_name)
    job = await svc.jobs.get(job_id)
    if job is None:
        raise ServiceUnavailable("the job record vanished (Redis restarted?); retry")
    if job.status == "failed" and job.error:
        return problem_from_record(job.error, instance="/v1/paths")
    doc = status_info(job)
    # the path's result in the format this request asked for (the job itself serves every format)
    doc["links"].append({"href": f"/v1/jobs/{job_id}/results?format={format}", "rel": "results",
                         "type": FORMATS[format].media_type,
                         "title": f"the path as {format}, once the job is successful"})
    return JSONResponse(doc, status_code=201, headers={"Location": f"/v1/jobs/{job_id}"})


@router.post(
    "/batch",
    summary="Plan many paths at once (a job whose result is a FeatureCollection)",
    description=(
        "For fleet software: `requests` is a list of path requests (each as for `POST /v1/paths`). The "
        "answer is **201** with the job; its result, at `/v1/jobs/{id}/results`, is a FeatureCollection "
        "with one Feature per request, in order (a request that cannot be planned -- unknown map or band, "
        "an endpoint outside the map, no feasible path, ... -- gives a Feature with `geometry: null` and "
        "`properties.error`)."
    ),
    status_code=201,
    responses={**PROBLEMS, 201: {"description": "the batch job (OGC statusInfo)"}},
    dependencies=[array_limit("plan-batch")],
)
async def plan_batch(body: BatchRequest, svc: ServicesDep, caller: CallerDep) -> JSONResponse:
    n = len(body.requests)
    check_array_length({"requests": body.requests}, "plan-batch", svc.settings)
    # a request on an unknown (or unfinished) map or band cannot be planned: it becomes an error Feature
    # of the result, like any other unplannable request, and the rest of the batch is planned
    problems: dict[tuple[str, str, tuple[str, ...]], dict[str, Any] | None] = {}
    for r in body.requests:
        at = (r.map, r.band, r.zones)
        if at not in problems:
            try:
                await _check_map(svc, r.map, r.band)
                await check_zone_sets(svc, r.zones)
                problems[at] = None
            except (NotFound, MapNotReady) as e:
                problems[at] = {"code": e.code, "field": e.field, "reason": e.reason, "detail": str(e)}
    items = []
    for r in body.requests:
        item: dict[str, Any] = {"map": r.map, "request": r.plan_request(), "cache_key": r.key()}
        if problems[(r.map, r.band, r.zones)] is not None:
            item["error"] = problems[(r.map, r.band, r.zones)]
        items.append(item)
    job_id, _ = await svc.submit("plan-batch", queue.PLAN_BATCH, lambda jid: [jid, items],
                                 message=f"{n} paths", subscriber=body.subscriber, caller=caller,
                                 fingerprint=keys.digest([it["cache_key"] for it in items]))
    job = await svc.jobs.get(job_id)
    return JSONResponse(status_info(job), status_code=201, headers={"Location": f"/v1/jobs/{job_id}"})
