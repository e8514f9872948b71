"""``/v1/paths``: plan one path (answered at once when ready within a short wait) or a batch (a job).

A repeat request is answered from the Redis cache (one ``HMGET``, no worker round trip); so is a repeat
of a request that failed for a reason of its own (start inside a building, ...), since that answer
cannot change either.
"""

from __future__ import annotations

import json
from typing import Annotated

from fastapi import APIRouter, Header, Query
from fastapi.responses import JSONResponse, Response

from covpath.errors import InputTooLarge, MapNotReady, NotFound
from services import keys
from services.api.deps import Services, ServicesDep
from services.api.errors import ServiceUnavailable, problem_from_record
from services.api.metrics import JOBS_CREATED, PATH_CACHE
from services.api.schemas import MEDIA, PROBLEMS, BatchRequest, PathFormat, PathRequest
from services.api.views import status_info
from services.jobs import FINAL

router = APIRouter()

FormatQuery = Annotated[
    PathFormat,
    Query(description="geojson (a Feature, default), plan (QGroundControl mission) or kml"),
]

PATH_RESPONSES = {
    **PROBLEMS,
    200: {"description": "the path", "content": {MEDIA["geojson"]: {}, MEDIA["kml"]: {}}},
    201: {"description": "not ready within the wait: a job (OGC statusInfo); poll its Location"},
}


def path_response(h: list[bytes | None], fmt: str, cache_key: str, cache: str) -> Response:
    """The answer for cached fields ``[fmt, fmt_error, error]`` of a path."""
    body, fmt_err, err = h
    if err is not None or fmt_err is not None:
        return problem_from_record(json.loads(err or fmt_err))
    headers = {"X-Covpath-Cache": cache, "X-Covpath-Path": cache_key}
    if fmt == "plan":
        headers["Content-Disposition"] = f'attachment; filename="covpath-{cache_key[:12]}.plan"'
    elif fmt == "kml":
        headers["Content-Disposition"] = f'attachment; filename="covpath-{cache_key[:12]}.kml"'
    return Response(body, media_type=MEDIA[fmt], headers=headers)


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


@router.post(
    "",
    summary="Plan a path (200 when ready within the wait, else 201 + job)",
    description=(
        "`start` and `goal` are `x`, `y` (the map's CRS) or `lon`, `lat` (WGS 84), with an optional "
        "altitude `agl` (above ground) or `z` (AMSL); without one, the lowest feasible altitude. "
        "`planner`: straight, agl22, och, caastar, caastar_safe or caa3d; `params` are the planner's "
        "(e.g. caastar "
        "`sinr_threshold_db`, `c_norm`, `allow_backward`; caa3d `w`, `handover_cost`, `corridor_width_m`, "
        "`lattice_m`). The answer is a GeoJSON Feature (LineString "
        "[lon, lat, AMSL]; properties: per-node `agl`, `amsl`, `sinr_db`, `serving_cell`, `metrics`), "
        "or with `?format=plan` a QGroundControl mission, `?format=kml` a KML document."
    ),
    response_class=Response,
    responses=PATH_RESPONSES,
)
async def plan_path(
    body: PathRequest,
    svc: ServicesDep,
    format: FormatQuery = "geojson",
    prefer: Annotated[str | None, Header(description="RFC 7240: 'respond-async' (a job at once) or "
                                         "'wait=N' (seconds, at most the server's path wait)")] = None,
) -> Response:
    ck = body.key()
    pkey = keys.path(ck)
    fields = [format, f"{format}_error", "error"]
    h = await svc.redis.hmget(pkey, fields)
    if h[0] is not None or h[1] is not None or h[2] is not None:
        PATH_CACHE.labels("hit").inc()
        return path_response(h, format, ck, "hit")
    PATH_CACHE.labels("miss").inc()
    await _check_map(svc, body.map, body.band)
    job_id, created = await svc.jobs.claim(keys.path_job(ck), "plan-path", map_id=body.map, dedupe_ttl_s=600)
    if created:
        JOBS_CREATED.labels("plan-path").inc()
        try:
            await svc.send("covpath.plan_path", [job_id, body.map, body.plan_request(), ck])
        except ServiceUnavailable as e:
            await svc.jobs.fail(job_id, {"code": e.code, "reason": e.reason, "detail": str(e)})
            await svc.redis.delete(keys.path_job(ck))
            raise
    jkey = keys.job(job_id)

    async def finished() -> bool:
        st = await svc.redis.hget(jkey, "status")
        return st is not None and st.decode() in FINAL

    await svc.waiter.wait(job_id, wait_seconds(prefer, svc.settings.path_wait_s), finished)
    h = await svc.redis.hmget(pkey, fields)
    if h[0] is not None or h[1] is not None or h[2] is not None:
        return path_response(h, format, ck, "miss")
    job = await svc.jobs.get(job_id)
    if job is None:
        raise ServiceUnavailable("the job record vanished (Redis restarted?); retry")
    if job.status == "failed" and job.error:
        return problem_from_record(job.error, instance="/v1/paths")
    return JSONResponse(status_info(job), status_code=201, headers={"Location": f"/v1/jobs/{job_id}"})


@router.post(
    "/batch",
    summary="Plan many paths at once (a job whose result is a FeatureCollection)",
    description=(
        "For fleet software: `requests` is a list of path requests (each as for `POST /v1/paths`). The "
        "answer is **201** with the job; its result, at `/v1/jobs/{id}/results`, is a FeatureCollection "
        "with one Feature per request, in order (a request that cannot be planned gives a Feature with "
        "`geometry: null` and `properties.error`)."
    ),
    status_code=201,
    responses={**PROBLEMS, 201: {"description": "the batch job (OGC statusInfo)"}},
)
async def plan_batch(body: BatchRequest, svc: ServicesDep) -> JSONResponse:
    n = len(body.requests)
    if n > svc.settings.max_batch:
        raise InputTooLarge(f"{n} requests; the limit is {svc.settings.max_batch}", "requests")
    seen: set[tuple[str, str]] = set()
    for k, r in enumerate(body.requests):
        if (r.map, r.band) not in seen:
            await _check_map(svc, r.map, r.band, f"requests[{k}].")
            seen.add((r.map, r.band))
    items = [{"map": r.map, "request": r.plan_request(), "cache_key": r.key()} for r in body.requests]
    job_id = await svc.jobs.add("plan-batch", message=f"{n} paths")
    JOBS_CREATED.labels("plan-batch").inc()
    try:
        await svc.send("covpath.plan_batch", [job_id, items])
    except ServiceUnavailable as e:
        await svc.jobs.fail(job_id, {"code": e.code, "reason": e.reason, "detail": str(e)})
        raise
    job = await svc.jobs.get(job_id)
    return JSONResponse(status_info(job), status_code=201, headers={"Location": f"/v1/jobs/{job_id}"})
